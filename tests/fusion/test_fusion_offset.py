"""The estimate's offset from its fixes' level (docs/fusion.md, *The estimate's offset*): the
pure module, and the cap in the engine."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fusion_msgs import GEO, compass, gps, imu
from test_fusion_engine import _crs
from test_fusion_scatter import _boat

from schemas.registry import COMPASS, GPS, IMU
from services.fusion import offset
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv.codec import validate

NS = 1_000_000_000
GAP = 2.5 * NS


def _levels(fixes: list[tuple[float, float, float, tuple[float, float]]], window_s: float = 120.0,
            step_sigma: float = 5.0, var: float = 1.0) -> list[offset.Level]:
    level = None
    out = []
    for t, e, n, v in fixes:
        level = offset.extend(level, round(t * NS), e, n, var, v, GAP, window_s, step_sigma)
        out.append(level)
    return out


def test_the_level_of_fixes_on_their_doppler_track_is_where_the_run_began() -> None:
    # accelerating north-east (the trapezoid of the velocities is the distance exactly), 3 m off
    # the true track throughout (a shared bias): the level holds the bias, the offset of an
    # estimate on the fixes is 0, of one on the true track 3 m
    fixes = [(t, 10.0 + 3.0 + t + 0.05 * t * t, -5.0 + 2.0 * t, (1.0 + 0.1 * t, 2.0))
             for t in range(40)]
    levels = _levels(fixes)
    for (_t, e, n, _), lv in zip(fixes, levels, strict=True):
        assert (lv.mean_east, lv.mean_north) == pytest.approx((13.0, -5.0), abs=1e-9)
        assert offset.offset(lv, e, n) == pytest.approx(0.0, abs=1e-9)
        assert offset.offset(lv, e - 3.0, n) == pytest.approx(3.0)
    assert levels[-1].age_s == pytest.approx(39.0)


def test_the_level_is_the_plain_mean_while_young_then_exponential() -> None:
    # at rest (velocity 0: no displacement), fixes alternating 0 / 2 m east
    fixes = [(float(t), 2.0 * (t % 2), 0.0, (0.0, 0.0)) for t in range(4)]
    levels = _levels(fixes, window_s=10.0)
    assert [lv.mean_east for lv in levels] == pytest.approx([0.0, 1.0, 2 / 3, 1.0])
    # once older than the window: each fix weighs 1 - exp(-dt / window)
    fixes = [(float(t), 0.0, 0.0, (0.0, 0.0)) for t in range(30)] + [(30.0, 5.0, 0.0, (0.0, 0.0))]
    lv = _levels(fixes, window_s=10.0)[-1]
    assert lv.mean_east == pytest.approx(-5.0 * math.expm1(-0.1))
    assert offset.offset(lv, 5.0, 0.0) == pytest.approx(5.0 * math.exp(-0.1))


def test_a_step_or_a_gap_starts_a_new_run() -> None:
    v = (2.0, 0.0)
    fixes = [(float(t), 2.0 * t, 0.0, v) for t in range(20)]
    # 20 m north from t = 20: beyond 5 sigma of the two fixes' variances (1 + 1 m²: 7.1 m)
    fixes += [(float(t), 2.0 * t, 20.0, v) for t in range(20, 30)]
    levels = _levels(fixes)
    assert levels[19].age_s == pytest.approx(19.0)
    assert levels[20].age_s == 0.0 and levels[20].mean_north == 20.0
    assert offset.offset(levels[20], 40.0, 0.0) == pytest.approx(20.0)  # an estimate left behind
    assert offset.offset(levels[29], 58.0, 20.0) == pytest.approx(0.0, abs=1e-9)
    # 7 m: within 5 sigma, the same run (the offset shows it instead)
    small = _levels([(float(t), 2.0 * t, 7.0 * (t >= 20), v) for t in range(30)])
    assert small[29].age_s == pytest.approx(29.0)
    assert offset.offset(small[29], 58.0, 7.0) > 1.0
    # step_sigma 0: no step breaks
    assert _levels(fixes, step_sigma=0.0)[29].age_s == pytest.approx(29.0)
    # a gap beyond the threshold, and a stamp going back: new runs
    gap = _levels([(0.0, 0.0, 0.0, v), (1.0, 2.0, 0.0, v), (4.0, 8.0, 0.0, v)])
    assert [lv.age_s for lv in gap] == [0.0, 1.0, 0.0]
    assert _levels([(5.0, 0.0, 0.0, v), (4.0, 0.0, 0.0, v)])[1].age_s == 0.0


def test_the_cap() -> None:
    assert offset.cap(None, 5.0, 20.0, 20.0) is None
    assert offset.cap(3.0, 0.0, 20.0, 20.0) is None  # no tolerance: off
    assert offset.cap(3.0, 5.0, 0.0, 20.0) is None
    assert offset.cap(0.0, 5.0, 20.0, 20.0) == 100.0
    assert offset.cap(5.0, 5.0, 20.0, 20.0) == pytest.approx(80.0)  # one tolerance: 20 points
    assert offset.cap(12.5, 5.0, 20.0, 20.0) == pytest.approx(50.0)
    assert offset.cap(100.0, 5.0, 20.0, 20.0) == 20.0  # not below the worst band


def _excursion(settings: FusionSettings, *, speed: float = 2.0, away_m: float = 0.0,
               t1: int = 150, drag_mps: float = 0.0) -> list[dict]:
    """East at ``speed``; GPS 1 Hz with 1.5 m white noise (reporting 2 m) and its speed and
    course, ``away_m`` north of the track from 100 to 110 s (multipath the filter follows), and
    dragged north at ``drag_mps`` from 60 s (a spoofer); IMU 50 Hz, compass 10 Hz. The CR
    messages."""
    rng = np.random.default_rng(1)
    eng = FusionEngine(settings, GEO)
    out: list = []
    for k in range(t1 * 50 + 1):
        t = k / 50
        if k % 5 == 0:
            out += eng.handle(COMPASS, compass(t, 90.0))
        out += eng.handle(IMU, imu(t))
        if k % 50 == 0:
            e, n = rng.normal(0.0, 1.5, 2)
            n += (away_m if 100 <= t < 110 else 0.0) + drag_mps * max(0.0, t - 60.0)
            out += eng.handle(GPS, gps(t, speed * t + e, n, acc=2.0, speed_mps=speed,
                                       course_deg=90.0))
    return _crs(out)


def test_an_estimate_pulled_off_its_fixes_level_is_capped() -> None:
    s = FusionSettings(gate_sigma=0)  # every fix fused: the filter follows the excursion
    assert s.cr_offset_pct == 20.0 and s.cr_offset_window_s == 60.0
    calm, away = _excursion(s), _excursion(s, away_m=8.0)
    for m in calm + away:
        validate("confidence_rate", m)
        if m["offset_m"] is None:
            assert m["offset_cap_pct"] is None
            continue
        assert m["offset_cap_pct"] == pytest.approx(max(s.cr_worst_pct, 100.0 - (
            s.cr_offset_pct * m["offset_m"] / s.cr_tolerance_m)))
        assert m["cr_pct"] <= m["offset_cap_pct"] + 1e-9
    fixes = [m for m in calm if m["mode"] == "update"]
    assert all(m["offset_m"] is not None for m in fixes)
    assert np.median([m["offset_m"] for m in fixes[20:]]) < 1.0  # healthy: about the white noise
    assert np.median([m["offset_cap_pct"] for m in fixes[20:]]) > 95.0

    def during(msgs: list[dict]) -> list[dict]:
        return [m for m in msgs if 104 * NS <= m["stamp_ns"] < 110 * NS]

    assert min(m["offset_m"] for m in during(away)) > 5.0
    assert max(m["offset_cap_pct"] for m in during(away)) < 80.0
    off = _excursion(FusionSettings(gate_sigma=0, cr_offset_pct=0.0), away_m=8.0)
    assert all(m["offset_m"] is None and m["offset_cap_pct"] is None for m in off)
    assert np.mean([m["cr_pct"] for m in during(away)]) < np.mean(
        [m["cr_pct"] for m in during(off)]) - 5.0
    # fixes after the excursion's end: the level took in only a sixth of it
    after = [m for m in away if 120 * NS <= m["stamp_ns"]]
    assert np.median([m["offset_m"] for m in after]) < 1.5


def test_a_jump_the_gate_refuses_starts_a_new_level() -> None:
    # 40 m north: a step beyond gate_sigma, a new run at the jumped fixes; the estimate, held on
    # the old track by the gate, is 40 m off the new level: the cap at the worst band
    away = _excursion(FusionSettings(), away_m=40.0)
    refused = [m for m in away if m["mode"] == "rejected"]
    assert refused and all(m["offset_m"] > 30.0 and m["offset_cap_pct"] == 20.0
                           for m in refused)


def test_no_offset_without_a_usable_velocity_or_in_the_paper_profile() -> None:
    for m in _excursion(FusionSettings(), speed=0.3):  # below cr_offset_min_speed_mps
        assert m["offset_m"] is None and m["offset_cap_pct"] is None
    for m in _boat(FusionSettings(), speed=False, t1=30):
        assert m["offset_m"] is None
    # speed and course on every 4th fix only: those are in the level, the others are not
    some = _boat(FusionSettings(), vel_every=4, t1=40)
    assert 5 < sum(m["offset_m"] is not None for m in some) <= 11
    assert FusionSettings(cr_profile="paper").cr_offset_pct == 0.0
    for m in _excursion(FusionSettings(cr_profile="paper"), away_m=8.0, t1=120):
        assert m["offset_m"] is None and m["offset_cap_pct"] is None
    for m in _excursion(FusionSettings(cr_tolerance_m=0.0), t1=20):  # no tolerance: no unit
        assert m["offset_m"] is None


@pytest.mark.parametrize(("name", "value"), [
    ("cr_offset_pct", -1.0), ("cr_offset_pct", math.nan), ("cr_offset_window_s", 0.0),
    ("cr_offset_window_s", math.inf), ("cr_offset_min_speed_mps", -0.1),
    ("cr_offset_min_speed_mps", math.nan)])
def test_offset_settings_out_of_range_refused(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        FusionSettings(**{name: value})


def test_a_track_dragged_off_slowly_is_capped() -> None:
    """A spoofer dragging the fixes north at 0.1 m/s from 60 s while their Doppler says east:
    each step is within every fix-to-fix rule, the filter follows, METHOD §2 sees nothing; the
    offset from the level grows towards the drag's rate times cr_offset_window_s (6 m)."""

    def run(pct: float) -> list[dict]:
        msgs = _excursion(FusionSettings(cr_offset_pct=pct), t1=240, drag_mps=0.1)
        return [m for m in msgs if 170 * NS <= m["stamp_ns"]]

    dragged, unseen = run(20.0), run(0.0)
    assert all(m["mode"] == "update" for m in dragged + unseen)
    assert np.mean([m["cr_pct"] for m in unseen]) > 95.0
    assert np.median([m["offset_m"] for m in dragged]) > 4.5
    assert np.mean([m["cr_pct"] for m in dragged]) < 85.0


