from __future__ import annotations

import json
import math

import pymap3d
import pytest
from pymap3d.vincenty import vreckon

from tests.conftest import far_side_alias
from usv.geo import REACH_M, FarFromChart, GeoReference


@pytest.fixture
def plymouth(shared):
    return GeoReference.from_sidecar(shared / "data/plymouth/plymouth_500.json")


def test_drakes_island_centroid_is_its_documented_cell(plymouth) -> None:
    x, y = plymouth.latlon_to_cell(50.3554, -4.1536)
    assert (int(x), int(y)) == (146, 269)
    # the ellipsoidal ENU plane differs from the sidecar's sphere by ~0.3%: within a cell here
    enu = GeoReference(**{**plymouth.to_sidecar(), "projection": "enu_wgs84"})
    ex, ey = enu.latlon_to_cell(50.3554, -4.1536)
    assert abs(ex - x) < 1 and abs(ey - y) < 1


def test_round_trips(plymouth) -> None:
    for x, y in [(0.5, 0.5), (141.5, 113.5), (499.5, 250.0)]:
        lat, lon = plymouth.cell_to_latlon(x, y)
        assert plymouth.latlon_to_cell(lat, lon) == pytest.approx((x, y), abs=1e-6)
    assert plymouth.en_to_cell(0, 0) == (250, 250)
    # grid: x grows east, y grows south
    x0, y0 = plymouth.en_to_cell(0, 0)
    x1, y1 = plymouth.en_to_cell(4.0, 4.0)
    assert (x1 - x0, y1 - y0) == (1.0, -1.0)


def test_projections_agree_within_a_cell_over_the_map(plymouth) -> None:
    enu = GeoReference(**{**plymouth.to_sidecar(), "projection": "enu_wgs84"})
    for x, y in [(0, 0), (500, 500), (0, 500)]:
        lat, lon = plymouth.cell_to_latlon(x, y)
        ex, ey = enu.latlon_to_cell(lat, lon)
        assert abs(ex - x) < 1 and abs(ey - y) < 1


_SIDECAR = {"width": 10, "height": 10, "cell_m": 5.0, "center_lat": 50.0, "center_lon": -4.0}


@pytest.mark.parametrize(("key", "value"), [
    ("center_lat", math.nan), ("center_lat", 95.0), ("center_lat", 90.0),
    ("center_lon", math.inf), ("cell_m", math.inf), ("width", 10.7), ("width", True),
    ("width", None), ("height", math.inf), ("height", ...)])
def test_a_bad_georeference_is_a_value_error(key: str, value) -> None:
    # a NaN or infinite datum or cell size was taken (every position then NaN or 0), 10.7
    # cells became 10; a missing field was a KeyError, null a TypeError, "height": inf an
    # OverflowError: now all ValueErrors, which a service reports in one line
    data = {k: v for k, v in {**_SIDECAR, key: value}.items() if v is not ...}
    with pytest.raises(ValueError, match="georeference|must be"):
        GeoReference.from_sidecar(data)
    assert GeoReference.from_sidecar({**_SIDECAR, "width": 10.0}).width == 10


def test_a_chart_with_a_bad_sidecar_names_the_file(tmp_path) -> None:
    import cv2
    import numpy as np

    from usv import chart

    png = tmp_path / "c.png"
    cv2.imwrite(str(png), np.zeros((10, 10), np.uint8))
    png.with_suffix(".json").write_text(json.dumps({**_SIDECAR, "center_lat": None}))
    with pytest.raises(ValueError, match="c.json: georeference"):
        chart.load(png)
    png.with_suffix(".json").write_text("{")
    with pytest.raises(ValueError, match="c.json: "):
        chart.load(png)


@pytest.mark.parametrize(("key", "value"), [
    ("cell_m", "5"), ("center_lat", "50.0"), ("center_lon", "-4"), ("width", "10"),
    ("cell_m", True)])
