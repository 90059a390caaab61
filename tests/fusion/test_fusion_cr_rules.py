"""Our CR rules around METHOD §2 (docs/fusion.md, "CR profiles"): the profiles, k from the
Rayleigh quantile, the gate-reset hold, the smoothing window, the outage k."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fusion_msgs import GEO, compass, gps, imu
from test_fusion_engine import _crs, _straight

from schemas.registry import COMPASS, CR, GPS, IMU
from services.fusion.engine import NS, FusionEngine
from services.fusion.settings import FusionSettings


def test_profiles_fill_unset_settings_and_explicit_ones_win() -> None:
    p = FusionSettings(cr_profile="paper")
    assert (p.cr_k, p.cr_reset_hold_s, p.cr_window_s, p.outage_k) == (1.0, 0.0, 0.0, 1.0)
    assert p.cr_hold_after_outage is False and p.cr_release_on_return is False
    assert FusionSettings(cr_profile="paper", cr_k=1.5).outage_k == 1.5  # METHOD has one k
    c = FusionSettings()
    assert c.cr_profile == "calibrated"
    assert (c.cr_reset_hold_s, c.cr_window_s, c.outage_k) == (60.0, 5.0, 1.0)
    assert c.cr_release_on_return is True
    assert c.cr_hold_needs_step is False and c.cr_step_hold_to_return is False
    assert c.cr_release_by_step is True and p.cr_release_by_step is False
    assert p.cr_hold_needs_step is False and p.cr_step_hold_to_return is False
    # k: P(good | consistent) = Rayleigh CDF at k = 1 - exp(-k²/2) = 0.9
    assert 1.0 - math.exp(-c.cr_k ** 2 / 2.0) == pytest.approx(0.9)
    assert FusionSettings(cr_k=1.2, cr_window_s=0).cr_k == 1.2
    with pytest.raises(ValueError):
        FusionSettings(cr_profile="nope")
    with pytest.raises(ValueError):
        FusionSettings(cr_window_s=-1.0)


def _healthy_grades(settings: FusionSettings, n: int = 400) -> list[str]:
    """A moored vessel whose fixes have exactly the reported white noise (a consistent filter):
    the ΔS(1) grade of every fix after the filter settled."""
    rng = np.random.default_rng(7)
    eng = FusionEngine(settings, GEO)
    grades = []
    for i in range(n):
        for j in range(10):
            eng.handle(COMPASS, compass(i + j / 10, 0.0))
        e, nn = rng.normal(0.0, 2.0, 2)
        for topic, m in eng.handle(GPS, gps(i + 0.95, e, nn, acc=2.0)):
            if topic is CR and i >= 30:
                grades.append(m["components"][0]["grade"])
    return grades


def test_rayleigh_k_makes_good_mean_good_for_a_consistent_filter() -> None:
    # a near-zero Q: the moored vessel does not accelerate, so the filter is consistent
    q = {"gate_sigma": 0, "cv_accel_noise_mps2": 0.01}
    paper = _healthy_grades(FusionSettings(cr_profile="paper", **q))
    cal = _healthy_grades(FusionSettings(**q))
    # ΔS(1)/s1 is Rayleigh: k = 1 grades 1 - exp(-1/2) = 39 % good; k = 2.146, 90 % (370 fixes)
    assert paper.count("good") / len(paper) == pytest.approx(0.39, abs=0.06)
    assert cal.count("good") / len(cal) == pytest.approx(0.90, abs=0.04)


def test_gate_reset_holds_cr_at_worst_then_releases() -> None:
    s = FusionSettings(gate_sigma=5.0, gate_reset_after=3, cr_reset_hold_s=20.0,
                       cr_step_hold_to_return=False)
    eng = FusionEngine(s, GEO)
    good = _crs(_straight(eng, 0, 20))
    jumped = _crs(_straight(eng, 20.02, 60, offset=(60.0, 0.0)))
    assert eng.events["gate_resets"] == 1
    fixes = [m for m in jumped if m["mode"] == "update"]
    reset_t = fixes[0]["stamp_ns"]  # the reset fix is the first accepted after the jump
    held = [m for m in fixes if m["stamp_ns"] < reset_t + 20 * 10**9]
    after = [m for m in fixes if m["stamp_ns"] >= reset_t + 20 * 10**9]
    assert len(held) >= 19 and all(m["cr_pct"] == s.cr_worst_pct for m in held)
    assert all(m["cap_pct"] == s.cr_worst_pct for m in held)
    assert held[-1]["cr_method_pct"] > 80.0  # the METHOD CR alone sees a consistent track
    assert after and after[-1]["cap_pct"] is None and after[-1]["cr_pct"] > 80.0
    assert min(m["cr_pct"] for m in good[3:]) > 80.0


def _jump(settings: FusionSettings, second: tuple[float, float], length_s: float = 15.0
          ) -> tuple[FusionEngine, list[dict]]:
    """Fixes jump 60 m east at 20 s; after ``length_s`` they move to ``second`` (back on the
    truth: (0, 0)); the update CRs from then to 40 s after it."""
    eng = FusionEngine(settings, GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 20 + length_s, offset=(60.0, 0.0))
    t1 = 20 + length_s
    out = _crs(_straight(eng, t1 + 0.02, t1 + 40, offset=second))
    return eng, [m for m in out if m["mode"] == "update"]


@pytest.mark.parametrize("rule", [True, False])
def test_a_reset_back_onto_the_old_track_ends_the_hold(rule: bool) -> None:
    """The jump ends: the gate refuses the returning fixes and resets again, by the opposite of
    the first reset's shift. With cr_release_on_return that reset ends the hold (the fixes came
    back to the track they left) instead of starting a new one on a healthy estimate."""
    s = FusionSettings(gate_reset_after=3, cr_release_on_return=rule)
    eng, fixes = _jump(s, (0.0, 0.0))
    assert eng.events["gate_resets"] == 2
    assert eng.events["cr_hold_releases"] == (1 if rule else 0)
    late = [m for m in fixes if m["stamp_ns"] >= 50 * 10**9]  # 10 s after the return reset
    if rule:
        assert all(m["cap_pct"] is None and m["cr_pct"] > 80.0 for m in late)
    else:
        assert all(m["cap_pct"] == 20.0 and m["cr_pct"] == 20.0 for m in late)


def test_a_reset_that_does_not_undo_the_last_one_holds_again() -> None:
    """The fixes jump a second time, to 60 m north of the truth: not back on the old track (the
    shifts (+60, 0) and (-60, +60) do not cancel), so the second reset holds anew."""
    eng, fixes = _jump(FusionSettings(gate_reset_after=3), (0.0, 60.0))
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 0
    assert all(m["cap_pct"] == 20.0 for m in fixes[-10:])


@pytest.mark.parametrize(("to_return", "release"), [(True, True), (False, True), (True, False)])
def test_a_step_holds_until_the_fixes_step_back(to_return: bool, release: bool) -> None:
    """A 60 m jump lasting 90 s, longer than cr_reset_hold_s (60), off a track confirmed for
    70 s: with cr_step_hold_to_return the hold lasts until the fixes step back; without, or
    when no return can end it (cr_release_on_return false), it runs out at 60 s, while the
    fixes are still off."""
    to_return = to_return and release
    s = FusionSettings(gate_reset_after=3, cr_step_hold_to_return=to_return,
                       cr_release_on_return=release)
    eng = FusionEngine(s, GEO)
    _straight(eng, 0, 70)
    jumped = [m for m in _crs(_straight(eng, 70.02, 160, offset=(60.0, 0.0)))
              if m["mode"] == "update"]
    late = [m for m in jumped if m["stamp_ns"] >= 140 * 10**9]
    assert all((m["cap_pct"] == 20.0) == to_return for m in late)
    if not release:
        return
    back = [m for m in _crs(_straight(eng, 160.02, 190)) if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 1
    assert all(m["cap_pct"] is None for m in back) and back[-1]["cr_pct"] > 80.0


@pytest.mark.parametrize("rule", [True, False])
def test_a_reset_after_the_fixes_crept_away_holds_nothing(rule: bool) -> None:
    """The IMU reads 0.3 m/s² too much forward: the filter drifts off fixes that move smoothly
    (no fix steps from the one before), and the gate resets it again and again. With
    cr_hold_needs_step those resets, which mend the filter, hold nothing; the METHOD CR alone
    reports the drift between them."""
    # sigma_a 0.3 (the default until the eleventh session): the filter drifts past the gate
    eng = FusionEngine(FusionSettings(gate_reset_after=3, cr_hold_needs_step=rule,
                                      accel_noise_mps2=0.3), GEO)
    _straight(eng, 0, 30)
    fixes = [m for m in _crs(_straight(eng, 30.02, 90, accel_bias=0.3, course=False))
             if m["mode"] == "update"]
    assert eng.events["gate_resets"] >= 5
    if rule:
        assert all(m["cap_pct"] is None for m in fixes)
        assert 30.0 < min(m["cr_pct"] for m in fixes[-10:]) < 80.0
    else:  # some of those resets hold (the others release), on an estimate that was mended
        assert sum(m["cap_pct"] == 20.0 for m in fixes) >= 10


def _held(fixes: list[dict], t0: float, t1: float) -> list[bool]:
    """Per update fix stamped in [t0, t1) s: whether the hold's cap was on it."""
    return [m["cap_pct"] is not None for m in fixes if t0 * NS <= m["stamp_ns"] < t1 * NS]