def test_the_step_weighs_the_two_fixes_own_variances() -> None:
    # variances 9 then 1 m²: from the first to the second the threshold is 5 sqrt(9 + 1) = 15.8 m
    # (12 m: the same run); from the second to the third 5 sqrt(1 + 1) = 7.1 m (10 m: a new one)
    v = (0.0, 0.0)
    level = offset.extend(None, 0, 0.0, 0.0, 9.0, v, GAP, 120.0, 5.0)
    level = offset.extend(level, NS, 12.0, 0.0, 1.0, v, GAP, 120.0, 5.0)
    assert level.age_s == 1.0 and level.var == 1.0
    level = offset.extend(level, 2 * NS, 22.0, 0.0, 1.0, v, GAP, 120.0, 5.0)
    assert level.age_s == 0.0 and level.mean_east == 22.0


@pytest.mark.parametrize("step_sigma", [5.0, 0.0])
def test_velocities_near_the_float_range_start_a_new_run_instead_of_overflowing(
        step_sigma: float) -> None:
    # a step of ~1e160 m: its square overflows (a float's ** raised OverflowError); with the
    # step rule off too, a new run, so the level and the offset stay finite
    fixes = [(float(t), 0.0, 0.0, (1e160 if t else 2.0, 0.0)) for t in range(4)]
    for lv in _levels(fixes, step_sigma=step_sigma):
        assert lv.age_s == 0.0 and math.isfinite(offset.offset(lv, 0.0, 0.0))


