"""Each degradation episode does what its scenario says, and only when and where it says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.sensors.settings import SensorsSettings
from services.sensors.sim.degradation import Episode, parse
from services.sensors.sim.engine import Simulation
from services.sensors.sim.offline import run
from services.sensors.sim.scenario import episodes
from usv.codec import validate

ROOT = Path(__file__).resolve().parents[2]

# at rest at the start cell (start_speed_mps 0), so its distance to land stays what it is
QUIET = {"gps_bias_m": 0.0, "gps_noise_m": 1.0, "seed": 11, "start_speed_mps": 0.0}


def _gps_errors(s: SensorsSettings, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(stamps s, east/north error m) of every fix against the truth at its stamp."""
    sim = Simulation(s)
    truth, fixes = {}, []
    for topic, msg in run(s, duration_s, chart=sim.chart):
        if topic.name == "truth":
            truth[msg["stamp_ns"]] = (msg["east_m"], msg["north_m"])
        elif topic.name == "gps":
            fixes.append(msg)
    t = np.array([f["stamp_ns"] / 1e9 for f in fixes])
    err = np.array([np.subtract(sim.geo.latlon_to_en(f["lat_deg"], f["lon_deg"]),
                                truth[f["stamp_ns"]]) for f in fixes])
    return t, err


def _near_land_cell(sim: Simulation, d_cells: float) -> list[float]:
    ys, xs = np.where((np.abs(sim.chart.distance - d_cells) < 0.3) & (sim.chart.free == 1)
                      & (np.arange(sim.chart.free.shape[0])[:, None] > 20))
    return [float(xs[0]), float(ys[0])]


def test_outage_stops_fixes_only_inside_its_window() -> None:
    s = SensorsSettings(**QUIET, degradation=[{"kind": "outage", "start_s": 30, "end_s": 60}])
    t, _ = _gps_errors(s, 100.0)
    assert not ((t >= 30) & (t < 60)).any()
    assert set(np.arange(0, 30)) <= set(t) and set(np.arange(60, 101)) <= set(t)


def test_jump_offsets_fixes_by_its_vector_in_its_window() -> None:
    s = SensorsSettings(**QUIET, degradation=[
        {"kind": "jump", "start_s": 100, "end_s": 200, "offset_en_m": [40.0, -30.0]}])
    t, err = _gps_errors(s, 300.0)
    inside = (t >= 100) & (t < 200)
    assert err[inside].mean(axis=0) == pytest.approx([40.0, -30.0], abs=0.4)  # 1 m noise/10
    assert np.abs(err[~inside].mean(axis=0)).max() < 0.3


def test_freeze_repeats_the_last_position_while_speed_stays_live() -> None:
    # under way to a goal, so a live position changes from fix to fix
    s = SensorsSettings(gps_bias_m=0.0, gps_noise_m=1.0, seed=11,
                        degradation=[{"kind": "freeze", "start_s": 30, "end_s": 60}])
    sim = Simulation(s)
    goal = sim.geo.cell_to_en(160.5, 138.5)
    fixes = [m for topic, m in run(s, 90.0, goal_en=goal, chart=sim.chart)
             if topic.name == "gps"]
    t = np.array([f["stamp_ns"] / 1e9 for f in fixes])
    pos = [(f["lat_deg"], f["lon_deg"]) for f in fixes]
    last_before = pos[int(np.flatnonzero(t < 30)[-1])]
    inside = np.flatnonzero((t >= 30) & (t < 60))
    assert len(inside) == 30 and all(pos[i] == last_before for i in inside)  # bit for bit
    assert min(fixes[i]["speed_mps"] for i in inside) > 0.5  # Doppler still says "moving"
    after = [pos[i] for i in np.flatnonzero(t >= 60)]
    assert len(set(after)) == len(after) and last_before not in after  # live again
    # the run outside the window is the run without the episode (same random draws)
    plain = [(m["lat_deg"], m["lon_deg"]) for topic, m in
             run(SensorsSettings(gps_bias_m=0.0, gps_noise_m=1.0, seed=11), 90.0, goal_en=goal,
                 chart=sim.chart) if topic.name == "gps"]
    assert [p for p, ti in zip(plain, t, strict=True) if not 30 <= ti < 60] == \
        [p for p, ti in zip(pos, t, strict=True) if not 30 <= ti < 60]


