"""The shore tools' pure parts: the plan request, the printed plan, GeoJSON/GPX, the plan error,
the watch screen and the status table."""

from __future__ import annotations

import json

import gpxpy
import pytest

from schemas.registry import load_schema
from usv.codec import MessageError, validate
from usv.shore import planfmt, views


def example(schema: str) -> dict:
    return json.loads(json.dumps(load_schema(schema)["examples"][0]))


def test_parse_latlon() -> None:
    assert planfmt.parse_latlon("50.3488,-4.1498") == (50.3488, -4.1498)
    assert planfmt.parse_latlon(" 50.3 , -4.1 ") == (50.3, -4.1)
    for bad in ("50.3", "50.3,-4.1,2", "north,west", "91,0", "0,181", "nan,0", "-91,0",
                "0,-181", "0,inf"):
        with pytest.raises(ValueError):
            planfmt.parse_latlon(bad)
    assert planfmt.parse_latlon("90,180") == (90.0, 180.0)  # the ranges' ends are positions
    assert planfmt.parse_latlon("-90,-180") == (-90.0, -180.0)


def test_plan_request_is_schema_valid() -> None:
    req = planfmt.plan_request((50.3488, -4.1498), (50.361, -4.1538), 0.5)
    assert req == {"stamp_ns": 0, "source": "shore",
                   "goal": {"lat_deg": 50.3488, "lon_deg": -4.1498},
                   "start": {"lat_deg": 50.361, "lon_deg": -4.1538}, "lambda": 0.5}
    assert "start" not in planfmt.plan_request((50.0, -4.0))
    with pytest.raises(MessageError):
        planfmt.plan_request((50.0, -4.0), lam=1.5)


def test_format_path_shows_metadata_and_waypoints() -> None:
    text = planfmt.format_path({**example("plan_path"), "stamp_ns": 7_500_000_000})
    assert text.splitlines()[0] == ("plan #1 (initial) on map plymouth_500-1a2b3c4d, from "
                                    "planner at t=7.5 s")
    assert "  start       50.361000,-4.153800  cell (141.5, 113.5)" in text.splitlines()
    assert "  goal        50.348800,-4.149800  cell (212.5, 453.5)" in text.splitlines()
    assert "1389 m, 2 waypoints" in text
    assert "RA 0 (no collision risk), alpha 0.000, CR 90.0% (A 75%)" in text
    assert text.splitlines()[-2].split() == ["0", "50.361000", "-4.153800", "-434.0", "546.0"]
    assert "lat_deg" not in planfmt.format_path(example("plan_path"), waypoints=False)
    assert "held" not in text
    held = example("plan_path")
    held["risk"] |= {"ra": 3, "alpha": 0.8, "ra_assessed": 1}
    assert "RA 3 (" in (t := planfmt.format_path(held)) and "held (assessed RA 1)" in t


def test_plan_error_shown_plainly() -> None:
    err = validate("plan_error", example("plan_error"))
    assert planfmt.format_plan_error(err) == (
        "planner refused the request: goal cell (146, 269) is land [goal_on_land]")


def test_geojson_is_lon_lat() -> None:
    path = example("plan_path")
    gj = planfmt.path_geojson(path)
    line, start, goal = gj["features"]
    assert line["geometry"] == {"type": "LineString",
                                "coordinates": [[-4.1538, 50.361], [-4.1498, 50.3488]]}
    assert line["properties"]["length_m"] == 1389.0 and line["properties"]["risk"]["ra"] == 0
    assert start["geometry"]["coordinates"] == [-4.1538, 50.361]
    assert goal["properties"]["name"] == "goal"
    assert goal["geometry"] == {"type": "Point", "coordinates": [-4.1498, 50.3488]}
    json.dumps(gj)  # serialisable


def test_gpx_route_round_trips() -> None:
    path = example("plan_path")
    gpx = gpxpy.parse(planfmt.path_gpx(path))
    (route,) = gpx.routes
    assert [(p.latitude, p.longitude) for p in route.points] == [(50.361, -4.1538),
                                                                 (50.3488, -4.1498)]
    assert route.name == "plan 1" and "1389 m" in route.description


