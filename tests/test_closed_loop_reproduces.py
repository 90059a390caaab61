"""A live closed-loop run in lockstep is the same whatever the machine's speed.

Two whole vessels (router shared; sensors, fusion and planner as real processes under the
namespaces ``fast`` and ``paced``) run the same degraded scenario at the same time: one as fast
as possible (speed_factor 0), one paced at 10x. The sensors run in lockstep with fusion and the
planner (``lockstep_with``): they start when both are alive, stay at most ``plan_delay_s`` of
simulation time ahead of the planner's usv/plan/progress and apply each plan at its stamp +
``plan_delay_s``. The two runs then have the same ground truth (the vessel followed the same
plans from the same sim times), fused states, CRs, risk and paths, message for message. A
free-running simulation at speed 0 would outrun the planner's first plan by seconds of sim time.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from schemas.registry import FUSED, PATH, TRUTH
from tests.conftest import wait_until
from tests.run_compare import OUTPUTS, Seen, first_difference, without_wall
from usv import procs
from usv.session import ZenohSettings, open_session

SIM_S = 45.0
DELAY_S = 0.5
SCENARIO = """
[[sensors.degradation]]
kind = "multipath"
range_m = 60.0
extra_m = 8.0
tau_s = 5.0

[[sensors.degradation]]
kind = "outage"
start_s = 12.0
end_s = 20.0

[[sensors.degradation]]
kind = "jump"
start_s = 28.0
end_s = 34.0
offset_en_m = [40.0, -30.0]
"""


def _vessel(router: str, tmp: Path, ns: str, speed: str) -> list:
    env = {"USV_SENSORS_SPEED_FACTOR": speed, "USV_SENSORS_DURATION_S": str(SIM_S),
           "USV_SENSORS_LOCKSTEP_WITH": "fusion,planner",
           "USV_SENSORS_PLAN_DELAY_S": str(DELAY_S)}
    extra = ["--namespace", ns, "--settings", str(tmp / "scenario.toml")]
    # sensors first: lockstep must hold the simulation until fusion and the planner are alive
    return [procs.spawn_service(n, router, extra=extra, env=env, log=tmp / f"{ns}_{n}.log")
            for n in ("sensors", "fusion", "planner")]


def test_lockstep_closed_loop_is_the_same_at_any_speed(router, tmp_path) -> None:
    (tmp_path / "scenario.toml").write_text(SCENARIO)
    session = open_session(ZenohSettings(connect=[router]))
    seen = {ns: Seen(session, ns) for ns in ("fast", "paced")}
    running = [*_vessel(router, tmp_path, "fast", "0"), *_vessel(router, tmp_path, "paced", "10")]
    try:
        def finished(ns: str) -> bool:
            truth = seen[ns].out[TRUTH.key]
            return bool(truth) and truth[-1]["stamp_ns"] >= (SIM_S - 0.2) * 1e9

        assert wait_until(lambda: finished("fast") and finished("paced"), 150, step=0.2), (
            (tmp_path / "fast_sensors.log").read_text()[-2000:])
        counts = None
        while counts != (now := {ns: s.count(FUSED) for ns, s in seen.items()}):
            counts = now  # fusion and the planner have worked through their input
            time.sleep(1.0)
        health = {ns: dict(s.health) for ns, s in seen.items()}
    finally:
        procs.stop_all(running)
        for s in seen.values():
            s.bus.close()
        session.close()

    fast, paced = (seen[ns].out for ns in ("fast", "paced"))
    paths = fast[PATH.key]
    assert len(paths) >= 3, "the planner replanned during the run"
    assert paths[0]["stamp_ns"] == 0, "the first plan is made at the first fused position"
    for ns in ("fast", "paced"):
        d = health[ns]["sensors"]["details"]
        assert d["lockstep_timeouts"] == 0 and d["late_plans"] == 0, d
        assert d["lockstep_with"] == ["fusion", "planner"], d
    # the vessel took the first plan at its stamp + plan_delay_s, not when it arrived: before
    # that it was holding at the start (no_plan = "hold"), then following the plan
    state = {m["stamp_ns"]: m["state"] for m in fast[TRUTH.key]}
    assert state[int((DELAY_S - 0.1) * 1e9)] == "holding", state[int((DELAY_S - 0.1) * 1e9)]
    assert state[int((DELAY_S + 0.1) * 1e9)] == "following"
    for t in (TRUTH, *OUTPUTS):
        diff = first_difference(without_wall(t.key, fast[t.key]),
                                without_wall(t.key, paced[t.key]))
        assert diff is None, f"{t.key}: {diff}"


def test_lockstep_runs_on_when_the_planner_is_gone(router, tmp_path) -> None:
    session = open_session(ZenohSettings(connect=[router]))
    seen = Seen(session)
    env = {"USV_SENSORS_SPEED_FACTOR": "5", "USV_SENSORS_LOCKSTEP_WITH": "fusion,planner",
           "USV_SENSORS_LOCKSTEP_TIMEOUT_S": "600"}  # only the liveliness check can free it
    running = {n: procs.spawn_service(n, router, env=env, log=tmp_path / f"{n}.log")
               for n in ("sensors", "fusion", "planner")}
    try:
        def sim_s() -> float:
            truth = seen.out[TRUTH.key]
            return truth[-1]["stamp_ns"] / 1e9 if truth else 0.0

        assert wait_until(lambda: sim_s() > 3.0, 90, step=0.2), (
            (tmp_path / "sensors.log").read_text()[-2000:])
        procs.stop(running["planner"], signal.SIGKILL)
        t_kill = sim_s()
        assert wait_until(lambda: sim_s() > t_kill + 10.0, 60, step=0.2), (
            (tmp_path / "sensors.log").read_text()[-2000:])
        assert wait_until(lambda: seen.health.get("sensors", {}).get("details", {}).get(
            "lockstep_timeouts") == 1, 10), seen.health.get("sensors")
    finally:
        procs.stop_all(list(running.values()))
        seen.bus.close()
        session.close()