def test_multipath_grows_near_land_as_configured() -> None:
    probe = Simulation(SensorsSettings())
    ep = {"kind": "multipath", "range_m": 60.0, "extra_m": 8.0, "tau_s": 1.0}
    sigmas = []
    for d_cells in (5.0, 50.0):  # 20 m from land (inside range_m), 200 m (outside)
        xy = _near_land_cell(probe, d_cells)
        s = SensorsSettings(**QUIET, start_xy=xy, degradation=[ep])
        _, err = _gps_errors(s, 1500.0)
        sigmas.append(err.std(axis=0).mean())
        land_m = probe.chart.distance_at(*xy) * probe.geo.cell_m
        expected = np.hypot(1.0, 8.0 * max(0.0, 1 - land_m / 60.0))
        assert abs(sigmas[-1] / expected - 1) < 0.10, (d_cells, land_m, sigmas[-1], expected)
    assert sigmas[0] > 4 * sigmas[1]


def test_region_limits_an_episode_to_its_box() -> None:
    probe = Simulation(SensorsSettings())
    x, y = probe.cell_xy
    box_elsewhere = [x + 50, y + 50, x + 60, y + 60]
    s = SensorsSettings(**QUIET, degradation=[
        {"kind": "jump", "region_xy": box_elsewhere, "offset_en_m": [100.0, 0.0]}])
    _, err = _gps_errors(s, 50.0)
    assert np.abs(err).max() < 6.0
    s = SensorsSettings(**QUIET, degradation=[
        {"kind": "jump", "region_xy": [x - 1, y - 1, x + 1, y + 1], "offset_en_m": [100.0, 0]}])
    _, err = _gps_errors(s, 50.0)
    assert err[:, 0].mean() == pytest.approx(100.0, abs=1.0)


def test_compass_disturbance_offsets_and_adds_noise() -> None:
    s = SensorsSettings(seed=4, compass_noise_deg=0.5, degradation=[
        {"kind": "compass", "start_s": 50, "end_s": 100, "offset_deg": 15.0, "noise_deg": 3.0}])
    h = [(m["stamp_ns"] / 1e9, m["heading_deg"]) for t, m in run(s, 150.0)
         if t.name == "compass"]
    t, deg = np.array(h).T
    inside = (t >= 50) & (t < 100)
    assert deg[inside].mean() == pytest.approx(75.0, abs=0.6)
    assert abs(deg[inside].std() / np.hypot(0.5, 3.0) - 1) < 0.15
    assert deg[~inside].mean() == pytest.approx(60.0, abs=0.1)


def test_bad_episodes_are_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match="kind"):
        parse([{"kind": "eclipse"}])
    with pytest.raises(ValueError, match="unknown fields"):
        parse([{"kind": "outage", "offset_deg": 3}])
    with pytest.raises(ValueError, match="end_s"):
        parse([{"kind": "outage", "start_s": 10, "end_s": 5}])
    with pytest.raises(ValueError, match="region_xy"):
        Episode.from_table({"kind": "jump", "region_xy": [1, 2, 3]})


def test_default_scenario_file_has_the_three_kinds_fusion_needs() -> None:
    s = SensorsSettings(scenario="scenarios/degraded_default.toml")
    assert {"multipath", "outage", "jump"} <= {e.kind for e in episodes(s)}
    t, err = _gps_errors(s, 400.0)
    assert not ((t >= 120) & (t < 150)).any()  # the outage
    jump = (t >= 240) & (t < 270)
    assert err[jump].mean(axis=0) == pytest.approx([40.0, -30.0], abs=2.0)
    for topic, msg in run(s, 400.0):  # every message of a degraded run is schema-valid
        validate(topic.schema, msg)


@pytest.mark.parametrize("path", sorted(str(p.relative_to(ROOT))
                                        for p in (ROOT / "scenarios").glob("*.toml")))
def test_every_scenario_file_parses(path: str) -> None:
    # the benchmarks' hold-outs are run by hand: a broken one should fail here, not there; at
    # the CR benchmark's 600 s too (plymouth's and harbour's compass episode starts at 600 s)
    for duration_s in (0.0, 600.0):
        for e in episodes(SensorsSettings(scenario=path, duration_s=duration_s)):
            assert e.start_s < e.end_s