def test_a_sidecar_number_written_as_a_string_is_refused_naming_file_and_field(
        tmp_path, key: str, value: object) -> None:
    # "width": "10" was refused but "cell_m": "5" read as 5.0 (and true as 1.0): a number of
    # the sidecar is a JSON number, each of them
    import cv2
    import numpy as np

    from usv import chart

    png = tmp_path / "c.png"
    cv2.imwrite(str(png), np.zeros((10, 10), np.uint8))
    png.with_suffix(".json").write_text(json.dumps({**_SIDECAR, key: value}))
    with pytest.raises(ValueError, match=rf"c\.json: georeference: {key} must be .*number"):
        chart.load(png)


@pytest.mark.parametrize("projection", ["tangent_sphere", "enu_wgs84"])
@pytest.mark.parametrize(("lat0", "lon0"), [(50.1, -4.5), (80.0, 10.0), (-80.0, 179.99)])
def test_en_to_latlon_inverts_latlon_to_en_tens_of_km_out(projection: str, lat0: float,
                                                          lon0: float) -> None:
    # enu_wgs84's inverse took the point on the tangent plane (up = 0), not on the ellipsoid
    # (up = -d²/2R, -70 m at 30 km): 0.33 m off there, so fusion's published lat/lon was not
    # the position its fixes gave
    geo = GeoReference(500, 500, 4.0, lat0, lon0, projection)
    for east, north in [(30000.0, 0.0), (0.0, -30000.0), (-20000.0, 20000.0), (1000.0, 500.0)]:
        lat, lon = geo.en_to_latlon(east, north)
        assert -180.0 <= lon < 180.0
        assert geo.latlon_to_en(lat, lon) == pytest.approx((east, north), abs=1e-6)


@pytest.mark.parametrize("value", ["false", 0, None])
def test_water_is_dark_is_a_json_bool(tmp_path, value: object) -> None:
    # bool("false") is True: a sidecar meaning land-is-dark got its land and water swapped
    import cv2
    import numpy as np

    from usv import chart

    png = tmp_path / "c.png"
    cv2.imwrite(str(png), np.zeros((10, 10), np.uint8))
    png.with_suffix(".json").write_text(json.dumps({**_SIDECAR, "water_is_dark": value}))
    with pytest.raises(ValueError, match=r"c\.json: water_is_dark must be true or false"):
        chart.load(png)
    png.with_suffix(".json").write_text(json.dumps({**_SIDECAR, "water_is_dark": False}))
    assert not chart.load(png).free.any()  # a black image with dark land: all land


# enu_wgs84 drops "up", so the far side of the Earth came out on the chart (usv.geo's
# FarFromChart): one rule for the planner (off_map) and fusion (a refused fix)
_DATUMS = [(50.3561085, -4.1477475), (80.0, 10.0), (-80.0, 179.99), (0.0, 0.0)]


def _at(lat0: float, lon0: float, dist_m: float, az_deg: float) -> tuple[float, float]:
    lat, lon = vreckon(lat0, lon0, dist_m, az_deg)  # the geodesic's end on WGS84
    return float(lat), float(lon)


@pytest.mark.parametrize(("lat0", "lon0"), _DATUMS)
def test_the_antipode_and_its_alias_on_the_chart_are_far_from_it(lat0: float,
                                                                  lon0: float) -> None:
    enu = GeoReference(500, 500, 4.0, lat0, lon0, "enu_wgs84")
    alias = far_side_alias(enu, 0.0, 0.0)  # came out as the centre cell, and was planned to
    e, n, _ = pymap3d.geodetic2enu(*alias, 0.0, lat0, lon0, 0.0)
    assert enu.contains_cell(*enu.en_to_cell(float(e), float(n)))
    antipode = (-lat0, (lon0 + 360.0) % 360.0 - 180.0)
    for lat, lon in (alias, antipode):
        with pytest.raises(FarFromChart, match="on the far side of the Earth") as err:
            enu.latlon_to_en(lat, lon)
        assert err.value.distance_m > 19_000_000 and err.value.up_m < -12_000_000
        with pytest.raises(FarFromChart):
            enu.latlon_to_cell(lat, lon)
        # the sphere's projection has no fold (dlon wraps into one turn): unchanged, far off
        sphere = GeoReference(500, 500, 4.0, lat0, lon0)
        assert not sphere.contains_cell(*sphere.latlon_to_cell(lat, lon))


