"""Positions of requests and settings → cells, and message bodies that validate."""

from __future__ import annotations

import numpy as np
import pytest

from services.planner import descent, messages, risk
from services.planner.planning import Plan, PlanError, Planner
from tests.planner.test_planner_service import lagoon_chart
from usv.codec import validate


def test_positions(default_chart) -> None:
    geo = default_chart.geo
    assert messages.position_cell(geo, {"cell": [10, 20]}, "goal") == (10.5, 20.5)
    assert messages.position_cell(geo, {"cell": [10.25, 20.75]}, "goal") == (10.25, 20.75)
    lat, lon = geo.cell_to_latlon(100.5, 200.5)
    x, y = messages.position_cell(geo, {"lat_deg": lat, "lon_deg": lon}, "goal")
    assert (x, y) == pytest.approx((100.5, 200.5), abs=1e-6)
    with pytest.raises(PlanError):
        messages.position_cell(geo, {"cell": [float("nan"), 1.0]}, "goal")


def test_default_goal(default_chart) -> None:
    assert messages.default_goal(default_chart, [], None, None) == (420.5, 440.5)  # sidecar
    assert messages.default_goal(default_chart, [5, 6], None, None) == (5.5, 6.5)
    lat, lon = default_chart.geo.cell_to_latlon(300.0, 300.0)
    assert messages.default_goal(default_chart, [], lat, lon) == pytest.approx((300, 300))
    with pytest.raises(ValueError):
        messages.default_goal(default_chart, [], lat, None)


def test_bodies_validate(default_chart) -> None:
    pl = Planner(default_chart)
    plan = pl.plan((80.5, 90.5), (420.5, 440.5), 0.14, 1.0)
    r = risk.assess(60.0, default_chart.distance_at(80.5, 90.5), 40.0, risk.RiskParams())
    msg = validate("plan_path", messages.path_msg(plan, r, default_chart.geo,
                                                  free=default_chart.free, stamp_ns=5,
                                                  plan_id=1, map_id="m", reason="initial"))
    # en_m and lat/lon are the same points as the cells (usv/geo.py)
    for (x, y), (e, n), (la, lo) in zip(msg["cells"], msg["en_m"], msg["latlon_deg"],
                                        strict=True):
        assert default_chart.geo.cell_to_en(x, y) == pytest.approx((e, n))
        assert default_chart.geo.latlon_to_cell(la, lo) == pytest.approx((x, y), abs=1e-6)
    assert msg["length_m"] == pytest.approx(plan.length_cells * 4.0)
    validate("risk_assessment", messages.risk_msg(r, 5))
    m = validate("constrained_map", messages.map_msg(default_chart, pl.distance, 0.14,
                                                     pl.d_ref, 5, 128))
    assert (m["width"], m["height"], m["cell_m"]) == (125, 125, 16.0)
    validate("plan_error", messages.error_msg(PlanError("unreachable", "x"), 5))
    assert np.isfinite(plan.length_cells)


def test_round_in_cell() -> None:
    assert [messages.round_in_cell(v) for v in (89.9996, 90.0004, 89.99949, 12.3456, -0.0001)] \
        == [89.999, 90.0, 89.999, 12.346, -0.001]


def test_published_waypoints_stay_in_their_cells(tmp_path) -> None:
    chart = lagoon_chart(tmp_path / "lagoon.png")  # the island's first land column is 90
    start = (89.9996, 100.3)  # a hair west of it, on water
    plan = Planner(chart).plan(start, (180.5, 180.5), 0.0, 1.0)
    msg = messages.path_msg(plan, risk.assess(100.0, chart.distance_at(*start), 40.0,
                                              risk.RiskParams()), chart.geo,
                            free=chart.free, stamp_ns=0, plan_id=1, map_id="m", reason="query")
    assert msg["cells"][0] == [89.999, 100.3]  # was [90.0, 100.3]: on the island
    assert all(chart.is_free(x, y) for x, y in msg["cells"])


