"""End to end: ``usv up --scenario FILE --stop-at-goal`` (router + all four services as real
processes), checked from the monitor's recording, then ``usv report`` on it.

The Plymouth scenario is the paper's experiment (Table III); the harbour scenario the same on the
project's own generated chart. Each runs at 20x until the simulated vessel arrives.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

from tests.conftest import SHARED
from usv import chart as chart_mod
from usv import procs
from usv.report import cli as report_cli

ROOT = Path(__file__).resolve().parents[2]


def _run(scenario: str, tmp: Path, chart: str | None = None, timeout_s: float = 300.0) -> dict:
    """Run the scenario to the goal; what it did is read back from the monitor's recording
    (the monitor starts first, so it has every message from the first one on)."""
    port = procs.free_port()
    env = {"USV_SENSORS_SPEED_FACTOR": "20", "USV_PLANNER_REPLAN_INTERVAL_S": "20"}
    if chart:
        env["USV_VESSEL_CHART"] = chart
    with open(tmp / "up.log", "wb") as out:
        up = subprocess.Popen([sys.executable, "-m", "usv", "up", "--port", str(port), "--quiet",
                               "--scenario", scenario, "--stop-at-goal", "--log-dir", str(tmp)],
                              cwd=ROOT, env=procs.child_env(env), start_new_session=True,
                              stdout=out, stderr=subprocess.STDOUT)
    try:
        up.wait(timeout=timeout_s)
    finally:
        procs.stop(up)
    names = ("up", "sensors", "fusion", "planner", "monitor")
    logs = {n: (tmp / f"{n}.log").read_text()[-2000:] for n in names if (tmp / f"{n}.log").exists()}
    assert up.returncode == 0, logs
    rec = sorted(tmp.glob("*.mcap"))
    seen: dict[str, list[dict]] = {"truth": [], "risk": []}
    for name, msg in report_cli.read_messages(rec):
        if name in seen:
            seen[name].append(msg)
    assert seen["truth"] and seen["truth"][-1]["state"] == "arrived", logs
    return {**seen, "rec": rec}


def _never_on_land(truth: list[dict], chart: chart_mod.Chart) -> None:
    on_land = [m for m in truth
               if not chart.is_free(*chart.geo.en_to_cell(m["east_m"], m["north_m"]))]
    assert not on_land, f"{len(on_land)} true positions on land, first {on_land[0]}"


def _ends_at(truth: list[dict], chart: chart_mod.Chart, goal_xy: tuple[int, int]) -> None:
    x, y = chart.geo.en_to_cell(truth[-1]["east_m"], truth[-1]["north_m"])
    assert math.hypot(x - goal_xy[0] - 0.5, y - goal_xy[1] - 0.5) < 3.0, (x, y)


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


def _cr_moves_as_in_table_iv(risk: list[dict]) -> None:
    """The degradation episodes make the CR move as in the paper's Table IV: below A = 75 %
    at some replans, and plans in risk grade 1 made with a CR between 50 % and 90 %."""
    assert min(m["cr_pct"] for m in risk) < 75.0
    assert max(m["cr_pct"] for m in risk) > 85.0
    assert any(m["ra"] == 1 and 50.0 <= m["cr_pct"] <= 90.0 for m in risk)


def _report(rec: list[Path], chart_path: str | None, tmp: Path) -> str:
    assert rec, "the monitor wrote no recording"
    out = tmp / "report.html"
    chart_args = ["--chart", chart_path] if chart_path else []
    assert report_cli.main([*map(str, rec), *chart_args, "-o", str(out)]) == 0
    page = out.read_text()
    assert page.count("data:image/png;base64,") >= 3
    assert "goal reached: <b>yes</b>" in page and "true track points on land: <b>0</b>" in page
    return page


def test_plymouth_scenario_end_to_end(shared, tmp_path) -> None:
    chart_path = str(shared / "data/plymouth/plymouth_500.png")
    beside = SHARED.resolve() == (ROOT.parent / "shared").resolve()
    # the scenario names ../shared/... itself; only a relocated shared/ needs telling
    run = _run("scenarios/plymouth.toml", tmp_path, chart=None if beside else chart_path)
    chart = chart_mod.load(chart_path)
    _never_on_land(run["truth"], chart)
    _ends_at(run["truth"], chart, (212, 453))  # Table III's goal
    risk = run["risk"]
    assert any(m["ra"] >= 1 for m in risk), "never any collision risk near Drake's Island"
    _cr_moves_as_in_table_iv(risk)
    # wherever two plans of the voyage were made at (nearly) the same distance with CRs 10
    # points apart, the lower CR got the larger alpha; whether the voyage offers such a pair
    # depends on timing, so tests/e2e/test_risk_live.py shows it on a held vessel
    _alpha_grows_as_cr_falls(risk)
    _report(run["rec"], chart_path, tmp_path)


def test_default_harbour_scenario_end_to_end(tmp_path) -> None:
    run = _run("scenarios/harbour.toml", tmp_path)
    chart = chart_mod.load("default")
    _never_on_land(run["truth"], chart)
    _ends_at(run["truth"], chart, (420, 440))
    assert any(m["ra"] >= 1 for m in run["risk"])
    _report(run["rec"], None, tmp_path)  # the default chart is found from the plans' map id