def _updates(out: list) -> list[dict]:
    return [m for m in _crs(out) if m["mode"] == "update"]


@pytest.mark.parametrize("two_steps", ["out", "back"])
def test_a_jump_in_two_steps_is_one_jump(two_steps: str) -> None:
    """60 m out and back, one of the two in two 30 m steps a second apart: the steps of a run
    are summed, so the return still cancels the jump."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 99)
    _straight(eng, 99.02, 100, offset=(30.0 if two_steps == "out" else 60.0, 0.0))
    fixes = _updates(_straight(eng, 100.02, 159, offset=(60.0, 0.0)))
    _straight(eng, 159.02, 160, offset=(30.0 if two_steps == "back" else 0.0, 0.0))
    fixes += _updates(_straight(eng, 160.02, 200))
    assert eng.events["cr_hold_releases"] == 1
    assert all(_held(fixes, 110, 159)) and not any(_held(fixes, 170, 200))


def test_the_second_stage_of_a_jump_keeps_the_hold() -> None:
    """+60 m at 100 s, +85 m from 105 s (refused again right after the first reset), back at
    250 s: with cr_step_hold_to_return held from the first reset to the return, which cancels
    both stages."""
    eng = FusionEngine(FusionSettings(cr_step_hold_to_return=True), GEO)
    _straight(eng, 0, 100)
    _straight(eng, 100.02, 105, offset=(60.0, 0.0))
    fixes = _updates(_straight(eng, 105.02, 250, offset=(85.0, 0.0)))
    fixes += _updates(_straight(eng, 250.02, 280))
    assert eng.events["gate_resets"] == 3 and eng.events["cr_hold_releases"] == 1
    assert all(_held(fixes, 110, 250)) and not any(_held(fixes, 260, 280))


def test_one_true_fix_inside_a_jump_does_not_end_its_hold() -> None:
    """A 60 m jump from 100 s to 250 s (held until the return: cr_step_hold_to_return) with one
    fix on the truth at 150 s: its step back is undone by the next fix's, so the sum is no
    return."""
    eng = FusionEngine(FusionSettings(cr_step_hold_to_return=True), GEO)
    _straight(eng, 0, 100)
    fixes = _updates(_straight(eng, 100.02, 149, offset=(60.0, 0.0)))
    fixes += _updates(_straight(eng, 149.02, 150))
    fixes += _updates(_straight(eng, 150.02, 250, offset=(60.0, 0.0)))
    assert eng.events["cr_hold_releases"] == 0
    assert all(_held(fixes, 110, 250))


def test_a_return_after_an_outage_ends_the_hold() -> None:
    """Jump, a 10 s outage during it, and the fixes come back on the truth: no step can be
    measured across the gap, so that reset is kept with its shift, which cancels the jump."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 100)
    _straight(eng, 100.02, 130, offset=(60.0, 0.0))
    _straight(eng, 130.02, 140, gps_on=lambda t: False)
    fixes = _updates(_straight(eng, 140.02, 180))
    assert eng.events["cr_hold_releases"] == 1 and not any(_held(fixes, 150, 180))


