"""The fixes' scatter beyond their reported accuracy (docs/fusion.md, *The fixes' scatter*): the
pure module, and the rule in the engine; and the estimate's spread against a tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fusion_msgs import GEO, compass, gps, imu
from test_fusion_engine import _crs

from schemas.registry import COMPASS, GPS, IMU
from services.fusion import scatter
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv.codec import validate

NS = 1_000_000_000
GAP = int(2.5 * NS)


def _run(fixes: list[tuple[float, float, float, float, tuple[float, float] | None]],
         lag_s: float = 5.0) -> list[scatter.Lag]:
    chain: tuple[scatter.ChainFix, ...] = ()
    lags = []
    for t, e, n, var, v in fixes:
        if v is None:  # left out, as the engine does
            continue
        chain = scatter.extend(chain, round(t * NS), e, n, var, v, GAP)
        chain, lag = scatter.lag(chain, int(lag_s * NS))
        if lag is not None:
            lags.append(lag)
    return lags


def test_the_window_in_force_holds_three_lags_at_the_fix_period() -> None:
    base = 10 * NS
    assert scatter.window_ns(base, None) == base  # no period known
    assert scatter.window_ns(base, 1 * NS) == base  # 1 Hz: 3 s, the setting as it is
    assert scatter.window_ns(base, 5 * NS) == 15 * NS  # 0.2 Hz
    assert scatter.window_ns(base, 10 * NS) == 30 * NS  # a period over the lag: still 3
    assert scatter.window_ns(20 * NS, 5 * NS) == 20 * NS  # a longer setting is kept
    # the lags at 0.2 Hz (runs broken at its 7.5 s threshold): one per fix, 5 s apart (each
    # with the fix before: 5 s >= 0.9 x 5 s); three inside (t - 15 s, t]
    chain: tuple[scatter.ChainFix, ...] = ()
    stamps = []
    for k in range(8):
        chain = scatter.extend(chain, 5 * k * NS, 10.0 * k, 0.0, 1.0, (2.0, 0.0), int(7.5 * NS))
        chain, g = scatter.lag(chain, 5 * NS)
        stamps += [] if g is None else [g.t_ns]
    assert stamps == [5 * k * NS for k in range(1, 8)]
    t = stamps[-1]
    assert len([s for s in stamps if s > t - scatter.window_ns(base, 5 * NS)]) == 3
    assert len([s for s in stamps if s > t - base]) == 2


def test_motion_the_doppler_explains_is_not_scatter() -> None:
    # accelerating east: 1 m/s growing by 0.2 m/s each second; the trapezoid of the fixes'
    # velocities is the distance exactly
    fixes = [(t, t + 0.1 * t * t, 5.0, 4.0, (1.0 + 0.2 * t, 0.0)) for t in range(12)]
    lags = _run(fixes)
    assert len(lags) == 7 and all(g.d2 == pytest.approx(0.0, abs=1e-18) for g in lags)
    assert all(g.claim == 16.0 for g in lags)  # 2 (σk² + σj²), both axes


def test_doppler_motion_north_east_at_2_hz_is_not_scatter() -> None:
    # the others move east at 1 Hz: a north term, or dt (1 s there: * and / alike), unchecked
    v = (3.0, -4.0)
    fixes = [(k / 2, 100.0 + v[0] * k / 2, -50.0 + v[1] * k / 2, 1.0, v) for k in range(30)]
    lags = _run(fixes)
    assert len(lags) == 21 and all(g.d2 == pytest.approx(0.0, abs=1e-18) for g in lags)
    fixes[20] = (10.0, 130.0, -90.0 + 1.5, 1.0, v)  # 1.5 m north of the track
    assert {g.t_ns: g.d2 for g in _run(fixes)}[10 * NS] == pytest.approx(1.5 ** 2)


def test_a_position_the_doppler_does_not_explain_counts_clipped() -> None:
    fixes = [(float(t), 2.0 * t, 0.0, 1.0, (2.0, 0.0)) for t in range(10)]
    fixes[7] = (7.0, 14.0 + 1.5, -1.0, 1.0, (2.0, 0.0))  # 1.5 m east, 1 m south
    lags = _run(fixes)
    by_t = {round(g.t_ns / NS): g.d2 for g in lags}
    assert by_t[7] == pytest.approx(1.5 ** 2 + 1.0)
    fixes[7] = (7.0, 14.0 + 50.0, 0.0, 1.0, (2.0, 0.0))  # a jump: at most CLIP x its claim
    assert {round(g.t_ns / NS): g.d2 for g in _run(fixes)}[7] == scatter.CLIP * 4.0


def test_a_gap_breaks_the_run_a_fix_without_velocity_is_left_out() -> None:
    base = [(float(t), 2.0 * t, 0.0, 1.0, (2.0, 0.0)) for t in range(20)]
    assert len(_run(base)) == 15
    gap = [f for f in base if not 8 <= f[0] <= 10]  # 4 s without fixes: above the 2.5 s gap
    assert [round(g.t_ns / NS) for g in _run(gap)] == [5, 6, 7, 16, 17, 18, 19]
    novel = [f if f[0] != 9 else (*f[:4], None) for f in base]
    assert [round(g.t_ns / NS) for g in _run(novel)] == [5, 6, 7, 8] + list(range(10, 20))
    # velocity on every second fix only: the run is those, 2 s apart (6 s lags); on every
    # third, 3 s apart (beyond the 2.5 s gap): no run
    sparse = [f if f[0] % 2 == 0 else (*f[:4], None) for f in base]
    assert [round(g.t_ns / NS) for g in _run(sparse)] == [6, 8, 10, 12, 14, 16, 18]
    assert _run([f if f[0] % 3 == 0 else (*f[:4], None) for f in base]) == []
    # stamps jitter: a lag takes the newest fix at least 0.9 of the lag before
    jitter = [(f[0] + (0.02 if int(f[0]) % 2 else 0.0), *f[1:]) for f in base]
    assert len(_run(jitter)) == 15


def test_ratio_is_one_for_fixes_as_noisy_as_they_claim_and_above_with_multipath() -> None:
    rng = np.random.default_rng(3)
    n, sigma = 3000, 2.0
    white = rng.normal(0.0, sigma, (n, 2))
    fixes = [(float(t), 2.0 * t + white[t, 0], white[t, 1], sigma ** 2, (2.0, 0.0))
             for t in range(n)]
    assert scatter.ratio(tuple(_run(fixes))) == pytest.approx(1.0, abs=0.04)
    # coloured noise of 4 m with a 5 s correlation time, which the accuracy leaves out
    phi, mp = math.exp(-1 / 5), np.zeros(2)
    coloured = []
    for t in range(n):
        mp = phi * mp + math.sqrt(1 - phi * phi) * 4.0 * rng.standard_normal(2)
        coloured.append((float(t), 2.0 * t + white[t, 0] + mp[0], white[t, 1] + mp[1],
                         sigma ** 2, (2.0, 0.0)))
    # per lag and axis 2 σ² + 2 · 16 (1 - e^-1) = 28.2 m² against a claim of 2 σ² = 8 m²: a
    # ratio of 1.88; clipped at 4 claims (d² about exponential, mean 56.4 m² over both axes),
    # sqrt(56.4 (1 - exp(-64 / 56.4)) / 16) = 1.55
    assert 1.45 < scatter.ratio(tuple(_run(coloured))) < 1.65
    # a bias the two fixes of a lag share cancels
    biased = [(t, e + 30.0, nn - 20.0, var, v) for t, e, nn, var, v in fixes]
    assert scatter.ratio(tuple(_run(biased))) == pytest.approx(
        scatter.ratio(tuple(_run(fixes))), abs=1e-9)
    assert scatter.ratio(tuple(_run(fixes[:7]))) is None  # two lags: too few


def test_cap() -> None:
    assert scatter.cap(None, 0.5, 10.0, 20.0) is None
    assert scatter.cap(1.5, 0.5, 0.0, 20.0) is None  # off
    assert scatter.cap(0.3, 0.5, 10.0, 20.0) == 100.0
    assert scatter.cap(1.5, 0.5, 10.0, 20.0) == pytest.approx(90.0)
    assert scatter.cap(2.0, 0.5, 100.0, 20.0) == 20.0  # never below the worst band


def _boat(settings: FusionSettings, extra_m: float = 0.0, *, white: float = 1.5,
          acc: float = 2.0, vel_noise: float = 0.0, seed: int = 0, t1: int = 120,
          speed: bool = True, hz: int = 1, vel_every: int = 1) -> list[dict]:
    """East at 2 m/s; GPS 1 Hz with ``white`` m of white noise, reporting ``acc``, and
    ``extra_m`` of coloured noise (τ 5 s) it does not report, its speed and course (with
    ``vel_noise`` m/s per axis) on every ``vel_every``-th fix unless ``speed`` is false; GPS at
    ``hz``, IMU 50 Hz, compass 10 Hz. The CR messages."""
    rng = np.random.default_rng(seed)
    eng = FusionEngine(settings, GEO)
    out: list = []
    phi, mp = math.exp(-1 / (5 * hz)), np.zeros(2)
    for k in range(t1 * 50 + 1):
        t = k / 50
        if k % 5 == 0:
            out += eng.handle(COMPASS, compass(t, 90.0))
        out += eng.handle(IMU, imu(t))
        if k % (50 // hz) == 0:
            mp = phi * mp + math.sqrt(1 - phi * phi) * extra_m * rng.standard_normal(2)
            e, n = rng.normal(0.0, white, 2) + mp
            ve, vn = rng.normal(0.0, vel_noise, 2) + (2.0, 0.0)
            vel = {"speed_mps": math.hypot(ve, vn),
                   "course_deg": math.degrees(math.atan2(ve, vn)) % 360.0} if speed and (
                       k // (50 // hz)) % vel_every == 0 else {}
            out += eng.handle(GPS, gps(t, 2.0 * t + e, n, acc=acc, **vel))
    return _crs(out)


def test_unreported_multipath_lowers_the_cr_within_bounds() -> None:
    s = FusionSettings(gate_sigma=0)  # the gate off: every fix fused
    clean, noisy = _boat(s, 0.0), _boat(s, 6.0)
    late = slice(30, None)
    r_clean = [m["scatter_ratio"] for m in clean[late]]
    r_noisy = [m["scatter_ratio"] for m in noisy[late]]
    assert np.median(r_clean) < 0.9 < 1.4 < np.median(r_noisy)
    for m in clean + noisy:
        validate("confidence_rate", m)
        if m["scatter_ratio"] is None:
            assert m["scatter_cap_pct"] is None
            continue
        assert m["scatter_cap_pct"] == pytest.approx(
            100.0 - s.cr_scatter_pct * max(m["scatter_ratio"] - s.cr_scatter_free, 0.0))
        assert m["cr_pct"] <= m["scatter_cap_pct"] + 1e-9
        # with the clip, a ratio is at most sqrt(CLIP): the rule nudges, never alarms alone
        assert m["scatter_cap_pct"] >= 100.0 - s.cr_scatter_pct * (2.0 - s.cr_scatter_free)
    assert np.mean([m["cr_pct"] for m in noisy[late]]) < np.mean(
        [m["cr_pct"] for m in clean[late]])
    # the first fixes have too few lags: no cap
    assert clean[0]["scatter_ratio"] is None and clean[0]["scatter_cap_pct"] is None


def test_off_in_the_paper_profile_and_without_speed_and_course() -> None:
    assert FusionSettings(cr_profile="paper").cr_scatter_pct == 0.0
    assert FusionSettings().cr_scatter_pct == 10.0
    for m in _boat(FusionSettings(cr_profile="paper"), 6.0, t1=30):
        assert m["scatter_ratio"] is None and m["scatter_cap_pct"] is None
    for m in _boat(FusionSettings(), 6.0, t1=30, speed=False):
        assert m["scatter_ratio"] is None and m["scatter_cap_pct"] is None


@pytest.mark.parametrize(("name", "value"), [
    ("cr_scatter_pct", -1.0), ("cr_scatter_pct", math.inf), ("cr_scatter_free", math.nan),
    ("cr_scatter_lag_s", 0.0), ("cr_scatter_window_s", -1.0), ("cr_tolerance_m", -1.0),
    ("cr_tolerance_m", math.nan)])
def test_scatter_settings_out_of_range_refused(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        FusionSettings(**{name: value})


def test_a_receiver_reporting_a_poor_accuracy_lowers_the_cr() -> None:
    """The estimate's spread (docs/fusion.md): fixes as consistent as ever, but of 12 m, are
    not as trustworthy as fixes of 2 m; ΔS alone rate both alike."""
    s = FusionSettings(gate_sigma=0)
    good, poor = _boat(s, white=2.0, acc=2.0, t1=60), _boat(s, white=12.0, acc=12.0, t1=60)
    for m in good + poor:
        validate("confidence_rate", m)
        assert m["accuracy_cap_pct"] == pytest.approx(max(s.cr_worst_pct, 100.0 * (
            1.0 - math.exp(-s.cr_tolerance_m ** 2 / (2.0 * m["sigma_est_m"] ** 2)))))
        assert m["cr_pct"] <= m["accuracy_cap_pct"] + 1e-9
    late = slice(20, None)
    assert min(m["accuracy_cap_pct"] for m in good[late]) > 99.0
    assert max(m["accuracy_cap_pct"] for m in poor[late]) < 90.0
    assert np.mean([m["cr_method_pct"] for m in poor[late]]) > 85.0  # METHOD §2: consistent
    assert np.mean([m["cr_pct"] for m in poor[late]]) < np.mean(
        [m["cr_pct"] for m in good[late]]) - 10.0
    # 10 Hz fixes of 10 m: the filter's σ alone would be 1.4 m (cap 99.8 %); the floor, a
    # third of the fixes' 1-sigma, keeps the cap where 1 Hz fixes put it
    fast = _boat(s, white=10.0, acc=10.0, hz=10, t1=40)[100:]
    assert all(m["sigma_est_m"] >= 10.0 / 3.0 - 1e-9 for m in fast)
    assert max(m["accuracy_cap_pct"] for m in fast) < 70.0
    assert FusionSettings(cr_profile="paper").cr_tolerance_m == 0.0
    for m in _boat(FusionSettings(cr_profile="paper"), white=12.0, acc=12.0, t1=10):
        assert m["accuracy_cap_pct"] is None


def test_the_claim_holds_the_velocity_error_over_the_lag() -> None:
    # taken as one error over the 5 s (velocities are smoothed): (σv T)² per axis
    fixes = [(float(t), 2.0 * t, 0.0, 1.0, (2.0, 0.0)) for t in range(6)]
    chain: tuple[scatter.ChainFix, ...] = ()
    for t, e, n, var, v in fixes:
        chain = scatter.extend(chain, round(t * NS), e, n, var, v, GAP)
    _, g = scatter.lag(chain, 5 * NS, speed_std=0.2)
    assert g is not None and g.claim == pytest.approx(2 * (1 + 1 + (0.2 * 5) ** 2))


def test_an_rtk_receiver_is_not_judged_against_its_doppler_noise() -> None:
    """Fixes of 2 cm (reported 5 cm, min_accuracy_m) with 0.05 m/s of velocity noise: over 5 s
    the Doppler's integral is off by ~0.1 m, many times the fixes' claim."""
    ratios = {}
    for speed_std in (0.0, 0.1):
        crs = _boat(FusionSettings(cr_scatter_speed_std_mps=speed_std), white=0.02, acc=0.05,
                    vel_noise=0.05, seed=11, t1=60)
        ratios[speed_std] = [m["scatter_ratio"] for m in crs if m["scatter_ratio"] is not None]
    # without: 0.024 m² of scatter (mostly the Doppler's) against a claim of 0.01 m²
    assert np.median(ratios[0.0]) > 1.2
    assert np.median(ratios[0.1]) < 0.6  # the claim 0.1 m²


def test_velocity_at_a_lower_rate_than_the_position_still_counts() -> None:
    """10 Hz positions, speed and course on every tenth (a common receiver): the rule works on
    those, and sees the multipath."""
    s = FusionSettings(gate_sigma=0)
    kw = {"hz": 10, "vel_every": 10, "t1": 90}
    clean, noisy = _boat(s, 0.0, **kw), _boat(s, 6.0, **kw)
    r_clean = [m["scatter_ratio"] for m in clean[300:] if m["scatter_ratio"] is not None]
    r_noisy = [m["scatter_ratio"] for m in noisy[300:] if m["scatter_ratio"] is not None]
    assert len(r_clean) > 500 and np.median(r_clean) < 0.9 < 1.4 < np.median(r_noisy)
