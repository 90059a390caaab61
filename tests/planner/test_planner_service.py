"""The planner as a real process on a real router: fused/CR in, paths out, the queryable."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import zenoh

from schemas.registry import CR, FUSED, HEALTH, MAP, PATH, PLAN_ERROR, PROGRESS, RISK
from tests.conftest import fused_at as fused
from tests.conftest import wait_until
from usv import chart as chart_mod
from usv import procs
from usv.bus import Bus
from usv.codec import decode, encode
from usv.session import ZenohSettings, open_session


def lagoon_chart(path) -> chart_mod.Chart:
    """A 200 x 200 chart: open water, an island in the middle, a lagoon walled off by land."""
    img = np.full((200, 200), 60, dtype=np.uint8)  # water: dark
    img[90:111, 90:111] = 210  # the island
    img[145:176, 15:46] = 210  # the lagoon's wall ...
    img[150:171, 20:41] = 60  # ... and its water, cut off from the sea
    cv2.imwrite(str(path), img)
    sidecar = {"width": 200, "height": 200, "cell_m": 4.0, "center_lat": 50.1,
               "center_lon": -4.5, "default_start_xy": [20, 20], "default_goal_xy": [180, 180]}
    path.with_suffix(".json").write_text(json.dumps(sidecar))
    return chart_mod.load(path)




def cr(stamp_s: float, pct: float) -> dict:
    return {"stamp_ns": int(stamp_s * 1e9), "source": "test", "cr_pct": pct, "mode": "outage",
            "components": [], "weights": [1 / 3, 1 / 3, 1 / 3], "gps_age_s": 1.0}


def query(session: zenoh.Session, payload: bytes | None,
          timeout: float = 10.0) -> tuple[str, dict]:
    kw = {} if payload is None else {"payload": payload}
    replies = list(session.get(PATH.key, timeout=timeout, **kw))
    assert len(replies) == 1, replies
    r = replies[0]
    if r.ok is not None:
        return "ok", decode(PATH.schema, r.ok.payload.to_bytes())
    return "err", decode(PLAN_ERROR.schema, r.err.payload.to_bytes())


def request(goal: dict, start: dict | None = None, **extra) -> bytes:
    msg = {"stamp_ns": 0, "source": "test", "goal": goal, **extra}
    if start is not None:
        msg["start"] = start
    return encode("plan_request", msg)


def test_planner_process(router, tmp_path) -> None:
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    got: dict[str, list[dict]] = {"path": [], "risk": [], "map": []}
    for t in (PATH, RISK, MAP):
        bus.subscribe(t, lambda topic, m: got[topic.name].append(m))
    health: list[dict] = []
    bus.subscribe(HEALTH, lambda _t, m: health.append(m), key=bus.key(HEALTH, service="planner"))
    pub_f, pub_c = bus.publisher(FUSED), bus.publisher(CR)
    chart = lagoon_chart(tmp_path / "lagoon.png")
    geo = chart.geo
    log = tmp_path / "planner.log"
    p = procs.spawn_service("planner", router, log=log,
                            extra=["--chart", str(tmp_path / "lagoon.png"),
                                   "--replan-interval-s", "2", "--near-goal-radius-cells", "20"])
    try:
        assert wait_until(lambda: "planner" in bus.alive_services(0.5), 60), log.read_text()
        # the liveliness token comes before the chart is loaded and the queryable declared
        assert wait_until(lambda: list(session.get(PATH.key, timeout=1.0)), 30), log.read_text()
        # before any position: latest → no_plan, a request without start → no_position
        assert query(session, None)[0] == "err"
        assert query(session, None)[1]["code"] == "no_plan"
        kind, e = query(session, request({"cell": [180, 180]}))
        assert (kind, e["code"]) == ("err", "no_position")

        # the initial plan at the first fused position, CR good
        pub_c.put(cr(0.5, 95.0))
        time.sleep(0.3)
        pub_f.put(fused(geo, 1.0, (20.5, 20.5)))
        assert wait_until(lambda: got["path"], 20), log.read_text()
        first = got["path"][0]
        assert first["reason"] == "initial" and first["plan_id"] == 1
        assert first["map_id"] == chart.map_id
        assert first["cells"][0] == [20.5, 20.5] and first["goal_cell"] == [180.5, 180.5]
        assert len(first["en_m"]) == len(first["cells"]) == len(first["latlon_deg"])
        # (20, 20) is 20 cells from the map edge but the edge is not land: no obstacle within
        # d_safe = 40 of it → RA 0, the plain grid; the path avoids the island
        assert first["risk"]["ra"] == 0 and first["risk"]["alpha"] == 0.0
        assert all(chart.is_free(x, y) for x, y in first["cells"])
        assert first["length_m"] > 160 * 2 ** 0.5 * 4.0
        assert wait_until(lambda: got["risk"] and got["map"], 5)

        # interval of SIMULATION time: 1 s later nothing, 2 s later a replan
        n = len(got["path"])
        pub_f.put(fused(geo, 2.0, (22.5, 22.5)))
        time.sleep(0.5)
        assert len(got["path"]) == n
        pub_f.put(fused(geo, 3.1, (24.5, 24.5)))
        assert wait_until(lambda: len(got["path"]) > n, 10)
        assert got["path"][-1]["reason"] == "interval"

        # a drop in CR near the island changes the risk grade: immediate replans (the two keys
        # may arrive in either order: RA 2 on the way is fine), map republished (alpha changed)
        n = len(got["path"])
        pub_c.put(cr(3.2, 10.0))
        pub_f.put(fused(geo, 3.3, (85.5, 85.5)))  # now 5 cells off the island
        assert wait_until(lambda: any(m["risk"]["ra"] == 3 for m in got["path"][n:]), 10)
        new = got["path"][n:]
        assert all(m["reason"] == "grade_change" for m in new), new
        last = new[-1]
        assert last["risk"]["ra"] == 3 and last["risk"]["alpha"] == 0.8
        assert wait_until(lambda: got["map"][-1]["alpha"] == 0.8, 5)

        # out-of-order fused message: rejected, counted in health, no replan, no crash
        n = len(got["path"])
        pub_f.put(fused(geo, 0.1, (100.5, 150.5)))
        assert wait_until(lambda: health and health[-1]["rejected"].get(
            "nav_fused: out of order") == 1, 5), health[-1:]
        assert len(got["path"]) == n

        # the queryable: latest
        kind, latest = query(session, None)
        assert kind == "ok" and latest["plan_id"] == got["path"][-1]["plan_id"]
        # a new plan by lat/lon goal, from the vessel, with λ and α given
        lat, lon = geo.cell_to_latlon(150.5, 150.5)
        kind, q = query(session, request({"lat_deg": lat, "lon_deg": lon}, alpha=0.2,
                                         **{"lambda": 0.5}))
        assert kind == "ok" and q["reason"] == "query", q
        assert q["lambda"] == 0.5 and q["risk"]["alpha"] == 0.2
        assert abs(q["goal_cell"][0] - 150.5) < 1e-6 and abs(q["goal_cell"][1] - 150.5) < 1e-6
        # from a given start cell
        kind, q2 = query(session, request({"cell": [180, 180]}, {"cell": [20, 20]}))
        assert kind == "ok" and q2["start_cell"] == [20.5, 20.5]
        # every error code that a request can trigger
        cases = {
            "off_map": request({"cell": [900, 10]}),
            "goal_on_land": request({"cell": [100, 100]}),  # the island
            "start_on_land": request({"cell": [180, 180]}, {"cell": [100, 100]}),
            "unreachable": request({"cell": [30, 160]}),  # inside the lagoon
            "malformed_request": b"\x93not a request",
        }
        wrong_schema = encode("plan_request", {"stamp_ns": 0, "source": "t",
                                               "goal": {"cell": [1, 2]}})[:-3]
        for code, payload in cases.items():
            kind, e = query(session, payload)
            assert (kind, e["code"]) == ("err", code), (code, e)
        kind, e = query(session, wrong_schema)
        assert (kind, e["code"]) == ("err", "malformed_request")
        kind, e = query(session, encode("compass_heading", _compass()))
        assert (kind, e["code"]) == ("err", "malformed_request")

        # still alive and planning after all that
        n = len(got["path"])
        pub_f.put(fused(geo, 6.0, (30.5, 30.5)))
        assert wait_until(lambda: len(got["path"]) > n, 10)
        assert p.poll() is None
        assert query(session, None)[0] == "ok"
    finally:
        elapsed = procs.stop(p)
        session.close()
    assert p.returncode == 0 and elapsed < 2.0, log.read_text()


def _compass() -> dict:
    from schemas.registry import load_schema

    return load_schema("compass_heading")["examples"][0]


_SLOW_START = """
import atexit, sys, time
from services.planner import planning
from services.planner.__main__ import main