def test_a_filter_restart_leaves_only_the_timed_hold() -> None:
    """A jump, then every sensor silent for 40 s: the filter restarts, so no return can be
    recognised any more; the hold ends where cr_reset_hold_s after its reset puts it."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 100)
    _straight(eng, 100.02, 130, offset=(60.0, 0.0))
    fixes = _updates(_straight(eng, 170, 200))
    assert eng.events["gap_reinit"] == 1 and not any(_held(fixes, 170, 200))


def _ramp(eng: FusionEngine, t0: int, per_fix: float, n: int, t1: int) -> list[dict]:
    """From t0, the fixes move ``per_fix`` m east per fix for n fixes, then stay off to t1."""
    out = []
    for k in range(n):
        out += _updates(_straight(eng, t0 + k + 0.02, t0 + k + 1, offset=(per_fix * (k + 1), 0)))
    return out + _updates(_straight(eng, t0 + n + 0.02, t1, offset=(per_fix * n, 0.0)))


def test_a_jump_that_ramps_in_is_held_and_its_return_ends_the_hold() -> None:
    """60 m over four fixes (a receiver smoothing the jump: no single step beyond the gate),
    from 100 s to 160 s, back in one step: the reset onto it holds (for cr_reset_hold_s: it
    is no step), and the return, which cancels the resets' shifts, starts no new hold."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 100)
    fixes = _ramp(eng, 100, 15.0, 4, 160)
    fixes += _updates(_straight(eng, 160.02, 260))
    assert any(_held(fixes, 105, 160)) and eng.events["cr_hold_releases"] == 1
    assert not any(_held(fixes, 170, 260))