@pytest.mark.parametrize(("lat0", "lon0"), _DATUMS)
def test_a_point_5000_km_away_is_far_from_an_enu_chart(lat0: float, lon0: float) -> None:
    enu = GeoReference(500, 500, 4.0, lat0, lon0, "enu_wgs84")
    for az in (0.0, 90.0, 225.0):
        lat, lon = _at(lat0, lon0, 5_000_000.0, az)
        with pytest.raises(FarFromChart, match=r"is about [45],\d{3} km from the chart's "
                           r"centre: beyond the reach of its enu_wgs84 plane \(1,001 km") as err:
            enu.latlon_to_en(lat, lon)
        assert "far side" not in str(err.value)
        sphere = GeoReference(500, 500, 4.0, lat0, lon0)
        assert math.isfinite(sphere.latlon_to_en(lat, lon)[0])  # as before: no rule there


@pytest.mark.parametrize(("lat0", "lon0"), _DATUMS)
@pytest.mark.parametrize("dist_m", [50_000.0, 300_000.0, 0.999 * REACH_M])
def test_a_point_within_reach_is_unchanged_and_comes_back(lat0: float, lon0: float,
                                                          dist_m: float) -> None:
    # bit for bit pymap3d's east/north (up dropped), as before the rule; and en_to_latlon
    # brings it back (the planner's old round-trip rule, 1 cm, holds with room to spare)
    enu = GeoReference(500, 500, 4.0, lat0, lon0, "enu_wgs84")
    for az in range(0, 360, 30):
        lat, lon = _at(lat0, lon0, dist_m, az)
        e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, lat0, lon0, 0.0)
        assert enu.latlon_to_en(lat, lon) == (float(e), float(n))
        back_lat, back_lon = enu.en_to_latlon(float(e), float(n))
        dlon = (back_lon - lon + 180.0) % 360.0 - 180.0
        miss = math.hypot(math.radians(back_lat - lat),
                          math.radians(dlon) * math.cos(math.radians(lat))) * 6_371_000.0
        assert miss < (1e-5 if dist_m <= 300_000.0 else 1e-3)


def test_reach_is_beyond_the_chart_and_never_the_far_side() -> None:
    # a chart 2000 km across keeps its corners and 1000 km beyond them; one as wide as the
    # Earth (absurd for a plane) still never takes the far side
    big = GeoReference(20_000, 20_000, 100.0, 50.0, -4.0, "enu_wgs84")
    corner = big.cell_to_latlon(0.0, 0.0)
    assert big.contains_cell(*big.latlon_to_cell(*corner))
    big.latlon_to_en(*_at(50.0, -4.0, 2_400_000.0, 45.0))
    with pytest.raises(FarFromChart):
        big.latlon_to_en(*_at(50.0, -4.0, 2_600_000.0, 45.0))
    huge = GeoReference(100_000, 100_000, 200.0, 50.0, -4.0, "enu_wgs84")
    with pytest.raises(FarFromChart, match="far side"):
        huge.latlon_to_en(*far_side_alias(huge, 0.0, 0.0))
    huge.latlon_to_en(*_at(50.0, -4.0, 9_000_000.0, 0.0))  # the near side: taken


def test_a_nan_position_stays_nan_not_far() -> None:
    # NaN east/north as before: the callers' own rules refuse it (planner: malformed_request)
    enu = GeoReference(500, 500, 4.0, 50.0, -4.0, "enu_wgs84")
    assert all(math.isnan(v) for v in enu.latlon_to_en(math.nan, -4.0))
