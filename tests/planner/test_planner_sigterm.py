"""SIGTERM while the planner process is in a seconds-long replan (plymouth_4000, full field at
λ = 0 across most of the map): it exits within 2 s, without waiting for the replan."""

from __future__ import annotations

import json
import time

from schemas.registry import FUSED, PATH, RISK
from tests.conftest import wait_until
from tests.planner.test_planner_service import fused
from usv import procs
from usv.bus import Bus
from usv.geo import GeoReference
from usv.session import ZenohSettings, open_session

# bench/planner_common.py's "scaled" route on plymouth_4000 (both water cells): λ = 0 there
# freezes ~8.4 M cells, 1.2–5 s on this machine (bench/RESULTS.md)
START, GOAL = (1128.5, 904.5), "1696,3624"


def test_sigterm_during_long_replan(router, tmp_path, shared) -> None:
    png = shared / "data/plymouth/plymouth_4000.png"
    geo = GeoReference.from_sidecar(json.loads(png.with_suffix(".json").read_text()))
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    got: dict[str, list[dict]] = {"path": [], "risk": []}
    for t in (PATH, RISK):
        bus.subscribe(t, lambda topic, m: got[topic.name].append(m))
    log = tmp_path / "planner.log"
    p = procs.spawn_service("planner", router, log=log,
                            extra=["--chart", str(png), "--goal-cell", GOAL,
                                   "--heuristic-lambda", "0"])
    try:
        # the queryable is declared once the chart is loaded (about 8 s at 4000²)
        assert wait_until(lambda: list(session.get(PATH.key, timeout=1.0)), 90), log.read_text()
        bus.publisher(FUSED).put(fused(geo, 1.0, START))
        # risk_assessment is published as the replan starts, its path when it ends
        assert wait_until(lambda: got["risk"], 20, step=0.01), log.read_text()
    finally:
        t0 = time.monotonic()
        elapsed = procs.stop(p)
        time.sleep(0.2)  # a path sent just before the exit would have arrived by now
        session.close()
    assert not got["path"], "the replan ended before SIGTERM: the test did not test anything"
    assert p.returncode == 0 and elapsed < 2.0, (elapsed, time.monotonic() - t0, log.read_text())