@pytest.mark.parametrize("jump_m", [16.0, 18.0, 22.0])
def test_a_jump_near_the_gate_is_held_and_released(jump_m: float) -> None:
    """Jumps of about the gate's size, with white noise as reported (seeded): whichever of the
    two steps crosses the step threshold, the jump is held and the return ends the hold."""
    rng = np.random.default_rng(int(jump_m))
    eng = FusionEngine(FusionSettings(), GEO)
    fixes: list[dict] = []
    for k in range(0, 260):
        off = jump_m if 100 <= k < 160 else 0.0
        e, n = rng.normal(0.0, 1.5, 2)
        for j in range(50):
            t = k + j / 50
            if j % 5 == 0:
                eng.handle(COMPASS, compass(t, 90.0))
            eng.handle(IMU, imu(t))
        fixes += _updates(eng.handle(GPS, gps(k + 1.0, 2.0 * (k + 1) + off + e, n, acc=1.5,
                                              speed_mps=2.0, course_deg=90.0)))
    assert not any(_held(fixes, 180, 260))


def test_a_step_off_an_unconfirmed_track_holds_only_the_timed_hold() -> None:
    """The first fix is 80 m off, the next ones true: the track the reset leaves had one fix,
    so nothing confirmed it; the hold is cr_reset_hold_s long, not until a return."""
    eng = FusionEngine(FusionSettings(), GEO)
    _straight(eng, 0, 0, offset=(80.0, 0.0))
    fixes = _updates(_straight(eng, 0.02, 120))
    assert eng.events["gate_resets"] == 1
    assert any(_held(fixes, 5, 60)) and not any(_held(fixes, 70, 120))


