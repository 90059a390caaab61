"""End to end: a scenario through router + all four services as real processes, then the report.

The Plymouth scenario is the paper's experiment (Table III); the harbour scenario the same on the
project's own generated chart. Each runs at 20x until the simulated vessel arrives.
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from schemas.registry import RISK, TRUTH
from tests.conftest import wait_until
from usv import chart as chart_mod
from usv import procs
from usv.bus import Bus
from usv.report import cli as report_cli
from usv.session import ZenohSettings, open_session

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("monitor", "planner", "fusion", "sensors")


def _run(scenario: str, chart: str, tmp: Path, timeout_s: float = 240.0) -> dict:
    port = procs.free_port()
    router = procs.spawn_router(port, log=tmp / "router.log")
    procs.wait_for_port(port)
    endpoint = procs.loopback_endpoint(port)
    env = {"USV_VESSEL_CHART": chart, "USV_SENSORS_SPEED_FACTOR": "20",
           "USV_PLANNER_REPLAN_INTERVAL_S": "20", "USV_MONITOR_LOG_DIR": str(tmp / "rec")}
    lock = threading.Lock()
    seen: dict[str, list[dict]] = {"truth": [], "risk": []}

    def keep(topic, msg) -> None:
        with lock:
            seen[topic.name].append(msg)

    session = open_session(ZenohSettings(connect=[endpoint]))
    bus = Bus(session)
    bus.subscribe(TRUTH, keep)
    bus.subscribe(RISK, keep)
    children = [procs.spawn_service(n, endpoint, extra=["--settings", str(ROOT / scenario)],
                                    env=env, log=tmp / f"{n}.log") for n in SERVICES]
    try:
        arrived = wait_until(lambda: bool(seen["truth"]) and
                             seen["truth"][-1]["state"] == "arrived", timeout_s, step=0.5)
    finally:
        for p in children:
            procs.stop(p)
        bus.close()
        session.close()
        procs.stop(router)
    logs = {n: (tmp / f"{n}.log").read_text()[-3000:] for n in SERVICES}
    assert arrived, f"vessel did not arrive in {timeout_s} s wall; logs: {logs}"
    assert all(p.returncode == 0 for p in children), logs
    rec = sorted((tmp / "rec").glob("*.mcap"))
    return {"truth": seen["truth"], "risk": seen["risk"], "rec": rec}


def _never_on_land(truth: list[dict], chart: chart_mod.Chart) -> None:
    on_land = [m for m in truth
               if not chart.is_free(*chart.geo.en_to_cell(m["east_m"], m["north_m"]))]
    assert not on_land, f"{len(on_land)} true positions on land, first {on_land[0]}"


def _alpha_grows_as_cr_falls(risk: list[dict]) -> int:
    """At (nearly) equal obstacle distance, a lower CR never gives a smaller alpha; returns the
    number of pairs where it gave a strictly larger one."""
    strict = 0
    for a in risk:
        for b in risk:
            same_place = (a["ra"] and b["ra"] and a["d_safe_cells"] == b["d_safe_cells"]
                          and abs(a["min_dobs_cells"] - b["min_dobs_cells"]) <= 2.0
                          and (a["w_obs"] >= 0.5) == (b["w_obs"] >= 0.5))
            if same_place and a["cr_pct"] <= b["cr_pct"] - 10:
                slack = abs(a["w_obs"] - b["w_obs"]) / 2 + 1e-9  # from the 2-cell tolerance
                assert a["alpha"] >= b["alpha"] - slack, (a, b)
                strict += a["alpha"] > b["alpha"] + slack
    return strict


def _report(rec: list[Path], chart_path: str, tmp: Path) -> str:
    assert rec, "the monitor wrote no recording"
    out = tmp / "report.html"
    assert report_cli.main([*map(str, rec), "--chart", chart_path, "-o", str(out)]) == 0
    page = out.read_text()
    assert page.count("data:image/png;base64,") >= 3
    return page


def test_plymouth_scenario_end_to_end(shared, tmp_path) -> None:
    chart_path = str(shared / "data/plymouth/plymouth_500.png")
    run = _run("scenarios/plymouth.toml", chart_path, tmp_path)
    _never_on_land(run["truth"], chart_mod.load(chart_path))
    risk = run["risk"]
    assert any(m["ra"] >= 1 for m in risk), "never any collision risk near Drake's Island"
    assert _alpha_grows_as_cr_falls(risk) >= 1, "no two plans at equal distance and unequal CR"
    page = _report(run["rec"], chart_path, tmp_path)
    assert "goal reached: <b>yes</b>" in page and "points on land: <b>0</b>" in page


@pytest.mark.parametrize("scenario", ["scenarios/harbour.toml"])
def test_default_harbour_scenario_end_to_end(scenario, tmp_path) -> None:
    run = _run(scenario, "default", tmp_path)
    _never_on_land(run["truth"], chart_mod.load("default"))
    assert any(m["ra"] >= 1 for m in run["risk"])
    page = _report(run["rec"], "default", tmp_path)
    assert "goal reached: <b>yes</b>" in page
