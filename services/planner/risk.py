"""Risk assessment of the vessel's situation (METHOD §3, paper eq. 12, 13 and Table II).

Pure: numbers in, numbers out. ``assess`` turns the confidence rate of the fused data and the
vessel's distance to the nearest obstacle into the weights w(CR), w(Obs), the risk grade RA 0–III
and the constraint safety factor alpha of the constrained map.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Collection
from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class RiskParams:
    a_pct: float = 75.0  # tolerant value A of the CR, percent (Table III)
    to_obs: float = 0.5  # threshold To_Obs on w(Obs) (Table III: 50%)
    to_cr: float = 0.5  # threshold To_CR on w(CR) (Table III: 50%)
    alpha_small: float = 0.5  # alpha of grade II (Table III)
    alpha_large: float = 0.8  # alpha of grade III (Table III)

    def __post_init__(self) -> None:
        if not self.a_pct > 0:
            raise ValueError("A must be positive")
        # alpha is a fraction of d_ref (eq. 14): 1 already slows all water (plan_request's bound)
        if not (0 <= self.alpha_small <= 1 and 0 <= self.alpha_large <= 1):
            raise ValueError("alpha_small and alpha_large must be in [0, 1]")


@dataclass(frozen=True)
class Risk:
    cr_pct: float
    a_pct: float
    w_cr: float
    min_dobs_cells: float
    d_safe_cells: float
    w_obs: float
    ra: int
    alpha: float
    near_goal: bool
    ra_assessed: int | None = None  # Table II's grade of these numbers, if ra is a held one

    def as_msg(self) -> dict:
        """The ``risk`` object of plan_path / the body of risk_assessment."""
        m = asdict(self)
        m["ra_assessed"] = self.ra if self.ra_assessed is None else self.ra_assessed
        return m


def w_obs(d_safe: float, min_dobs: float) -> float:
    return (d_safe - min_dobs) / d_safe  # eq. (12)


def w_cr(a_pct: float, cr_pct: float) -> float:
    return (a_pct - cr_pct) / a_pct  # eq. (13)


def grade(wcr: float, wobs: float, min_dobs: float, d_safe: float, p: RiskParams) -> int:
    """Risk grade RA (Table II): 0 no collision risk; I both weights below their thresholds;
    III both above; II otherwise."""
    if min_dobs >= d_safe:
        return 0
    below_cr, below_obs = wcr < p.to_cr, wobs < p.to_obs
    if below_cr and below_obs:
        return 1
    if not below_cr and not below_obs:
        return 3
    return 2


def alpha_for(ra: int, wcr: float, wobs: float, p: RiskParams) -> float:
    """Constraint safety factor alpha of grade ``ra`` (Table II)."""
    if ra == 0:
        return 0.0
    if ra == 1:
        return max(wcr, wobs) / 2.0  # Table II, grade I
    return p.alpha_small if ra == 2 else p.alpha_large


def d_safe_in_force(dist_to_goal_cells: float, d_safe_far: float, d_safe_near: float,
                    near_goal_radius_cells: float) -> tuple[float, bool]:
    """(d_safe, near_goal): the near value within ``near_goal_radius_cells`` of the goal
    (paper Table III: 40 px far from the goal, 10 px near it; the radius is ours)."""
    near = dist_to_goal_cells <= near_goal_radius_cells
    return (d_safe_near if near else d_safe_far), near


def assess(cr_pct: float, min_dobs_cells: float, d_safe_cells: float, p: RiskParams,
           near_goal: bool = False) -> Risk:
    if not (math.isfinite(cr_pct) and math.isfinite(min_dobs_cells)) or d_safe_cells <= 0:
        raise ValueError("CR and min_dObs must be finite and d_safe positive")
    wcr = w_cr(p.a_pct, cr_pct)
    wobs = w_obs(d_safe_cells, min_dobs_cells)
    ra = grade(wcr, wobs, min_dobs_cells, d_safe_cells, p)
    return Risk(float(cr_pct), p.a_pct, wcr, float(min_dobs_cells), float(d_safe_cells), wobs,
                ra, alpha_for(ra, wcr, wobs, p), near_goal)


class GradeHold:
    """The risk in force (ours; the paper's grade is instantaneous): each grade assessed stays
    in force until ``clear_s`` of sensor time after it was last assessed, so a higher grade
    takes effect at once and a lower one only when nothing higher has been assessed for
    ``clear_s``, and a vessel running along d_safe does not flap 0 <-> I (an alert and a replan
    each) at every fix. A held grade keeps the largest alpha assessed with it in that time (and
    at least the current one); the weights and distances are the current ones, ``ra_assessed``
    the grade they give. Stamps must not go backwards (the service rejects those first)."""

    def __init__(self, clear_s: float) -> None:
        if not (math.isfinite(clear_s) and clear_s >= 0):
            raise ValueError(f"grade_clear_s must be a number >= 0, got {clear_s!r}")
        self.clear_ns = round(clear_s * 1e9)
        self._seen: deque[tuple[int, int, float]] = deque()  # (stamp, RA, alpha) assessed

    def in_force(self, raw: Risk, stamp_ns: int) -> Risk:
        """The risk in force at this assessment (``raw``, at ``stamp_ns``), which is kept.

        Only what can still decide a grade is kept: an assessment whose (RA, alpha) is at most
        a later one's (stamps never go back, so the later one stays in the window at least as
        long), or at most an earlier one's at the same stamp, never changes ``_held``. So the
        window holds strictly decreasing (RA, alpha) at increasing stamps: a few entries, not
        one per fused message (a stream repeating one stamp grew it without end, each message
        a scan of it all)."""
        seen = self._seen
        key = (raw.ra, raw.alpha)
        while seen and (seen[-1][1], seen[-1][2]) <= key:
            seen.pop()
        if not (seen and seen[-1][0] == stamp_ns):
            seen.append((stamp_ns, raw.ra, raw.alpha))
        while seen[0][0] < stamp_ns - self.clear_ns:
            seen.popleft()
        return self._held(raw, seen)

    def peek(self, raw: Risk, stamp_ns: int) -> Risk:
        """The same, for an assessment that is not kept (an on-demand query)."""
        recent = [e for e in self._seen if e[0] >= stamp_ns - self.clear_ns]
        return self._held(raw, [*recent, (stamp_ns, raw.ra, raw.alpha)])

    @staticmethod
    def _held(raw: Risk, seen: Collection[tuple[int, int, float]]) -> Risk:
        ra = max(r for _, r, _ in seen)
        if ra == raw.ra:
            return raw
        alpha = max([a for _, r, a in seen if r == ra] + [raw.alpha])
        return replace(raw, ra=ra, alpha=alpha, ra_assessed=raw.ra)