def test_rounded_segment_never_clips_land(tmp_path) -> None:
    chart = lagoon_chart(tmp_path / "lagoon.png")  # the island: cells 90..110 in x and y
    # a segment passing the island's corner (90, 90) a hair on the water side; rounded to 3
    # decimals (93.702, 85.272)–(86.068, 95.022) it crosses the corner's land cell
    wp = np.array([(93.7022, 85.2718), (86.068, 95.0216), (80.5, 120.5)])
    assert descent.polyline_free(wp, chart.free)
    rounded = [[messages.round_in_cell(float(v)) for v in p] for p in wp]
    assert not descent.segment_free(chart.free, *rounded[0], *rounded[1])
    plan = Plan(tuple(wp[0]), tuple(wp[-1]), wp, wp, descent.length(wp), 1.0, 0.0, 1, 1, 0.0, 0.0)
    msg = validate("plan_path", messages.path_msg(
        plan, risk.assess(100.0, chart.distance_at(*wp[0]), 40.0, risk.RiskParams()),
        chart.geo, free=chart.free, stamp_ns=0, plan_id=1, map_id="m", reason="query"))
    assert descent.polyline_free(np.array(msg["cells"]), chart.free)
    assert msg["cells"][:2] == wp[:2].tolist()  # that segment's ends published unrounded
    assert msg["cells"][2] == [80.5, 120.5]  # the rest still rounded (here: already round)
    for (x, y), (e, n) in zip(msg["cells"], msg["en_m"], strict=True):
        assert chart.geo.cell_to_en(x, y) == pytest.approx((e, n))
    free = chart.free.copy()
    free[92:94, 87:89] = 0  # land under the unrounded segment too: not published, an error
    with pytest.raises(PlanError, match="internal"):
        messages.published_cells(wp, free)


def test_a_lat_lon_on_the_far_side_of_the_earth_is_off_the_map_not_its_centre() -> None:
    # enu_wgs84 drops "up": the point where the chart's vertical leaves the ellipsoid on the far
    # side (here -50.734, 175.852) came out as the chart's centre cell, and was planned to; the
    # rule is usv.geo's (FarFromChart), fusion's too
    import pymap3d

    from usv.geo import GeoReference

    geo = GeoReference(500, 500, 4.0, 50.3561085, -4.1477475, "enu_wgs84")
    far = {"lat_deg": -50.73400831800993, "lon_deg": 175.8522525}
    e, n, _ = pymap3d.geodetic2enu(far["lat_deg"], far["lon_deg"], 0.0, geo.center_lat,
                                   geo.center_lon, 0.0)
    assert geo.contains_cell(*geo.en_to_cell(float(e), float(n)))  # up dropped: on the map
    with pytest.raises(PlanError, match="far side") as err:
        messages.position_cell(geo, far, "goal")
    assert err.value.code == "off_map" and err.value.message.startswith("goal (-50.734008, ")
    with pytest.raises(PlanError, match="about 5,0") as err:  # 5000 km south: off_map too
        messages.position_cell(geo, {"lat_deg": 5.4, "lon_deg": -4.1477475}, "start")
    assert err.value.code == "off_map"
    with pytest.raises(PlanError) as err:  # NaN: as before
        messages.position_cell(geo, {"lat_deg": float("nan"), "lon_deg": 0.0}, "goal")
    assert err.value.code == "malformed_request"
    for g in (geo, GeoReference(500, 500, 4.0, 50.3561085, -4.1477475)):  # on the map: as before
        for cell in ((0.001, 0.001), (250.5, 250.5), (499.999, 120.25)):
            lat, lon = g.cell_to_latlon(*cell)
            got = messages.position_cell(g, {"lat_deg": lat, "lon_deg": lon}, "goal")
            assert got == pytest.approx(cell, abs=1e-6)
