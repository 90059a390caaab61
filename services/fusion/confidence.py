"""The paper's confidence rate (CR) of the fused position, METHOD §2: numbers in, numbers out.

At a GPS update three positions exist, predicted μp = H x⁻, measured μm = z and fused μf = H x,
with covariances Σp, Σm = R, Σf. Their pairwise distances ΔS(1..3) are graded against boundaries
RE(i, j) (Table I) and mapped to CR(i) (Fig. 5); the overall CR is their weighted sum.
The formulas of ΔS, RE and the Fig. 5 bands are our reconstruction (METHOD marks them so); the
band end points 95 % and 20 % are the paper's Table III. No I/O here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

GRADES = ("good", "normal", "bad", "worst")


@dataclass(frozen=True)
class Bands:
    """Fig. 5 reconstruction: CR at the grade boundaries, percent."""

    good_min: float = 95.0  # CR at RE(i,1): min(re_g) of Table III
    normal_min: float = 70.0  # CR at RE(i,2)
    worst: float = 20.0  # flat CR of the worst grade: max(re_f) of Table III


@dataclass(frozen=True)
class Component:
    """One ΔS(i) with every intermediate, as published on usv/nav/cr."""

    delta_m: float
    scale_m: float
    re_m: tuple[float, float, float]
    grade: str
    cr_pct: float

    def as_msg(self) -> dict:
        return {"delta_m": self.delta_m, "scale_m": self.scale_m, "re_m": list(self.re_m),
                "grade": self.grade, "cr_pct": self.cr_pct}


def sigma(cov: np.ndarray) -> float:
    """σ(Σ) = sqrt(trace(Σ)/2) of a 2×2 position covariance, metres."""
    return math.sqrt(max(float(cov[0, 0] + cov[1, 1]), 0.0) / 2.0)


def boundaries(scale: float, k: float = 1.0) -> tuple[float, float, float]:
    # eq. (8): RE(i, j) = j · k · s_i, j = 1, 2, 3
    return (k * scale, 2.0 * k * scale, 3.0 * k * scale)


def grade(delta: float, re: Sequence[float]) -> str:
    # Table I: good < RE1 <= normal < RE2 <= bad < RE3 <= worst
    for name, bound in zip(GRADES, re, strict=False):
        if delta < bound:
            return name
    return "worst"


def band_cr(delta: float, re: Sequence[float], bands: Bands = Bands()) -> float:
    """CR(i) in percent: linear inside the grade's band, falling as ΔS grows (Fig. 5)."""
    re1, re2, re3 = re
    g = grade(delta, re)
    if g == "good":  # Fig. 5: 100 -> good_min over [0, RE1]
        return 100.0 - (100.0 - bands.good_min) * delta / re1
    if g == "normal":  # Fig. 5: good_min -> normal_min over [RE1, RE2]
        return bands.good_min - (bands.good_min - bands.normal_min) * (delta - re1) / (re2 - re1)
    if g == "bad":  # Fig. 5: normal_min -> worst over [RE2, RE3]
        return bands.normal_min - (bands.normal_min - bands.worst) * (delta - re2) / (re3 - re2)
    return bands.worst  # Fig. 5: worst is flat


def component(delta: float, scale: float, k: float = 1.0, bands: Bands = Bands()) -> Component:
    re = boundaries(scale, k)
    if not re[0] > 0:  # a zero scale: exact agreement is good, anything else worst
        g = "good" if delta == 0 else "worst"
        return Component(delta, scale, re, g, 100.0 if g == "good" else bands.worst)
    return Component(delta, scale, re, grade(delta, re), band_cr(delta, re, bands))


def weighted(crs: Sequence[float], weights: Sequence[float]) -> float:
    # overall CR = Σ ω_i CR(i), Σ ω_i = 1 (Fig. 5)
    return float(min(100.0, max(0.0, sum(w * c for w, c in zip(weights, crs, strict=True)))))


def confidence(mu_p: np.ndarray, mu_m: np.ndarray, mu_f: np.ndarray, cov_p: np.ndarray,
               cov_m: np.ndarray, weights: Sequence[float], k: float = 1.0,
               bands: Bands = Bands()) -> tuple[float, list[Component]]:
    """(CR %, [ΔS(1), ΔS(2), ΔS(3)] components) of one fix."""
    sp, sm = sigma(cov_p), sigma(cov_m)
    # eq. (7): ΔS(1) = |μp − μm|, ΔS(2) = |μp − μf|, ΔS(3) = |μm − μf|, with scales s1..s3
    (pe, pn), (me, mn), (fe, fn) = (map(float, mu) for mu in (mu_p, mu_m, mu_f))
    deltas = (math.hypot(pe - me, pn - mn), math.hypot(pe - fe, pn - fn),
              math.hypot(me - fe, mn - fn))
    scales = (math.hypot(sp, sm), sp, sm)
    comps = [component(d, s, k, bands) for d, s in zip(deltas, scales, strict=True)]
    return weighted([c.cr_pct for c in comps], weights), comps


def outage(cov_p: np.ndarray, cov_ref: np.ndarray, cr_last: float, k: float = 1.0,
           bands: Bands = Bands()) -> tuple[float, Component]:
    """CR between fixes (our rule): the predicted spread σ(Σp) stands for ΔS(1) — the distance a
    fix is expected to disagree with the prediction — graded against RE(1, j) whose scale is
    σ(cov_ref) (the last fix's fused covariance by default, or its R: ``outage_reference``);
    CR = min(last fix's CR, that band's CR), so it only falls until a fix returns."""
    c = component(sigma(cov_p), sigma(cov_ref), k, bands)
    return min(cr_last, c.cr_pct), c


def within(s: float, tolerance_m: float, floor: float) -> float:
    """CR cap from the estimate's own spread (our rule): the probability, in percent, that a
    horizontal error distributed N(0, s² I) is within tolerance_m (the Rayleigh CDF,
    1 − exp(−tol² / 2s²)), not below floor; a spread that is not a number gets the floor. ΔS
    measure consistency, not precision: a fix whose receiver reports 10 m agrees with its
    prediction as well as one that reports 1 m."""
    if s == 0:
        return 100.0
    if not s > 0:
        return floor
    return max(floor, 100.0 * -math.expm1(-tolerance_m * tolerance_m / (2.0 * s * s)))
