"""The outage threshold adapts to the receiver's fix period (docs/fusion.md, *Outage rule*): a
0.2 Hz receiver's fixes are not outages, its real outages still are, 1 Hz and faster keep
outage_after_s."""

from __future__ import annotations

import numpy as np
import pytest
from fusion_msgs import GEO, NS, compass, gps, imu
from test_fusion_engine import _crs, _straight

from schemas.registry import COMPASS, CR, GPS, IMU
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings


def _every(period_s: int):
    return lambda t: round(t) % period_s == 0


def _slow(eng: FusionEngine, t0: float, t1: float, **kw) -> list:
    """_straight's vessel with a 0.2 Hz GPS."""
    return _straight(eng, t0, t1, gps_on=_every(5), **kw)


def _modes(out: list) -> list[str]:
    return [m["mode"] for m in _crs(out)]


def test_a_0_2_hz_receiver_s_fixes_are_not_outages() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    first = _slow(eng, 0, 15)  # three intervals: no period known before the last fix
    assert "outage" in _modes(first)
    later = _slow(eng, 15.02, 120)
    assert set(_modes(later)) == {"update"}
    assert all(m["cr_pct"] > 80.0 for m in _crs(later))
    d = eng.details()
    assert d["outage_after_s"] == 7.5 and d["fix_period_s"] == 5.0


def test_a_real_outage_at_0_2_hz_is_detected_after_factor_times_the_period() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _slow(eng, 0, 60)
    during = _crs(_straight(eng, 60.02, 100, gps_on=lambda t: False))
    assert during and {m["mode"] for m in during} == {"outage"}
    assert during[0]["stamp_ns"] == 67.5 * NS and during[0]["gps_age_s"] == pytest.approx(7.5)
    assert during[-1]["cr_pct"] == 20.0
    # the 40 s interval was an outage, not a period: the threshold is unchanged
    after = _modes(_slow(eng, 100.02, 140))  # the fixes return at 105 s
    assert set(after[after.index("update"):]) == {"update"}
    assert eng.details()["outage_after_s"] == 7.5 and eng.details()["fix_period_s"] == 5.0


