"""Foxglove conversions: outputs satisfy our Foxglove JSON schemas and keep the numbers."""

from __future__ import annotations

import base64
import json

import cv2
import jsonschema_rs
import numpy as np
import pytest

from schemas.registry import load_schema
from services.monitor import foxglove_convert as fx
from services.monitor.foxglove_schemas import SCHEMAS
from usv.codec import MessageError, encode


def example(name: str) -> dict:
    return json.loads(json.dumps(load_schema(name)["examples"][0]))


def check(schema: str, msg: dict) -> dict:
    jsonschema_rs.validator_for(SCHEMAS[schema]).validate(msg)
    json.dumps(msg, allow_nan=False)
    return msg


def test_fused_location_fix_keeps_position_and_covariance() -> None:
    m = example("nav_fused")
    m["covariance"][1] = m["covariance"][4] = 0.5  # east-north correlation
    out = check("foxglove.LocationFix", fx.location_from_fused(m))
    assert (out["latitude"], out["longitude"]) == (m["lat_deg"], m["lon_deg"])
    assert out["position_covariance"][:2] == [4.0, 0.5]
    assert out["position_covariance"][3:5] == [0.5, 4.0]
    assert out["position_covariance_type"] == 3
    assert out["timestamp"] == {"sec": 1, "nsec": 0}


def test_truth_and_gps_fixes() -> None:
    check("foxglove.LocationFix", fx.location_from_truth(example("sim_truth")))
    g = check("foxglove.LocationFix", fx.location_from_gps(example("gps_fix")))
    assert g["position_covariance"][0] == pytest.approx(2.5**2)
    m = example("gps_fix")
    m["accuracy_m"] = None
    assert fx.location_from_gps(m)["position_covariance_type"] == 0


def test_path_geojson_line_in_lon_lat_order() -> None:
    m = example("plan_path")
    out = check("foxglove.GeoJSON", fx.geojson_from_path(m))
    gj = json.loads(out["geojson"])
    line = gj["features"][0]["geometry"]
    assert line["type"] == "LineString"
    assert line["coordinates"] == [[lon, lat] for lat, lon in m["latlon_deg"]]
    assert gj["features"][0]["properties"]["style"]["color"] == fx.RA_COLORS[0]


def test_vessel_points_along_heading() -> None:
    m = example("nav_fused")
    m["heading_deg"] = 90.0  # east
    ring = json.loads(fx.geojson_vessel(m)["geojson"])["features"][0]["geometry"]
    bow = ring["coordinates"][0][0]
    assert bow[0] > m["lon_deg"] and bow[1] == pytest.approx(m["lat_deg"], abs=1e-9)


def test_grid_from_map_flips_rows_to_south_up() -> None:
    img = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20  # row 0 = north edge
    ok, png = cv2.imencode(".png", img)
    m = example("constrained_map")
    m.update(width=4, height=3, cell_m=2.0, png_b64=base64.b64encode(png.tobytes()).decode())
    out = check("foxglove.Grid", fx.grid_from_map(m))
    data = np.frombuffer(base64.b64decode(out["data"]), np.uint8).reshape(3, 4)
    assert (data == img[::-1]).all()
    assert out["column_count"] == 4 and out["row_stride"] == 4 and out["cell_stride"] == 1
    assert out["pose"]["position"] == {"x": -4.0, "y": -3.0, "z": 0.0}


def test_grid_rejects_a_size_mismatch_and_garbage() -> None:
    m = example("constrained_map")
    m["width"] = 2
    with pytest.raises(ValueError):
        fx.grid_from_map(m)
    m["png_b64"] = base64.b64encode(b"not a png").decode()
    with pytest.raises(ValueError):
        fx.grid_from_map(m)
    m["png_b64"] = ""  # a cv2.error before
    with pytest.raises(ValueError, match="png_b64 is empty"):
        fx.grid_from_map(m)


def test_grid_reads_the_size_from_the_png_header_before_decoding(monkeypatch) -> None:
    # a few kB of PNG that would inflate to 64 MB: refused on its header, nothing decoded
    bomb = cv2.imencode(".png", np.zeros((8_000, 8_000), np.uint8))[1].tobytes()
    m = example("constrained_map")
    m["png_b64"] = base64.b64encode(bomb).decode()

    def no_decode(*_a):
        raise AssertionError("decoded before its size was checked")

    monkeypatch.setattr(fx.cv2, "imdecode", no_decode)
    with pytest.raises(ValueError, match="PNG is 8000x8000, message says 1x1"):
        fx.grid_from_map(m)
    m["png_b64"] = base64.b64encode(b"\x89PNG\r\n\x1a\n").decode()  # no header
    with pytest.raises(ValueError, match="not a PNG image"):
        fx.grid_from_map(m)



def test_a_map_claiming_more_than_4096_cells_a_side_is_refused_by_its_schema() -> None:
    # the size check above compares the PNG with the message: the message's size is bounded
    m = example("constrained_map")
    for side in ("width", "height"):
        big = {**m, side: 16_000}
        with pytest.raises(MessageError, match=side):
            encode("constrained_map", big)


def test_alert_log_levels() -> None:
    a = example("monitor_alert")
    for level, want in (("info", 2), ("warning", 3), ("error", 4)):
        a["level"] = level
        out = check("foxglove.Log", fx.log_from_alert(a))
        assert out["level"] == want
        assert a["reason"] in out["message"]