def test_watch_screen() -> None:
    s = views.WatchState(max_alerts=2, started=100.0)
    empty = views.render_watch(s, 101.5)
    assert empty[0] == "link         nothing received yet (1.5 s, wall clock)"
    assert empty[1].startswith("position     waiting")
    # stamps neither 0 nor 1 s: a sign or a unit slip in the times shown is not hidden
    s.on("fused", {**example("nav_fused"), "stamp_ns": 7_500_000_000}, 101.0)
    s.on("cr", example("confidence_rate"), 101.0)
    s.on("risk", example("risk_assessment"), 101.0)
    s.on("path", {**example("plan_path"), "stamp_ns": 4_500_000_000}, 101.0)
    for i in range(3):
        s.on("alerts", {**example("monitor_alert"), "reason": f"alert {i}",
                        "stamp_ns": (20 + i) * 1_000_000_000}, 101.0)
    lines = views.render_watch(s, 101.2)
    assert lines[0] == "link         last message 0.2 s ago (wall clock)"
    assert lines[1].startswith("t       7.5 s   position 50.357400,-4.152100")
    assert "heading 60 deg" in lines[1]
    assert lines[2] == "CR            97.5 %  (update)"
    assert lines[3].startswith("risk grade   RA 1 (grade I)  alpha 0.076")
    assert lines[4] == "plan         #1 (initial) 1389 m 3 s old"  # older than the fused state
    assert [ln.split(": ")[-1] for ln in lines[6:]] == ["alert 2", "alert 1"]
    assert [ln.split()[:3] for ln in lines[6:]] == [["t", "22.0", "s"], ["t", "21.0", "s"]]
    assert "STALE" not in "\n".join(lines)


def test_watch_marks_what_stopped_arriving() -> None:
    """One fused and one CR message, then silence: the values stay (from their own stamps, "GPS
    age 0.0 s" too) but the screen says, in wall time, that they are old."""
    s = views.WatchState(started=0.0)
    assert views.render_watch(s, 4.0)[0] == (
        "link         nothing received yet (4.0 s, wall clock)")
    s.on("fused", {**example("nav_fused"), "gps_age_s": 0.0}, 10.0)
    s.on("cr", example("confidence_rate"), 10.0)
    assert "STALE" not in "\n".join(views.render_watch(s, 10.9))
    link, pos, cr, *_ = views.render_watch(s, 12.0)  # fused (10 Hz) is 1 s late, CR not yet
    assert link == "link         last message 2.0 s ago (wall clock)"
    assert pos.endswith("GPS age 0.0 s  STALE 2.0 s") and "STALE" not in cr
    link, pos, cr, *_ = views.render_watch(s, 16.0)
    assert link.startswith("link         STALE: no message for 6.0 s (wall clock)")
    assert pos.endswith("STALE 6.0 s") and cr.endswith("(update)  STALE 6.0 s")
    s.on("fused", example("nav_fused"), 16.5)  # it comes back
    link, pos, cr, *_ = views.render_watch(s, 16.6)
    assert "STALE" not in link + pos and "STALE" in cr


def _beat(uptime: float, received: int, published: int, rejected: dict | None = None,
          state: str = "running") -> dict:
    return validate("service_health", {
        "stamp_ns": 0, "source": "fusion", "service": "fusion", "state": state,
        "uptime_s": uptime, "received": {"gps_fix": received},
        "published": {"nav_fused": published}, "rejected": rejected or {}, "details": {}})


def test_status_rates_from_two_heartbeats() -> None:
    # 2 s apart, rates unlike the averages since the start (a 1 s gap and rates equal to them
    # hid a * for the / by the gap, and using the averages with two heartbeats)
    beats = [_beat(10.0, 10, 100), _beat(12.0, 11, 130, {"gps_fix: stale": 2, "imu: nan": 5})]
    (row,) = views.status_rows(["fusion"], {"fusion": beats})
    assert (row.alive, row.state, row.in_rate, row.out_rate, row.rejected) == (
        True, "running", 0.5, 15.0, 7)
    assert row.reasons == [("imu: nan", 5), ("gps_fix: stale", 2)]
    (one,) = views.status_rows([], {"fusion": beats[:1]})
    assert one.in_rate == 1.0 and one.out_rate == 10.0 and not one.alive  # average since start


def test_status_table_and_exit_code() -> None:
    rows = views.status_rows(["fusion", "planner"],
                             {"fusion": [_beat(4.0, 0, 4)], "monitor": [_beat(9.0, 0, 9)]})
    text = views.format_status(rows)
    lines = text.splitlines()
    assert lines[0].split() == ["service", "alive", "state", "up", "s", "in/s", "out/s",
                                "rejected", "top", "reasons"]
    assert lines[1].split() == ["fusion", "yes", "running", "4", "0.0", "1.0", "0", "-"]
    assert lines[2].split() == ["monitor", "NO", "running", "9", "0.0", "1.0", "0", "-"]
    assert lines[3].split() == ["planner", "yes", "-", "-", "-", "-", "0", "-"]
    assert views.status_exit_code(rows) == 1  # planner alive but no heartbeat yet
    ok = views.status_rows(["fusion"], {"fusion": [_beat(4.0, 0, 4)]})
    assert views.status_exit_code(ok) == 0
    assert views.status_exit_code(views.status_rows([], {})) == 1
    assert views.format_status([]).startswith("no service is alive and no health was received")
