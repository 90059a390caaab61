"""Confidence rate: eq. (7) deltas, eq. (8) boundaries, Table I grades, Fig. 5 bands."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.fusion import confidence as c


def test_boundaries_eq8() -> None:
    assert c.boundaries(2.0) == (2.0, 4.0, 6.0)
    assert c.boundaries(2.0, k=1.5) == (3.0, 6.0, 9.0)


@pytest.mark.parametrize(("delta", "grade"), [
    (0.0, "good"), (2.999, "good"), (3.0, "normal"), (5.999, "normal"), (6.0, "bad"),
    (8.999, "bad"), (9.0, "worst"), (1e6, "worst")])
def test_grades_table1(delta: float, grade: str) -> None:
    assert c.grade(delta, (3.0, 6.0, 9.0)) == grade


@pytest.mark.parametrize(("delta", "cr"), [
    (0.0, 100.0), (1.5, 97.5), (3.0, 95.0), (4.5, 82.5), (6.0, 70.0), (7.5, 45.0), (9.0, 20.0),
    (50.0, 20.0)])
def test_bands_fig5(delta: float, cr: float) -> None:
    assert c.band_cr(delta, (3.0, 6.0, 9.0)) == pytest.approx(cr)


def test_bands_are_continuous_and_falling() -> None:
    re = (2.0, 4.0, 6.0)
    d = np.linspace(0, 8, 2001)
    crs = np.array([c.band_cr(x, re) for x in d])
    assert np.all(np.diff(crs) <= 1e-12)
    assert np.max(np.abs(np.diff(crs))) < 0.11  # no jumps at the boundaries


def test_custom_bands() -> None:
    b = c.Bands(good_min=90, normal_min=60, worst=10)
    assert c.band_cr(1.0, (1, 2, 3), b) == pytest.approx(90)
    assert c.band_cr(2.0, (1, 2, 3), b) == pytest.approx(60)
    assert c.band_cr(3.0, (1, 2, 3), b) == pytest.approx(10)


def test_confidence_eq7_by_hand() -> None:
    # off the origin (μp at 0 hid a sign slip in ΔS(1) and ΔS(2)): only differences count
    off = np.array([120.0, -45.0])
    mu_p, mu_m, mu_f = off + [0.0, 0.0], off + [3.0, 4.0], off + [1.0, 1.0]
    cov_p, cov_m = np.eye(2) * 4.0, np.eye(2) * 9.0  # sigma 2 and 3
    w = [0.5, 0.25, 0.25]
    cr, comps = c.confidence(mu_p, mu_m, mu_f, cov_p, cov_m, w)
    assert [x.delta_m for x in comps] == pytest.approx([5.0, math.sqrt(2), math.sqrt(13)])
    assert [x.scale_m for x in comps] == pytest.approx([math.sqrt(13), 2.0, 3.0])
    assert [x.grade for x in comps] == ["normal", "good", "normal"]
    expect = [95 - 25 * (5 - math.sqrt(13)) / math.sqrt(13), 100 - 5 * math.sqrt(2) / 2,
              95 - 25 * (math.sqrt(13) - 3) / 3]
    assert [x.cr_pct for x in comps] == pytest.approx(expect)
    assert cr == pytest.approx(sum(wi * e for wi, e in zip(w, expect, strict=True)))


def test_outage_falls_with_predicted_spread_and_never_rises() -> None:
    r = np.eye(2) * 4.0  # last fix sigma 2 m
    crs = [c.outage(np.eye(2) * s**2, r, 90.0)[0] for s in (0.5, 2.5, 4.5, 7.0)]
    assert crs[0] == 90.0  # capped by the last fix's CR
    assert crs[1] < 90.0 and crs[2] < crs[1] and crs[3] == 20.0


def test_zero_scale() -> None:
    assert (c.component(0.0, 0.0).grade, c.component(0.0, 0.0).cr_pct) == ("good", 100.0)
    assert c.component(0.1, 0.0).cr_pct == 20.0
    # a scale under a metre is a scale, not zero: graded by its bands
    assert (c.component(0.1, 0.5).grade, c.component(0.1, 0.5).cr_pct) == ("good", 99.0)


def test_within_is_the_rayleigh_probability_of_the_tolerance() -> None:
    # our rule (docs/fusion.md, "The estimate's spread"): P(|e| <= tol) for e ~ N(0, s² I)
    assert c.within(0.0, 5.0, 20.0) == 100.0
    s = 5.0 / math.sqrt(2.0 * math.log(2.0))  # the tolerance is the median error
    assert c.within(s, 5.0, 20.0) == pytest.approx(50.0)
    assert c.within(1.0, 5.0, 20.0) == pytest.approx(100.0 * (1 - math.exp(-12.5)))
    assert c.within(10.0, 5.0, 20.0) == 20.0  # never below the floor
    assert c.within(math.nan, 5.0, 20.0) == 20.0  # fails closed
    assert c.sigma(np.diag([1.0, 49.0])) == 5.0  # the spread of a covariance: sqrt(trace / 2)