def test_huge_reported_speeds_do_not_crash_the_engine() -> None:
    eng = FusionEngine(FusionSettings(max_speed_mps=1e200), GEO)
    for t in range(6):
        out = eng.handle(GPS, gps(t, 2.0 * t, 0.0, acc=2.0, speed_mps=2.0 if t == 0 else 1e160,
                                  course_deg=90.0))
    m = _crs(out)[-1]
    assert m["offset_m"] is not None and math.isfinite(m["offset_m"])


def _fix(eng: FusionEngine, t: float, east: float | None = None, north: float = 0.0,
         **kw) -> list[dict]:
    """One fix east at 2 m/s (speed and course), accuracy 2 m; its CR messages."""
    args = {"acc": 2.0, "speed_mps": 2.0, "course_deg": 90.0, **kw}
    return _crs(eng.handle(GPS, gps(t, 2.0 * t if east is None else east, north, **args)))


def test_the_offset_is_of_the_estimate_after_the_fix() -> None:
    # the estimate after an update is its fused position, after a refusal the prediction
    rng = np.random.default_rng(3)
    eng = FusionEngine(FusionSettings(), GEO)
    modes = set()
    for t in range(60):
        e, n = rng.normal(0.0, 1.5, 2) + (0.0, 30.0 * (t == 40))
        for m in _fix(eng, t, 2.0 * t + e, n):
            estimate = m["predicted_m"] if m["mode"] == "rejected" else m["fused_m"]
            assert m["offset_m"] == pytest.approx(offset.offset(eng.st.level, *estimate),
                                                  abs=1e-9)
            modes.add(m["mode"])
    assert modes == {"update", "rejected"}


