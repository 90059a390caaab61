"""How far the fixes scatter beyond their reported accuracy (ours, docs/fusion.md, *The fixes'
scatter*). Pure: numbers in, numbers out.

Over a lag of a few seconds, a fix minus the fix the lag before it minus the distance the fixes'
own velocities (speed and course over ground: Doppler) say the vessel moved in between is what
the position moved that the vessel did not: receiver noise and multipath. The filter's state is
not used, so its own errors do not enter; an error the two fixes share (the receiver's slowly
wandering bias) cancels. Its mean square over a window, divided by what the fixes' reported
accuracies allow for it (each fix's 1-sigma per axis, both axes: 2 (σ_k² + σ_j²), plus the
velocities' own error over the lag), is the squared ratio of the scatter to the claim.
Multipath that moves the fixes over seconds adds to it; most receivers do not report it in
their accuracy.
"""

from __future__ import annotations

import math
from typing import NamedTuple

# A lag pairs a fix with the newest fix at least this fraction of the lag before it (stamps jitter).
LAG_TOLERANCE = 0.9
# One lag counts at most this many times its claim, so a jump's single step (which the gate and
# the hold judge) does not fill a window on its own.
CLIP = 4.0
# Fewer lags than this in the window: no ratio (too little to say anything).
MIN_LAGS = 3


class ChainFix(NamedTuple):
    """A fix of an unbroken run (no gap between fixes with a velocity)."""

    t_ns: int
    east: float
    north: float
    var: float  # reported variance per axis, m²
    v_east: float
    v_north: float
    d_east: float  # Doppler displacement since the run's first fix (trapezoid), m
    d_north: float


class Lag(NamedTuple):
    t_ns: int
    d2: float  # squared unexplained displacement, clipped at CLIP x claim, m²
    claim: float  # what the two fixes' accuracies allow for it, m²


def extend(chain: tuple[ChainFix, ...], t_ns: int, east: float, north: float, var: float,
           vel: tuple[float, float], max_gap_ns: int) -> tuple[ChainFix, ...]:
    """The run with this fix (one with a velocity) added; more than max_gap_ns after the run's
    last fix, a new run. Fixes without a velocity are left out by the caller, not a break: a
    receiver may give its velocity at a lower rate than its position."""
    last = chain[-1] if chain else None
    if last is None or not 0 < t_ns - last.t_ns <= max_gap_ns:
        return (ChainFix(t_ns, east, north, var, vel[0], vel[1], 0.0, 0.0),)
    dt = (t_ns - last.t_ns) * 1e-9
    fix = ChainFix(t_ns, east, north, var, vel[0], vel[1],
                   last.d_east + 0.5 * (last.v_east + vel[0]) * dt,
                   last.d_north + 0.5 * (last.v_north + vel[1]) * dt)
    return chain + (fix,)


def lag(chain: tuple[ChainFix, ...], lag_ns: int, speed_std: float = 0.0
        ) -> tuple[tuple[ChainFix, ...], Lag | None]:
    """The newest fix's lag (None while the run is shorter than the lag), and the run trimmed to
    what later fixes can still pair with. speed_std: 1-sigma per axis of the fixes' velocity,
    taken as one error over the whole lag (receivers smooth their velocity over seconds, so its
    errors do not average out fix to fix): (σv T)² per axis added to the claim, whatever the
    fix rate."""
    if not chain:
        return chain, None
    k = chain[-1]
    j = None
    for i in range(len(chain) - 2, -1, -1):
        if k.t_ns - chain[i].t_ns >= LAG_TOLERANCE * lag_ns:
            j = i
            break
    if j is None:
        return chain, None
    a = chain[j]
    de = k.east - a.east - (k.d_east - a.d_east)
    dn = k.north - a.north - (k.d_north - a.d_north)
    span = speed_std * (k.t_ns - a.t_ns) * 1e-9
    claim = 2.0 * (k.var + a.var + span * span)
    return chain[j:], Lag(k.t_ns, float(min(de * de + dn * dn, CLIP * claim)), claim)


def window_ns(base_ns: int, period_ns: float | None) -> int:
    """The window in force: base_ns (cr_scatter_window_s), or MIN_LAGS fix periods if longer.
    A lag is made at each fix whose run reaches LAG_TOLERANCE x the lag back (its partner the
    newest fix that far back, the fix before it at a period of that or more), stamped with the
    fix: the lags are one period apart whatever the lag, MIN_LAGS of them span MIN_LAGS - 1
    periods, and a window of MIN_LAGS periods holds them with a period's margin for jitter.
    period_ns None (not known): base_ns. Below base_ns (1 Hz: 3 s against 10 s), base_ns as it
    is."""
    if period_ns is None or not MIN_LAGS * period_ns > base_ns:
        return base_ns
    return int(MIN_LAGS * period_ns)


def ratio(lags: tuple[Lag, ...]) -> float | None:
    """sqrt(Σ d² / Σ claim) over the window's lags: 1 = the fixes scatter as their accuracy
    claims (with a slow bias in that accuracy, less: it cancels over the lag)."""
    if len(lags) < MIN_LAGS:
        return None
    claim = sum(g.claim for g in lags)
    return math.sqrt(sum(g.d2 for g in lags) / claim) if claim > 0 else None


def cap(r: float | None, free: float, pct_per_unit: float, floor: float) -> float | None:
    """The CR's cap: 100 less pct_per_unit for each unit of the ratio above free, not below
    floor (the worst band's CR)."""
    if r is None or pct_per_unit <= 0:
        return None
    return max(floor, 100.0 - pct_per_unit * max(r - free, 0.0))