@pytest.mark.parametrize("by_step", [True, False])
def test_a_return_the_gate_lets_in_ends_the_hold(by_step: bool) -> None:
    """A 20 m jump, reset onto after 12 refused fixes; the fixes step back and, the predicted
    covariance having grown over the refused ones, the gate lets them in before another reset.
    With cr_release_by_step that step back is the return; without, only a reset can be."""
    # sigma_a 0.3 (the default until the eleventh session): with 0.45 the covariance grown over
    # ten refused fixes already lets the jump itself in, before the reset
    s = FusionSettings(gate_reset_after=12, cr_release_by_step=by_step, accel_noise_mps2=0.3)
    eng = FusionEngine(s, GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 40, offset=(20.0, 0.0))
    back = [m for m in _crs(_straight(eng, 40.02, 70)) if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 1
    assert eng.events["cr_hold_releases"] == (1 if by_step else 0)
    assert back[-1]["cap_pct"] == (None if by_step else 20.0)


def test_a_return_after_the_hold_ran_out_starts_no_new_hold() -> None:
    """A jump longer than the hold: the hold ends while the fixes are still off (nothing in the
    filter can tell), and the reset that brings them back still counts as the return."""
    s = FusionSettings(gate_reset_after=3, cr_reset_hold_s=20.0, cr_step_hold_to_return=False)
    eng, fixes = _jump(s, (0.0, 0.0), length_s=40.0)
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 1
    assert all(m["cap_pct"] is None for m in fixes) and fixes[-1]["cr_pct"] > 80.0


@pytest.mark.parametrize(("off_m", "released"), [(12.0, True), (18.0, True), (30.0, False)])
def test_a_return_is_judged_on_both_shifts_uncertainty(off_m: float, released: bool) -> None:
    """The fixes come back 12, 18 or 30 m east of the truth: the two shifts' sum, against their
    summed innovation covariances (about 4 m per axis here), is 3, 4.4 or 7 sigma: within
    gate_sigma (5) is a return, beyond it a new hold. (18 m is 6 sigma of one shift's
    covariance: a return is judged on both.)"""
    eng, fixes = _jump(FusionSettings(gate_reset_after=3), (off_m, 0.0))
    assert eng.events["gate_resets"] == 2
    assert eng.events["cr_hold_releases"] == (1 if released else 0)
    assert all((m["cap_pct"] is None) == released for m in fixes[-10:])


def test_a_return_to_the_middle_track_keeps_the_first_jumps_hold() -> None:
    """Jump 60 m east, then 60 m north of that, then back to the first jump's track: that undoes
    the second reset only, so the first one's hold (still in force) is restored; the return to
    the truth then undoes the first."""
    eng = FusionEngine(FusionSettings(gate_reset_after=3), GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 35, offset=(60.0, 0.0))
    _straight(eng, 35.02, 50, offset=(60.0, 60.0))
    middle = [m for m in _crs(_straight(eng, 50.02, 65, offset=(60.0, 0.0)))
              if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 3 and eng.events["cr_hold_releases"] == 1
    assert all(m["cap_pct"] == 20.0 for m in middle)
    back = [m for m in _crs(_straight(eng, 65.02, 90)) if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 4 and eng.events["cr_hold_releases"] == 2
    assert all(m["cap_pct"] is None for m in back) and back[-1]["cr_pct"] > 80.0


def test_a_reset_after_an_outage_counts_towards_the_return() -> None:
    """Jump 60 m east; an outage; the fixes come back 30 m further north (a reset after the
    outage: no hold of its own); then back on the truth: the sum of all three shifts cancels,
    so that is the return to the track before the jump."""
    eng = FusionEngine(FusionSettings(gate_reset_after=3), GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 30, offset=(60.0, 0.0))
    _straight(eng, 30.02, 40, gps_on=lambda t: False)
    _straight(eng, 40.02, 50, offset=(60.0, 30.0))
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 0
    back = [m for m in _crs(_straight(eng, 50.02, 75)) if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 3 and eng.events["cr_hold_releases"] == 1
    assert all(m["cap_pct"] is None for m in back[-10:])


@pytest.mark.parametrize("by_step", [True, False])
def test_only_a_hold_starting_reset_or_a_step_can_be_returned_to(by_step: bool) -> None:
    """An outage; the fixes come back 30 m north (a reset after the outage, no hold), then jump
    back 30 m south: that cancels the outage reset's shift, but that reset held nothing and
    its shift across the gap holds dead reckoning's drift too (with its large covariance a
    return to it would be judged loosely), so this is a jump inside a continuous stream, and
    it holds."""
    eng = FusionEngine(FusionSettings(gate_reset_after=3, cr_release_by_step=by_step), GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 30, gps_on=lambda t: False)
    _straight(eng, 30.02, 40, offset=(0.0, 30.0))
    fixes = [m for m in _crs(_straight(eng, 40.02, 60)) if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 0
    assert all(m["cap_pct"] == 20.0 for m in fixes[-10:])


def test_without_a_gate_no_steps_are_kept() -> None:
    """gate_sigma 0: no fix is refused, so no reset can happen and no step is kept (with the
    gate off, keeping every accepted fix as a step made each fix search them all)."""
    eng = FusionEngine(FusionSettings(gate_sigma=0.0), GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 60, offset=(60.0, 0.0))
    assert eng.st.tracks_left == () and eng.events["gate_resets"] == 0


def test_a_return_is_recognised_only_within_its_window() -> None:
    s = FusionSettings(gate_reset_after=3, cr_return_window_s=10.0)
    eng, fixes = _jump(s, (0.0, 0.0), length_s=15.0)
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 0
    assert all(m["cap_pct"] == 20.0 for m in fixes[-10:])


def test_a_filter_restart_forgets_the_tracks_left() -> None:
    """Jump 60 m east, then every sensor silent for 40 s (the filter restarts on the next fix,
    on the truth), then a jump 60 m west: the opposite of the first shift, but of the old
    filter's track, so it is a new jump and holds."""
    eng = FusionEngine(FusionSettings(gate_reset_after=3), GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 40, offset=(60.0, 0.0))
    _straight(eng, 80, 120)
    assert eng.events["gap_reinit"] == 1
    fixes = [m for m in _crs(_straight(eng, 120.02, 150, offset=(-60.0, 0.0)))
             if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 2 and eng.events["cr_hold_releases"] == 0
    assert all(m["cap_pct"] == 20.0 for m in fixes[-10:])


def test_paper_profile_has_no_reset_hold() -> None:
    eng = FusionEngine(FusionSettings(cr_profile="paper", gate_reset_after=3), GEO)
    _straight(eng, 0, 20)
    fixes = [m for m in _crs(_straight(eng, 20.02, 40, offset=(60.0, 0.0)))
             if m["mode"] == "update"]
    assert eng.events["gate_resets"] == 1
    assert all(m["cap_pct"] is None and m["cr_pct"] == m["cr_method_pct"] for m in fixes)
    assert fixes[-1]["cr_pct"] > 50.0


def _caps(m: dict) -> list[float]:
    return [c for c in (m["cap_pct"], m["scatter_cap_pct"], m["accuracy_cap_pct"]) if c is not None]


def test_window_is_the_mean_of_the_recent_fixes_method_cr() -> None:
    """cr_pct = min(window mean of cr_method_pct, the caps in force), as docs/fusion.md says
    (the first fixes, while the filter converges, are capped by the estimate's spread)."""
    eng = FusionEngine(FusionSettings(cr_window_s=3.5), GEO)
    msgs = [m for m in _crs(_straight(eng, 0, 40)) if m["mode"] == "update"]
    for i, m in enumerate(msgs):
        recent = [x["cr_method_pct"] for x in msgs[max(0, i - 3):i + 1]]  # fixes 1 s apart
        assert m["cr_pct"] == pytest.approx(min([sum(recent) / len(recent)] + _caps(m)))
    assert any(m["accuracy_cap_pct"] < 100.0 for m in msgs[:3])
    assert all(m["scatter_cap_pct"] is not None for m in msgs[10:])
    eng0 = FusionEngine(FusionSettings(cr_window_s=0), GEO)
    assert all(m["cr_pct"] == min([m["cr_method_pct"]] + _caps(m))
               for m in _crs(_straight(eng0, 0, 20)))


def test_calibrated_outage_falls_as_fast_as_the_papers() -> None:
    seqs = []
    for s in (FusionSettings(cr_profile="paper"), FusionSettings()):
        eng = FusionEngine(s, GEO)
        _straight(eng, 0, 30)
        seqs.append([m["cr_method_pct"] for m in _crs(_straight(eng, 30.02, 70,
                                                                 gps_on=lambda t: False))])
    # the same outage_k = 1: the band value of the predicted spread is the same
    paper, cal = seqs
    assert cal[-1] == paper[-1] == 20.0
    first_worst = [next(i for i, c in enumerate(q) if c == 20.0) for q in seqs]
    assert first_worst[0] == first_worst[1]


def _reset_after_outage(settings: FusionSettings) -> list[dict]:
    """Fixes stop for 20 s and come back 60 m away (the dead reckoning had drifted): gated, then
    the gate resets onto them. The update CRs after the outage."""
    eng = FusionEngine(settings, GEO)
    _straight(eng, 0, 20)
    _straight(eng, 20.02, 40, gps_on=lambda t: False)
    out = _crs(_straight(eng, 40.02, 70, offset=(60.0, 0.0)))
    assert eng.events["gate_resets"] == 1
    return [m for m in out if m["mode"] == "update"]


def test_reset_right_after_an_outage_does_not_hold_by_default() -> None:
    fixes = _reset_after_outage(FusionSettings(gate_reset_after=3))
    assert all(m["cap_pct"] is None for m in fixes) and fixes[-1]["cr_pct"] > 80.0
    held = _reset_after_outage(FusionSettings(gate_reset_after=3, cr_hold_after_outage=True))
    assert all(m["cap_pct"] == 20.0 and m["cr_pct"] == 20.0 for m in held)



def test_outage_method_cr_is_before_the_window_and_the_hold() -> None:
    """cr_method_pct of an outage message: the outage rule on the last fix's METHOD CR, not on
    the published (smoothed, capped) one; cr_pct is that with the window and the hold."""
    s = FusionSettings(gate_sigma=5.0, gate_reset_after=3, cr_reset_hold_s=60.0)
    eng = FusionEngine(s, GEO)
    _straight(eng, 0, 20)
    fixes = [m for m in _crs(_straight(eng, 20.02, 30, offset=(60.0, 0.0)))
             if m["mode"] == "update"]
    outage = [m for m in _crs(_straight(eng, 30.02, 36, gps_on=lambda t: False))
              if m["mode"] == "outage"]
    assert outage and all(m["cap_pct"] == m["cr_pct"] == 20.0 for m in outage)
    first = outage[0]
    assert first["cr_method_pct"] == min(fixes[-1]["cr_method_pct"],
                                         first["components"][0]["cr_pct"])
    assert first["cr_method_pct"] > 80.0



class _Recorder:
    """Stands in for an engine to collect the messages ``_straight`` makes, in time order."""

    def __init__(self) -> None:
        self.msgs: list = []

    def handle(self, topic, msg) -> list:
        self.msgs.append((topic, msg))
        return []


def _jumpy_run() -> list:
    """A vessel with an IMU start after the first fix, a 60 m jump (gate resets) and an outage."""
    rec = _Recorder()
    rec.handle(COMPASS, compass(0.0, 90.0))
    rec.handle(GPS, gps(0.0, 0.0, 0.0, speed_mps=2.0, course_deg=90.0))
    _straight(rec, 0.02, 20)
    _straight(rec, 20.02, 30, offset=(60.0, 0.0))
    _straight(rec, 30.02, 40, gps_on=lambda t: t > 36)
    return rec.msgs


@pytest.mark.parametrize("seed", range(6))
def test_replays_give_the_in_order_state_and_event_counts(seed: int) -> None:
    """Every fix and a tenth of the rest, delayed at random (up to 0.6 s, inside the 1.5 s
    window), arrive after later ones: state, fused counts and events (gate resets, IMU start)
    equal in-order processing. The code before counted a re-run's events again (gate resets
    3 for 2), then only on first processing (the IMU start lost)."""
    s = FusionSettings(gate_sigma=5.0, gate_reset_after=2)
    msgs = _jumpy_run()
    rng = np.random.default_rng(seed)
    arrival = [m["stamp_ns"] + (int(rng.uniform(0, 0.6) * 1e9)
                                if topic is GPS or rng.random() < 0.1 else 0)
               for topic, m in msgs]
    shuffled_msgs = [msgs[i] for i in sorted(range(len(msgs)), key=lambda i: (arrival[i], i))]
    ordered, shuffled = FusionEngine(s, GEO), FusionEngine(s, GEO)
    ratios: list[dict[int, float | None]] = [{}, {}]  # per fix: its CR's scatter ratio
    for eng, seq, got in ((ordered, msgs, ratios[0]), (shuffled, shuffled_msgs, ratios[1])):
        for topic, m in seq:
            for out_topic, out in eng.handle(topic, m):
                if out_topic is CR and out["mode"] != "outage":
                    got[out["stamp_ns"]] = out["scatter_ratio"]
    assert shuffled.events["replays"] > 0 and not shuffled.rejected.get("gps: late")
    events = {k: v for k, v in shuffled.events.items() if k != "replays"}
    assert events == dict(ordered.events) and ordered.events["gate_resets"] >= 1
    assert shuffled.st.fixes_used == ordered.st.fixes_used
    np.testing.assert_allclose(shuffled.kf.x, ordered.kf.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(shuffled.kf.P, ordered.kf.P, rtol=0, atol=1e-9)
    # the fixes' scatter is state too: every fix's CR has the in-order ratio
    assert ratios[1] == ratios[0] and sum(r is not None for r in ratios[0].values()) > 10


def test_an_event_that_only_a_replay_brings_about_is_counted() -> None:
    """The fix at 21 s (the first after a 60 m jump) arrives after the one at 22 s: only the
    re-run of 22 s, the second gated fix in a row, makes the gate reset."""
    s = FusionSettings(gate_sigma=5.0, gate_reset_after=2)
    eng = FusionEngine(s, GEO)
    _straight(eng, 0, 20)
    late = gps(21.0, 102.0, 0.0, speed_mps=2.0, course_deg=90.0)
    _straight(eng, 20.02, 22.0, offset=(60.0, 0.0), gps_on=lambda t: t != 21.0)
    assert eng.events["gate_resets"] == 0
    eng.handle(GPS, late)
    assert eng.events["replays"] == 1 and eng.events["gate_resets"] == 1
