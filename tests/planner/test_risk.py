"""Risk assessment (METHOD §3): eq. (12), (13), Table II grades and the paper's Table IV."""

from __future__ import annotations

import pytest

from services.planner import risk

P = risk.RiskParams()  # A = 75 %, To_Obs = To_CR = 0.5, alpha 0.5 / 0.8 (Table III)

# step, CR %, min_dObs px, d_safe, w(CR), w(Obs), RA, alpha as printed (Table IV)
TABLE_IV = [
    (11, 63.52, 36.470, 40, 0.1531, 0.0883, 1, 0.077),
    (16, 53.58, 28.660, 40, 0.2856, 0.2835, 1, 0.140),
    (21, 85.30, 38.630, 40, -0.137, 0.0343, 1, 0.017),
    (25, 56.50, 9.179, 10, 0.2467, 0.0821, 1, 0.120),
]


@pytest.mark.parametrize("step,cr,dobs,dsafe,wcr,wobs,ra,alpha", TABLE_IV)
def test_table_iv(step, cr, dobs, dsafe, wcr, wobs, ra, alpha) -> None:
    r = risk.assess(cr, dobs, dsafe, P, near_goal=dsafe == 10)
    # w(CR), w(Obs) to the printed precision, half a unit of the last digit (step 21's w(CR) is
    # METHOD's −0.137: the paper itself prints "20.00" there, a misprint — slip one)
    half = 5e-5 + 1e-12
    assert r.w_cr == pytest.approx(wcr, abs=10 * half if step == 21 else half)
    assert r.w_obs == pytest.approx(wobs, abs=half)
    assert r.ra == ra
    # alpha: the paper has only 2 significant figures — slip two: rows 16 (0.1428 printed
    # "0.140") and 25 (0.1233 printed "0.120") look like 3 figures but are not; the others agree
    # to half a unit of the printed last digit
    tol = 5e-3 + 1e-12 if step in (16, 25) else 5e-4 + 1e-12
    assert r.alpha == pytest.approx(alpha, abs=tol)
    assert r.alpha == pytest.approx(max(r.w_cr, r.w_obs) / 2)


@pytest.mark.parametrize("step,cr,dobs", [(1, 61.47, 87.280), (6, 20.00, 97.910)])
def test_table_iv_rows_without_collision_risk(step, cr, dobs) -> None:
    # Table IV's first two rows (METHOD §3's test vector leaves them out): min_dObs beyond
    # d_safe = 40 px gives RA 0 and alpha 0.000 whatever the CR (the paper prints w as N/A)
    r = risk.assess(cr, dobs, 40, P)
    assert (r.ra, r.alpha) == (0, 0.0)


def test_exact_alphas_of_table_iv() -> None:
    exact = [0.0765, 0.1428, 0.0171, 0.1233]  # METHOD §3's "α exact" column
    for (_, cr, dobs, dsafe, *_), a in zip(TABLE_IV, exact, strict=True):
        assert risk.assess(cr, dobs, dsafe, P).alpha == pytest.approx(a, abs=5e-5)


def test_equations() -> None:
    assert risk.w_obs(40, 30) == pytest.approx(0.25)  # eq. (12)
    assert risk.w_cr(75, 60) == pytest.approx(0.2)  # eq. (13)


def test_grades() -> None:
    # RA 0: no collision risk, whatever the CR
    r0 = risk.assess(10.0, 40.0, 40.0, P)
    assert (r0.ra, r0.alpha) == (0, 0.0)
    # II: one weight above its threshold → alpha_small
    assert risk.assess(30.0, 35.0, 40.0, P).ra == 2  # w(CR) 0.6, w(Obs) 0.125
    assert risk.assess(90.0, 5.0, 40.0, P).alpha == 0.5  # w(Obs) 0.875, w(CR) < 0
    # III: both above → alpha_large
    r3 = risk.assess(20.0, 5.0, 40.0, P)
    assert (r3.ra, r3.alpha) == (3, 0.8)
    # thresholds are "below" for grade I: exactly 0.5 is not below, for either weight
    assert risk.assess(37.5, 39.0, 40.0, P).ra == 2  # w(CR) 0.5, w(Obs) 0.025
    assert risk.assess(74.0, 20.0, 40.0, P).ra == 2  # w(CR) 0.013, w(Obs) 0.5


def test_d_safe_switch_near_goal() -> None:
    assert risk.d_safe_in_force(100.0, 40, 10, 50) == (40, False)
    assert risk.d_safe_in_force(50.0, 40, 10, 50) == (10, True)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError):
        risk.assess(float("nan"), 1.0, 40, P)
    with pytest.raises(ValueError):
        risk.assess(50.0, 1.0, 0.0, P)
    with pytest.raises(ValueError):
        risk.RiskParams(a_pct=0)
    for bad in ({"alpha_small": -0.1}, {"alpha_large": 1.5}, {"alpha_large": float("nan")},
                {"alpha_small": 1.5}, {"alpha_large": -0.1}, {"alpha_small": float("nan")}):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            risk.RiskParams(**bad)
    edges = risk.RiskParams(alpha_small=0.0, alpha_large=1.0)  # [0, 1]: both ends allowed
    assert (edges.alpha_small, edges.alpha_large) == (0.0, 1.0)
    assert risk.RiskParams(alpha_small=1.0, alpha_large=0.0).alpha_small == 1.0