def slow_warm_up():  # the kernels and a 4000² chart take seconds: SIGTERM comes meanwhile
    # a native library's teardown that waits for this busy thread at the interpreter's exit
    # (OpenCV's, numba's): the exit then hung past the stack dump at 1.9 s, or aborted
    # ("terminate called without an active exception", SIGABRT: 2 of 15 SIGTERMs while
    # plymouth_4000 loaded)
    atexit.register(time.sleep, 3.0)
    time.sleep(60)

planning.warm_up = slow_warm_up
sys.exit(main(sys.argv[1:]))
"""


def test_sigterm_while_starting_exits_at_once_without_the_interpreters_exit(router,
                                                                            tmp_path) -> None:
    lagoon_chart(tmp_path / "lagoon.png")
    log = tmp_path / "planner.log"
    p = procs.spawn(["-c", _SLOW_START, "--connect", router, "--chart",
                     str(tmp_path / "lagoon.png")], log=log)
    try:
        assert wait_until(lambda: log.exists() and "up (namespace" in log.read_text(), 60)
        time.sleep(0.3)
    finally:
        elapsed = procs.stop(p)
    assert p.returncode == 0 and elapsed < 2.0, (elapsed, log.read_text())


def _planner_on_lagoon(router: str, tmp_path: Path, *extra: str) -> tuple:
    """The planner process on the lagoon chart: (process, its log file, the chart's geo)."""
    geo = lagoon_chart(tmp_path / "lagoon.png").geo
    log = tmp_path / "planner.log"
    p = procs.spawn_service("planner", router, log=log,
                            extra=["--chart", str(tmp_path / "lagoon.png"), *extra])
    return p, log, geo


def test_planner_process_refuses_a_stay_on_land_once(router, tmp_path) -> None:
    # 3 s of fixes at 10 Hz on the island (beyond start_snap_cells): one counted rejection, the
    # refusal's risk message at its first fix and again every replan_interval_s (2 s), and the
    # health "degraded" with details.refusing while it lasts; back in water, a plan at once
    # (docs/planner.md, *One decision per fused message*)
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    got: dict[str, list[dict]] = {"path": [], "risk": [], "progress": [], "health": []}
    for t in (PATH, RISK, PROGRESS):
        bus.subscribe(t, lambda topic, m: got[topic.name].append(m))
    bus.subscribe(HEALTH, lambda _t, m: got["health"].append(m),
                  key=bus.key(HEALTH, service="planner"))
    pub_f, pub_c = bus.publisher(FUSED), bus.publisher(CR)
    p, log, geo = _planner_on_lagoon(router, tmp_path, "--replan-interval-s", "2",
                                     "--cr-max-age-s", "0")

    def decided(stamp_s: float) -> bool:
        return any(m["stamp_ns"] == int(stamp_s * 1e9) for m in got["progress"])

    def health(**want) -> dict | None:
        h = got["health"][-1] if got["health"] else None
        return h if h and all(f(h) for f in want.values()) else None

    try:
        assert wait_until(lambda: list(session.get(PATH.key, timeout=1.0)), 60), log.read_text()
        pub_c.put(cr(0.0, 95.0))
        pub_f.put(fused(geo, 0.0, (20.5, 20.5)))
        assert wait_until(lambda: got["path"], 20), log.read_text()
        for k in range(30, 60):
            pub_f.put(fused(geo, k / 10, (100.5, 100.5)))
        assert wait_until(lambda: decided(5.9), 10), log.read_text()
        assert wait_until(lambda: len(got["risk"]) >= 3, 5), got["risk"]  # keys: any order
        assert [(m["stamp_ns"] / 1e9, m["ra"]) for m in got["risk"]] == [
            (0.0, 0), (3.0, 2), (5.0, 2)]
        assert wait_until(lambda: health(
            state=lambda h: h["state"] == "degraded",
            fixes=lambda h: (h["details"]["refusing"] or {}).get("fixes") == 30), 5), \
            got["health"][-1:]
        h = got["health"][-1]
        assert h["rejected"] == {"replan: start_on_land": 1}
        assert h["details"]["refusing"]["since_s"] == 3.0
        assert h["details"]["refusing"]["code"] == "start_on_land"
        assert len(got["path"]) == 1
        pub_f.put(fused(geo, 6.0, (20.5, 20.5)))
        assert wait_until(lambda: len(got["path"]) == 2, 10), log.read_text()
        # II assessed on land holds grade_clear_s (5 s) in water: a grade change from the 0 path
        assert (got["path"][-1]["reason"], got["path"][-1]["risk"]["ra"]) == ("grade_change", 2)
        assert wait_until(lambda: health(state=lambda h: h["state"] == "running",
                                         over=lambda h: h["details"]["refusing"] is None), 5)
        assert got["health"][-1]["rejected"] == {"replan: start_on_land": 1}
    finally:
        elapsed = procs.stop(p)
        session.close()
    assert p.returncode == 0 and elapsed < 2.0, log.read_text()


def test_planner_process_refusal_ends_with_a_rebase_on_cr_messages(router, tmp_path) -> None:
    # refusing on the island, then the CR's clock goes back (3 behind in a row: a re-base,
    # docs/planner.md *Time base*): the refusal ends with the old base, and the health says so
    # at once, before any fused message on the new base
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    health: list[dict] = []
    bus.subscribe(HEALTH, lambda _t, m: health.append(m), key=bus.key(HEALTH, service="planner"))
    pub_f, pub_c = bus.publisher(FUSED), bus.publisher(CR)
    p, log, geo = _planner_on_lagoon(router, tmp_path, "--resync-after", "3",
                                     "--cr-max-age-s", "0")
    try:
        assert wait_until(lambda: list(session.get(PATH.key, timeout=1.0)), 60), log.read_text()
        pub_c.put(cr(10.0, 95.0))
        for k in range(100, 110):
            pub_f.put(fused(geo, k / 10, (100.5, 100.5)))
        assert wait_until(lambda: health and health[-1]["state"] == "degraded"
                          and health[-1]["details"]["refusing"] is not None, 10), health[-1:]
        for k in range(3):
            pub_c.put(cr(0.1 * (k + 1), 95.0))
        assert wait_until(lambda: health[-1]["details"]["time_rebases"] == 1, 10), \
            log.read_text()
        assert wait_until(lambda: health[-1]["state"] == "running"
                          and health[-1]["details"]["refusing"] is None, 5), health[-1:]
    finally:
        elapsed = procs.stop(p)
        session.close()
    assert p.returncode == 0 and elapsed < 2.0, log.read_text()
