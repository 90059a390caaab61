"""Replaying a recorded run's sensor messages into fresh fusion and planner processes reproduces
their outputs.

Record: router, monitor, fusion, planner and the simulated sensors (20x, 40 s of sim time) as
real processes. Replay: ``usv log replay --keys 'usv/sensors/**'`` of that file, at 10x, into a
fresh fusion and planner under the namespace ``replay`` on the same router. Fusion
takes every sensor key through one subscriber, so its output is a function of the input order,
which the file keeps (one wildcard subscriber in the monitor) and the replay keeps (one session,
congestion control BLOCK): the replayed usv/nav/fused and usv/nav/cr must equal the recorded ones,
stamp for stamp. The planner decides to replan per fused message in publication order (whatever
the batching of its inbox), so its usv/plan/path and usv/plan/risk must equal the recorded ones
too, except ``compute_ms`` (wall-clock compute time), although the replay runs at half the
recording's speed. Not as fast as possible: once, in a full test run on a loaded machine, that
replay made 8 paths of 9 (not reproduced alone, nor beside two busy loops). The likely cause:
fusion then publishes thousands of messages a second, and Zenoh may drop samples (congestion
control "drop", right for live data) for a planner that is busy in a replan.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from schemas.registry import FUSED, PATH, TRUTH
from services.monitor.logfiles import LogReader
from tests.conftest import wait_until
from tests.run_compare import OUTPUTS, Seen, first_difference, without_wall
from usv import procs
from usv.session import ZenohSettings, open_session

SIM_S = 40.0  # seconds of simulated time recorded
ENV = {"USV_SENSORS_SPEED_FACTOR": "20", "USV_SENSORS_DURATION_S": str(SIM_S)}


def _record(endpoint: str, tmp: Path) -> list:
    session = open_session(ZenohSettings(connect=[endpoint]))
    seen = Seen(session)
    env = {**ENV, "USV_MONITOR_LOG_DIR": str(tmp / "rec")}
    first = [procs.spawn_service(n, endpoint, env=env, log=tmp / f"{n}.log")
             for n in ("monitor", "fusion", "planner")]
    sensors = None
    try:
        # every consumer subscribed before the first sensor message: the monitor and fusion
        # must see the same stream from its start
        assert wait_until(lambda: seen.ready("monitor", "fusion", "planner"), 60), seen.health
        sensors = procs.spawn_service("sensors", endpoint, env=env, log=tmp / "sensors.log")
        assert wait_until(lambda: seen.out[TRUTH.key]
                          and seen.out[TRUTH.key][-1]["stamp_ns"] >= (SIM_S - 0.2) * 1e9, 90,
                          step=0.2), (tmp / "sensors.log").read_text()[-2000:]
        n = -1
        while seen.count(FUSED) != n:  # fusion has worked through its input
            n = seen.count(FUSED)
            time.sleep(1.0)
        procs.stop_all([sensors, *first[1:]])
        procs.stop(first[0])  # the monitor last: it records everything
    finally:
        procs.stop_all([p for p in (sensors, *first) if p is not None])
        seen.bus.close()
        session.close()
    assert first[0].returncode == 0
    records = []
    for path in sorted((tmp / "rec").glob("*.mcap")):
        reader = LogReader(path)
        records += list(reader.records())
        assert reader.complete
    return records


def test_replayed_sensors_reproduce_fusion_and_planner_outputs(router, tmp_path) -> None:
    records = _record(router, tmp_path)
    recorded = {t.key: [r.json() for r in records if r.topic == t.key] for t in OUTPUTS}
    n_sensor = sum(r.topic.startswith("usv/sensors/") for r in records)
    assert n_sensor > SIM_S * 50 and len(recorded[FUSED.key]) > SIM_S * 5, (
        n_sensor, len(recorded[FUSED.key]))
    assert len(recorded[PATH.key]) >= 3, "the planner replanned during the run"

    session = open_session(ZenohSettings(connect=[router]))
    seen = Seen(session, "replay")
    fresh = [procs.spawn_service(n, router, extra=["--namespace", "replay"],
                                 log=tmp_path / f"replay_{n}.log") for n in ("fusion", "planner")]
    try:
        assert wait_until(lambda: seen.ready("fusion", "planner"), 60), seen.health
        out = subprocess.run(
            [sys.executable, "-m", "usv", "log", "replay", str(tmp_path / "rec"), "--speed", "10",
             "--connect", router, "--namespace", "replay", "--keys", "usv/sensors/**"],
            capture_output=True, text=True, timeout=120, cwd=procs.ROOT, env=procs.child_env(None))
        assert out.returncode == 0, out.stderr
        assert f"replayed {n_sensor} messages" in out.stdout, out.stdout
        for t in (FUSED, PATH):
            want = len(recorded[t.key])
            # on a failure, what the replay's fusion published and its planner received say
            # whether samples were lost on the way (Zenoh's congestion control "drop")
            assert wait_until(lambda t=t, want=want: seen.count(t) >= want, 60), (
                t.key, seen.count(t), want,
                {s: seen.health.get(s, {}).get(k) for s, k in (("fusion", "published"),
                                                               ("planner", "received"))})
        time.sleep(1.0)  # nothing more may come
    finally:
        procs.stop_all(fresh)
        seen.bus.close()
        session.close()
    for t in OUTPUTS:
        diff = first_difference(without_wall(t.key, recorded[t.key]),
                      without_wall(t.key, seen.out[t.key]))
        assert diff is None, f"{t.key}: {diff}"
