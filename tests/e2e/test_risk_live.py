"""The running planner makes alpha larger when the CR is lower at the same obstacle distance
(paper §IV-C.1, Table II): a real router and planner process on Plymouth Sound, the vessel held
at one cell near Drake's Island while the CR it is told drops from 85 % to 55 %."""

from __future__ import annotations

import threading

from schemas.registry import CR, FUSED, RISK, example
from tests.conftest import fused_at, wait_until
from usv import chart as chart_mod
from usv import procs
from usv.bus import Bus
from usv.session import ZenohSettings, open_session

S = 1_000_000_000
CELL = (185.5, 230.5)  # water, about 35 cells from the island: w(Obs) = 0.13 with d_safe 40


def test_alpha_rises_as_cr_falls_at_equal_distance(router, shared, tmp_path) -> None:
    chart_path = shared / "data/plymouth/plymouth_500.png"
    chart = chart_mod.load(chart_path)
    d = chart.distance_at(*CELL)
    assert 30 < d < 40
    planner = procs.spawn_service("planner", router, log=tmp_path / "planner.log", extra=[
        "--chart", str(chart_path), "--replan-interval-s", "1", "--goal-cell", "212,453"])
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    lock = threading.Lock()
    risks: list[dict] = []

    def keep(_t, m: dict) -> None:
        with lock:
            risks.append(m)

    bus.subscribe(RISK, keep)
    fused_pub, cr_pub = bus.publisher(FUSED), bus.publisher(CR)

    def fused(t_ns: int) -> dict:
        return fused_at(chart.geo, t_ns / S, CELL)

    def cr(t_ns: int, pct: float) -> dict:
        return {**example("confidence_rate"), "stamp_ns": t_ns, "cr_pct": pct}

    try:
        assert wait_until(lambda: "planner" in bus.alive_services(), 60)
        t = 0
        for pct in (85.0, 55.0):
            n = len(risks)
            # a CR and a fused state every 0.5 s of sensor time until a plan is made under it
            while not wait_until(lambda n=n, pct=pct: any(
                    m["cr_pct"] == pct for m in risks[n:]), 0.3, step=0.05):
                t += S // 2
                cr_pub.put(cr(t, pct))
                fused_pub.put(fused(t))
                assert t < 200 * S, (tmp_path / "planner.log").read_text()[-2000:]
            t += S // 2
        high = next(m for m in risks if m["cr_pct"] == 85.0)
        low = next(m for m in risks if m["cr_pct"] == 55.0)
        assert high["min_dobs_cells"] == low["min_dobs_cells"] == d
        assert high["ra"] >= 1 and low["ra"] >= 1
        assert low["w_cr"] > high["w_cr"] and low["alpha"] > high["alpha"]
    finally:
        procs.stop(planner)
        session.close()
