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
               t1: int = 150) -> list[dict]:
    """East at ``speed``; GPS 1 Hz with 1.5 m white noise (reporting 2 m) and its speed and
    course, ``away_m`` north of the track from 100 to 110 s (multipath the filter follows);
    IMU 50 Hz, compass 10 Hz. The CR messages."""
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
            n += away_m if 100 <= t < 110 else 0.0
            out += eng.handle(GPS, gps(t, speed * t + e, n, acc=2.0, speed_mps=speed,
                                       course_deg=90.0))
    return _crs(out)


def test_an_estimate_pulled_off_its_fixes_level_is_capped() -> None:
    s = FusionSettings(gate_sigma=0)  # every fix fused: the filter follows the excursion
    assert s.cr_offset_pct == 20.0 and s.cr_offset_window_s == 120.0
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
    # fixes after the excursion's end: the level took in only a twelfth of it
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
    offset from the level grows (12 m of drag by 180 s)."""

    def run(pct: float) -> list[dict]:
        rng = np.random.default_rng(1)
        eng = FusionEngine(FusionSettings(cr_offset_pct=pct), GEO)
        out: list = []
        for k in range(240 * 50 + 1):
            t = k / 50
            if k % 5 == 0:
                out += eng.handle(COMPASS, compass(t, 90.0))
            out += eng.handle(IMU, imu(t))
            if k % 50 == 0:
                e, n = rng.normal(0.0, 1.5, 2)
                out += eng.handle(GPS, gps(t, 2.0 * t + e, n + 0.1 * max(0.0, t - 60.0),
                                           acc=2.0, speed_mps=2.0, course_deg=90.0))
        return [m for m in _crs(out) if 170 * NS <= m["stamp_ns"]]

    dragged, unseen = run(20.0), run(0.0)
    assert all(m["mode"] == "update" for m in dragged + unseen)
    assert np.mean([m["cr_pct"] for m in unseen]) > 95.0
    assert np.median([m["offset_m"] for m in dragged]) > 6.0
    assert np.mean([m["cr_pct"] for m in dragged]) < 75.0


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