def test_fixes_refused_before_the_update_are_not_in_the_level() -> None:
    eng = FusionEngine(FusionSettings(frozen_after_m=3.0), GEO)
    for t in range(20):
        _fix(eng, t)
    for t, kw in ((20, {"fix_quality": 6}), (21, {"acc": 500.0})):
        level = eng.st.level
        _fix(eng, t, 50.0, **kw)
        assert eng.st.level == level
    _fix(eng, 22, 44.0)
    level = eng.st.level
    _fix(eng, 22, 60.0)  # the same stamp again
    assert eng.st.level == level
    for t in (23, 24, 25):  # the position of 22 repeated: refused from 4 m of motion (24 s)
        _fix(eng, t, 44.0)
    assert eng.rejected["gps: frozen"] == 2 and eng.st.level.t_ns == 23 * NS
    assert eng.rejected["gps: dead reckoning"] == eng.rejected["gps: accuracy"] == 1
    assert eng.rejected["gps: duplicate"] == 1


def test_a_gap_beyond_the_outage_threshold_in_force_starts_a_new_run() -> None:
    eng = FusionEngine(FusionSettings(), GEO)
    for t in range(10):
        _fix(eng, t)
    _fix(eng, 12)  # 3 s: beyond outage_after_s (2.5 s)
    assert eng.st.level.age_s == 0.0
    # a 0.2 Hz receiver: once its period is learnt the threshold is 7.5 s, and 5 s is no gap
    slow = FusionEngine(FusionSettings(), GEO)
    for t in range(0, 60, 5):
        _fix(slow, t)
    assert slow.st.outage_after_ns == 7.5 * NS and slow.st.level.age_s >= 35.0


def test_the_window_setting_is_the_level_s() -> None:
    # on the track, then 3 m north from 30 s (within the step rule): after 10 s more, a 5 s
    # window's level has taken in 1 - exp(-2) of it, a 120 s window's the plain mean's 10/41
    levels = []
    for window in (5.0, 120.0):
        eng = FusionEngine(FusionSettings(cr_offset_window_s=window), GEO)
        for t in range(41):
            _fix(eng, t, north=3.0 * (t >= 31))
        levels.append(eng.st.level.mean_north)
    assert levels == pytest.approx([-3.0 * math.expm1(-2.0), 3.0 * 10 / 41], abs=0.05)


@pytest.mark.parametrize("hz", [1, 5])
def test_late_fixes_replayed_give_the_in_order_offsets(hz: int) -> None:
    """Every fix delayed at random by less than a fix period (no fix overtakes another, so
    each is published with the same fixes before it as in order): every CR message, offset_m
    included, equals in-order processing, and so does the level."""
    rng = np.random.default_rng(hz)
    msgs = []
    for k in range(60 * 50 + 1):
        t = k / 50
        if k % 5 == 0:
            msgs.append((COMPASS, compass(t, 90.0)))
        msgs.append((IMU, imu(t)))
        if k % (50 // hz) == 0 and not 30 <= t < 34:  # an outage: a new run after it
            e, n = rng.normal(0.0, 1.5, 2) + (0.0, 8.0 * (40 <= t < 45) + 40.0 * (t == 50))
            vel = {"speed_mps": 2.0, "course_deg": 90.0} if rng.random() > 0.1 else {}
            msgs.append((GPS, gps(t, 2.0 * t + e, n, acc=2.0, **vel)))
    delay = [int(rng.uniform(0.0, 0.9 / hz) * NS) if topic is GPS else 0 for topic, _ in msgs]
    order = sorted(range(len(msgs)), key=lambda i: (msgs[i][1]["stamp_ns"] + delay[i], i))
    got = []
    for seq in (msgs, [msgs[i] for i in order]):
        eng = FusionEngine(FusionSettings(), GEO)
        crs = {}
        for topic, m in seq:
            for c in _crs(eng.handle(topic, m)):
                if c["mode"] != "outage":
                    crs.setdefault(c["stamp_ns"], c)
        got.append((crs, eng.st.level, eng.events["replays"]))
    (ordered, level, _), (shuffled, level_shuffled, replays) = got
    assert replays > 10 and shuffled == ordered and level_shuffled == level
    assert sum(m["offset_m"] is not None for m in ordered.values()) > 0.8 * len(ordered)
    assert any(m["mode"] == "rejected" for m in ordered.values())
