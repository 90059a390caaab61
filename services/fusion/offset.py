"""How far the estimate sits from where its fixes have been (ours, docs/fusion.md, *The
estimate's offset*). Pure: numbers in, numbers out.

Carried back along the fixes' own velocities (speed and course over ground: Doppler), each fix of
an unbroken run says where the run began: u = fix − the Doppler displacement since the run's
first fix. Their mean over the run (each new fix weighted by its interval over the run's age,
the plain mean at a steady rate; an exponential mean with time constant window_s once the run is
that old) is the fixes' level; the level carried forward to the newest fix, less the
estimate there, is the estimate's offset. It is what the filter's position took from the last
seconds' fixes (multipath, a jump it followed) or from its own dead reckoning (after an outage,
a compass off) beyond what the fixes agreed on over the window. An error the window's fixes
share (the receiver's slowly wandering bias) is in the level too, so it does not show, but for
its wander over the window: the offset is a lower bound of the estimate's error, not the error.

A run breaks, and a new level starts, after a gap (the outage threshold) or at a step: u moving
from one fix to the next beyond step_sigma of the two fixes' accuracies (a jump; a receiver
frozen while the vessel moves fast enough to cover that in one fix period; slower, the offset
grows instead): which of the two levels is right, nothing here says, and a level across a jump would
stand for neither.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from services.fusion import scatter


class Level(NamedTuple):
    """The fixes' level of the current run, as of its newest fix."""

    t_ns: int
    v_east: float  # the newest fix's velocity, m/s
    v_north: float
    d_east: float  # Doppler displacement from the run's first fix to the newest (trapezoid), m
    d_north: float
    u_east: float  # the newest fix less that displacement, m
    u_north: float
    var: float  # the newest fix's reported variance per axis, m²
    mean_east: float  # the level: the mean of u over the run (exponential once window_s old), m
    mean_north: float
    age_s: float  # from the run's first fix to the newest


def start(t_ns: int, east: float, north: float, var: float, vel: tuple[float, float]) -> Level:
    return Level(t_ns, vel[0], vel[1], 0.0, 0.0, east, north, var, east, north, 0.0)


def extend(level: Level | None, t_ns: int, east: float, north: float, var: float,
           vel: tuple[float, float], max_gap_ns: float, window_s: float,
           step_sigma: float) -> Level:
    """The level with this fix (one with a velocity) in it; a new run after a gap beyond
    max_gap_ns, or when u steps from the fix before beyond step_sigma (Mahalanobis distance
    against the two fixes' variances summed; 0: no step breaks a run). Fixes without a velocity
    are left out by the caller, not a break."""
    if level is None or not 0 < t_ns - level.t_ns <= max_gap_ns:
        return start(t_ns, east, north, var, vel)
    dt = (t_ns - level.t_ns) * 1e-9
    d_east = level.d_east + 0.5 * (level.v_east + vel[0]) * dt
    d_north = level.d_north + 0.5 * (level.v_north + vel[1]) * dt
    u_east, u_north = east - d_east, north - d_north
    de, dn = u_east - level.u_east, u_north - level.u_north
    step2 = de * de + dn * dn  # not **: a float's ** raises OverflowError where * gives inf
    # a step that is no number (velocities near the float range: max_speed_mps set huge) breaks
    # the run too, so the level and the offset stay finite
    if not math.isfinite(step2) or (
            step_sigma > 0 and step2 > step_sigma * step_sigma * (var + level.var)):
        return start(t_ns, east, north, var, vel)
    age = level.age_s + dt
    # the run's plain mean while it is young, an exponential mean over window_s after
    a = max(dt / (age + dt), -math.expm1(-dt / window_s))
    return Level(t_ns, vel[0], vel[1], d_east, d_north, u_east, u_north, var,
                 level.mean_east + a * (u_east - level.mean_east),
                 level.mean_north + a * (u_north - level.mean_north), age)


def offset(level: Level, east: float, north: float) -> float:
    """Distance of the estimate (east, north) at the level's newest fix from the level carried
    there, metres."""
    return math.hypot(east - level.d_east - level.mean_east,
                      north - level.d_north - level.mean_north)


def cap(offset_m: float | None, tolerance_m: float, pct_per_tolerance: float,
        floor: float) -> float | None:
    """The CR's cap: 100 less pct_per_tolerance for each tolerance_m of offset, not below floor
    (the worst band's CR), as the scatter's cap is per unit of its ratio. None: off, or no
    offset."""
    if offset_m is None or not tolerance_m > 0:
        return None
    return scatter.cap(offset_m / tolerance_m, 0.0, pct_per_tolerance, floor)