def _r(ra: int, alpha: float, cr: float = 90.0) -> risk.Risk:
    return risk.Risk(cr, 75.0, (75.0 - cr) / 75.0, 30.0, 40.0, 0.25, ra, alpha, False)


S = 1_000_000_000


def test_a_higher_grade_at_once_a_lower_one_once_nothing_higher_came_for_clear_s() -> None:
    hold = risk.GradeHold(5.0)
    assert hold.in_force(_r(1, 0.1), 0) == _r(1, 0.1)  # the first
    three = _r(3, 0.8)
    assert hold.in_force(three, 1 * S) == three  # a rise: at once
    got = hold.in_force(_r(2, 0.5, cr=95.0), 2 * S)
    assert (got.ra, got.alpha, got.cr_pct, got.ra_assessed) == (3, 0.8, 95.0, 2)  # held
    assert got.as_msg()["ra_assessed"] == 2 and three.as_msg()["ra_assessed"] == 3
    assert hold.in_force(_r(0, 0.0), 6 * S).ra == 3  # III was assessed 5 s ago
    # III's 5 s are up: the highest grade since, II (at 2 s), not the momentary 0
    got = hold.in_force(_r(0, 0.0), 6 * S + 1)
    assert (got.ra, got.alpha, got.ra_assessed) == (2, 0.5, 0)
    assert hold.in_force(_r(0, 0.0), 7 * S + 1) == _r(0, 0.0)  # nothing above 0 for 5 s
    assert hold.in_force(_r(1, 0.2), 8 * S) == _r(1, 0.2)


def test_a_held_grade_keeps_its_largest_alpha_and_never_less_than_the_current() -> None:
    hold = risk.GradeHold(5.0)
    hold.in_force(_r(1, 0.3), 0)
    hold.in_force(_r(1, 0.1), 1 * S)
    assert hold.in_force(_r(0, 0.0), 2 * S).alpha == 0.3
    # settings where grade I's alpha exceeds grade II's (to_obs = to_cr = 0.9, alpha_small 0.3)
    hold = risk.GradeHold(5.0)
    hold.in_force(_r(2, 0.3), 0)
    got = hold.in_force(_r(1, 0.433), 1 * S)
    assert (got.ra, got.alpha) == (2, 0.433)


def test_peek_keeps_nothing_and_zero_is_the_papers_instantaneous_grade() -> None:
    hold = risk.GradeHold(5.0)
    hold.in_force(_r(3, 0.8), 0)
    assert hold.peek(_r(0, 0.0), 1 * S).ra == 3 and hold.peek(_r(0, 0.0), 6 * S).ra == 0
    assert hold.peek(_r(0, 0.0), 5 * S).ra == 3  # clear_s after it: in force, as in_force says
    assert len(hold._seen) == 1
    paper = risk.GradeHold(0.0)
    assert paper.in_force(_r(3, 0.8), 0).ra == 3 and paper.in_force(_r(0, 0.0), 1).ra == 0
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="grade_clear_s"):
            risk.GradeHold(bad)


def _naive_held(entries: list[tuple[int, int, float]], raw: risk.Risk, stamp: int,
                clear_ns: int) -> tuple[int, float]:
    """The rule as documented: every assessment of the last clear_s, none left out."""
    window = [e for e in entries if e[0] >= stamp - clear_ns]
    ra = max(r for _, r, _ in window)
    if ra == raw.ra:
        return raw.ra, raw.alpha
    return ra, max([a for _, r, a in window if r == ra] + [raw.alpha])


def test_the_hold_stays_small_when_a_stamp_repeats_and_gives_what_the_rule_says() -> None:
    # a fused stream repeating one stamp (a frozen upstream clock) was an entry per message:
    # 40 000 messages made each decision scan them all (ms each) and the memory grew without end
    hold = risk.GradeHold(5.0)
    for _ in range(10_000):
        hold.in_force(_r(2, 0.5), 3 * S)
        hold.in_force(_r(1, 0.2), 3 * S)
    assert len(hold._seen) <= 2
    # the compact window answers as the whole one would, on a random walk of grades and stamps
    import random

    rnd = random.Random(7)
    hold, entries, stamp = risk.GradeHold(2.0), [], 0
    for _ in range(3000):
        stamp += rnd.choice((0, 0, S // 10, S // 2, 3 * S))
        ra = rnd.randrange(4)
        raw = _r(ra, (0.0, round(rnd.random() / 2, 2), 0.5, 0.8)[ra])
        entries.append((stamp, raw.ra, raw.alpha))
        if rnd.random() < 0.2:
            got = hold.peek(raw, stamp)
            entries.pop()
        else:
            got = hold.in_force(raw, stamp)
        assert (got.ra, got.alpha) == _naive_held([*entries, (stamp, raw.ra, raw.alpha)], raw,
                                                  stamp, hold.clear_ns)
    assert len(hold._seen) < 20