def test_a_jump_at_0_2_hz_is_held_and_its_return_ends_the_hold() -> None:
    """With outage_after_s fixed, every fix came after an outage: the jump's reset was taken
    for the returning GPS correcting dead reckoning (no hold), and no step was measured."""
    eng = FusionEngine(FusionSettings(gate_reset_after=3), GEO)
    _slow(eng, 0, 60)
    jumped = [m for m in _crs(_slow(eng, 60.02, 100, offset=(60.0, 0.0)))
              if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 1
    assert jumped and all(m["cap_pct"] == 20.0 for m in jumped)
    back = [m for m in _crs(_slow(eng, 100.02, 150)) if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 1
    assert back and all(m["cap_pct"] is None for m in back) and back[-1]["cr_pct"] > 80.0


def test_the_fixes_scatter_is_measured_at_0_2_hz_with_the_default_window() -> None:
    """Fixes claiming 1 m that alternate 1.5 m either side of the track: each 5 s lag moved 3 m
    the Doppler does not explain (d² 9 m² against a claim of 2 (1 + 1 + 0.5²) = 4.5 m²), r √2.
    The default 10 s window held two 5 s lags, one fewer than a ratio needs: no ratio, no cap;
    the window in force is now three periods (15 s)."""
    eng = FusionEngine(FusionSettings(), GEO)
    out = _slow(eng, 0, 120, north=lambda t: 1.5 if round(t) % 10 else -1.5, acc=1.0)
    fixes = [m for m in _crs(out) if m["mode"] == "update" and m["stamp_ns"] >= 40 * NS]
    assert fixes and all(m["scatter_ratio"] == pytest.approx(2.0 ** 0.5) for m in fixes)
    assert all(m["scatter_cap_pct"] == pytest.approx(100 - 10 * (2.0 ** 0.5 - 0.5))
               and m["cr_pct"] <= m["scatter_cap_pct"] for m in fixes)
    assert eng.details()["scatter_window_s"] == 15.0
    # a longer setting is kept
    eng = FusionEngine(FusionSettings(cr_scatter_window_s=20.0), GEO)
    _slow(eng, 0, 60)
    assert eng.details()["scatter_window_s"] == 20.0


@pytest.mark.parametrize("hz", [1, 5, 10, 25, 50])
def test_1_hz_and_faster_keep_outage_after_s(hz: int) -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    step = 50 // hz  # IMU steps (50 Hz) per fix
    for k in range(0, 30 * 50 + 1):
        t = k / 50
        if k % 5 == 0:
            eng.handle(COMPASS, compass(t, 90.0))
        eng.handle(IMU, imu(t))
        if k % step == 0:
            eng.handle(GPS, gps(t, 2.0 * t, 0.0, speed_mps=2.0, course_deg=90.0))
    d = eng.details()
    assert d["outage_after_s"] == 2.5 and d["fix_period_s"] == pytest.approx(1 / hz)
    during = _crs(_straight(eng, 30.02, 40, gps_on=lambda t: False))
    assert during[0]["gps_age_s"] == pytest.approx(2.5)


def test_jittered_0_2_hz_stamps_are_not_outages() -> None:
    rng = np.random.default_rng(3)
    fix_k = {round(50 * (5 * i + rng.uniform(-1.0, 1.0))) for i in range(1, 40)}
    eng = FusionEngine(FusionSettings(), GEO)
    out = []
    for k in range(0, 200 * 50 + 1):
        t = k / 50
        if k % 5 == 0:
            out += eng.handle(COMPASS, compass(t, 90.0))
        out += eng.handle(IMU, imu(t))
        if k in fix_k or k == 0:
            out += eng.handle(GPS, gps(t, 2.0 * t, 0.0, speed_mps=2.0, course_deg=90.0))
    assert not [m for m in _crs(out) if m["mode"] == "outage" and m["stamp_ns"] > 25 * NS]
    assert 6.0 < eng.details()["outage_after_s"] < 9.0


def test_late_0_2_hz_fixes_are_fused_by_replay_and_not_outages() -> None:
    """Each fix arrives 0.9 s after its stamp, behind the IMU and compass (an NMEA receiver's
    cycle): the same CR messages and threshold as in stamp order."""
    def run(late: bool) -> tuple[list, FusionEngine]:
        eng = FusionEngine(FusionSettings(), GEO)
        out = []
        for k in range(0, 101 * 50 + 1):  # the last fix (100 s) arrives at 100.9 s
            t = k / 50
            if k % 5 == 0:
                out += eng.handle(COMPASS, compass(t, 90.0))
            out += eng.handle(IMU, imu(t))
            tf = t - 0.9 if late else t
            if tf >= 0 and round(tf * 50) % 250 == 0:
                out += eng.handle(GPS, gps(tf, 2.0 * tf, 0.0, speed_mps=2.0, course_deg=90.0))
        return [m for m in _crs(out) if m["mode"] != "outage"], eng

    late, eng = run(True)
    in_order, _ = run(False)
    assert eng.events["replays"] > 0 and late == in_order
    assert not [m for m in _crs(_slow(eng, 101.02, 140)) if m["mode"] == "outage"]
    assert eng.details()["outage_after_s"] == 7.5


def test_a_gap_restart_keeps_the_period_and_a_time_reset_learns_it_afresh() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    _slow(eng, 0, 60)
    # 40 s without any message: the filter restarts at the next fix; the receiver is the same
    out = _slow(eng, 100, 160)
    assert eng.rejected["time: gap"] == 1 and eng.events["reinits"] == 1
    assert set(_modes(out)) == {"update"} and eng.details()["fix_period_s"] == 5.0
    # the sensors' clock goes back for good: the old time base's intervals mean nothing
    for k in range(1, 51):
        eng.handle(IMU, imu(k / 50))
    assert eng.rejected["time: reset"] == 1
    d = eng.details()
    assert d["fix_period_s"] is None and d["outage_after_s"] == 2.5


def test_factor_0_keeps_outage_after_s_fixed() -> None:
    eng = FusionEngine(FusionSettings(outage_period_factor=0.0), GEO)
    out = _slow(eng, 15.02, 60)
    assert _modes(out).count("outage") >= 3 * 8  # every interval, as before
    assert eng.details()["outage_after_s"] == 2.5 and eng.details()["fix_period_s"] is None


@pytest.mark.parametrize("bad", [{"outage_period_intervals": 0},
                                 {"outage_period_factor": -1.0},
                                 {"outage_period_factor": float("nan")}])
def test_bad_period_settings_are_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        FusionSettings(**bad)


def test_a_simulated_0_2_hz_receiver() -> None:
    """The default scenario (its outage 120-150 s) with the simulated GPS at 0.2 Hz; near land
    (95-115 s) its multipath scatters the fixes beyond their claim, which the scatter window of
    three periods measures with the default settings (the 10 s setting: never a ratio)."""
    from bench.fusion_cr import PATH_XY
    from schemas.registry import TRUTH
    from services.sensors.settings import SensorsSettings
    from services.sensors.sim.engine import Simulation
    from services.sensors.sim.offline import run_sim
    from usv import chart as chart_mod

    ss = SensorsSettings(scenario="scenarios/degraded_default.toml", seed=0, gps_hz=0.2)
    ch = chart_mod.load(ss.chart)
    eng = FusionEngine(FusionSettings(), ch.geo)
    crs = []
    path = [ch.geo.cell_to_en(x + 0.5, y + 0.5) for x, y in PATH_XY]
    for topic, msg in run_sim(Simulation(ss, ch), 200.0, path_en=path):
        if topic is not TRUTH:
            crs += [m for t, m in eng.handle(topic, msg) if t is CR]
    outage = [m["stamp_ns"] / NS for m in crs if m["mode"] == "outage"]
    assert outage and not [s for s in outage if 15 < s < 120 or s > 160]
    assert min(s for s in outage if s > 15) == pytest.approx(115 + 7.5)  # the last fix: 115 s
    assert eng.details()["fix_period_s"] == 5.0
    # a ratio at every fix from the third lag on (the lags from 15 s: the period known), and
    # after the outage from the third lag of the new run (fixes from 150 s)
    fixes = {m["stamp_ns"] / NS: m for m in crs if m["mode"] == "update"}
    assert all((m["scatter_ratio"] is not None) == (25 <= s <= 115 or s >= 165)
               for s, m in fixes.items())
    near_land = [fixes[s] for s in (100.0, 105.0, 110.0)]
    assert all(m["scatter_ratio"] > 1.0 and m["cr_pct"] <= m["scatter_cap_pct"] < 95.0
               for m in near_land)
    assert eng.details()["scatter_window_s"] == 15.0


def _fixes_at(eng: FusionEngine, stamps: list[int], t1: int) -> list:
    """_straight's vessel with fixes at the given whole seconds only."""
    at = set(stamps)
    return _straight(eng, 0, t1, gps_on=lambda t: round(t) in at)


def test_lost_fixes_of_a_1_hz_receiver_do_not_teach_a_longer_period_step_by_step() -> None:
    """A 1 Hz receiver losing more and more fixes (intervals of 2, then 3, 4, 6... s, whole
    periods): each run of intervals the threshold let in raised it by 1.5 x, enough to let the
    next, longer, run in; after 7 minutes a fix every 28 s was "no outage" and the threshold
    42 s, a real outage of 40 s unreported."""
    stamps, t = list(range(30)), 29
    for gap in (2, 3, 4, 6, 9, 13, 19, 28):
        for _ in range(5):
            t += gap
            stamps.append(t)
    eng = FusionEngine(FusionSettings(), GEO)
    out = _fixes_at(eng, stamps, t + 40)
    d = eng.details()
    assert d["outage_after_s"] == 2.5 and d["fix_period_s"] == 1.0
    outage = [m["stamp_ns"] / NS for m in _crs(out) if m["mode"] == "outage"]
    assert outage and min(s for s in outage if s > t) == pytest.approx(t + 2.5)
    # every interval from 3 s on had its outage CR
    gaps = [(a, b) for a, b in zip(stamps, stamps[1:], strict=False) if b - a >= 3]
    assert all(any(a + 2.5 <= s < b for s in outage) for a, b in gaps)


def test_a_lossy_1_hz_receiver_keeps_outage_after_s() -> None:
    """70 % of a 1 Hz receiver's fixes lost at random: its intervals (whole seconds) never
    count as its period; the threshold stayed 2.5 s, where it reached 4.5 s."""
    rng = np.random.default_rng(1)
    stamps = [s for s in range(400) if s < 30 or rng.random() > 0.7]
    eng = FusionEngine(FusionSettings(), GEO)
    highest = 0.0
    at = set(stamps)
    for s in range(0, 400):
        _straight(eng, s + (0.02 if s else 0.0), s + 1, gps_on=lambda t: round(t) in at)
        highest = max(highest, eng.details()["outage_after_s"])
    assert highest == 2.5 and eng.details()["fix_period_s"] == 1.0
