"""The planner process on plymouth_4000, where a full-field march takes seconds:
1. a plan query that takes seconds does not hold up the replan loop (replans keep coming at
   the stamps the interval rule gives while the query is being computed);
2. SIGTERM during a seconds-long replan: the process exits within 2 s, without waiting for it.
One process for both (loading the 4000² chart costs 3–8 s)."""

from __future__ import annotations

import json
import threading
import time

from schemas.registry import FUSED, PATH, RISK
from tests.conftest import wait_until
from tests.planner.test_planner_service import fused, query, request
from usv import procs
from usv.bus import Bus
from usv.geo import GeoReference
from usv.session import ZenohSettings, open_session

# bench/planner_common.py's "scaled" route on plymouth_4000 (both water cells): λ = 0 there
# freezes ~8.4 M cells, 1.2–5 s on this machine (bench/RESULTS.md)
START, GOAL = (1128, 904), (1696, 3624)
NEAR_GOAL = (1846.5, 3624.5)  # open water 150 cells east of the goal: a replan takes ms


def test_big_chart_queries_and_sigterm(router, tmp_path, shared) -> None:
    png = shared / "data/plymouth/plymouth_4000.png"
    geo = GeoReference.from_sidecar(json.loads(png.with_suffix(".json").read_text()))
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    got: dict[str, list[dict]] = {"path": [], "risk": []}
    for t in (PATH, RISK):
        bus.subscribe(t, lambda topic, m: got[topic.name].append(m))
    pub = bus.publisher(FUSED)
    log = tmp_path / "planner.log"
    p = procs.spawn_service("planner", router, log=log,
                            extra=["--chart", str(png), "--goal-cell", f"{GOAL[0]},{GOAL[1]}",
                                   "--heuristic-lambda", "0", "--replan-interval-s", "2"])
    try:
        # the queryable is declared once the chart is loaded
        assert wait_until(lambda: list(session.get(PATH.key, timeout=1.0)), 90), log.read_text()
        pub.put(fused(geo, 0.0, NEAR_GOAL))
        assert wait_until(lambda: got["path"], 20), log.read_text()

        # 1. a full-field query (λ = 0 across the map) while fused messages keep coming
        reply: list = []
        slow = request({"cell": list(GOAL)}, {"cell": list(START)}, **{"lambda": 0.0})
        q = threading.Thread(target=lambda: reply.append(query(session, slow, 120.0)), daemon=True)
        q.start()
        n0, k = len(got["path"]), 0  # fused stamps k / 2 s: a replan every 4th (2 s)
        during = 0  # replans that arrived while the query was still being answered
        while not reply and k < 2000:  # 0.05 s apart: 100 s at most
            k += 1
            pub.put(fused(geo, k / 2, NEAR_GOAL))
            time.sleep(0.05)
            if not reply:
                during = len(got["path"]) - n0
        q.join(120)
        assert reply and reply[0][0] == "ok", reply
        assert reply[0][1]["cells_visited"] > 5_000_000  # it was the slow full-field march
        assert during >= 2, (during, reply[0][1]["compute_ms"])
        want = [float(s) for s in range(0, k // 2 + 1, 2)]  # every 2 s of sim time
        assert wait_until(lambda: len(got["path"]) >= len(want), 20), (len(want), len(got["path"]))
        time.sleep(0.2)
        assert [m["stamp_ns"] / 1e9 for m in got["path"]] == want
        stamp = k / 2

        # 2. SIGTERM while the vessel's own replan is a full-field march
        n = len(got["risk"])
        # the replan interval (2 s) on: a replan, the first message of a pause would not be
        pub.put(fused(geo, stamp + 2.0, (START[0] + 0.5, START[1] + 0.5)))
        # risk_assessment is published as the replan starts, its path when it ends
        assert wait_until(lambda: len(got["risk"]) > n, 20, step=0.01), log.read_text()
        n_paths = len(got["path"])
    finally:
        elapsed = procs.stop(p)
        time.sleep(0.2)  # a path sent just before the exit would have arrived by now
        session.close()
    assert len(got["path"]) == n_paths, "the replan ended before SIGTERM: nothing was tested"
    assert p.returncode == 0 and elapsed < 2.0, (elapsed, log.read_text())
