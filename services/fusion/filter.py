"""The position/velocity Kalman filter of METHOD §1 around filterpy's KalmanFilter.

State x = [east, north, v_east, v_north] (metres, m/s, about the chart datum), control
u = [a_east, a_north] (IMU specific force rotated with the heading), GPS position measurement.
Q is white acceleration noise through B: Q = σa² B Bᵀ (σa from settings; with u = 0 this is the
constant-velocity model), plus an optional spectral density Qs times the step, Q += dt · Qs
(robot_localization's process_noise_covariance convention), so any Q can be configured. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from filterpy.kalman import KalmanFilter

# METHOD §1: H = [[1,0,0,0],[0,1,0,0]]
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_I4 = np.eye(4)


def transition(dt: float) -> np.ndarray:
    # METHOD §1: F = [[1,0,dt,0],[0,1,0,dt],[0,0,1,0],[0,0,0,1]]
    return np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 1.0]])


def control(dt: float) -> np.ndarray:
    # METHOD §1: B = [[dt²/2,0],[0,dt²/2],[dt,0],[0,dt]]
    h = dt * dt / 2.0
    return np.array([[h, 0.0], [0.0, h], [dt, 0.0], [0.0, dt]])


QDensity = tuple[float, ...]  # Qs row-major, 16 numbers (hashable, for the cache)


def process_noise(dt: float, accel_sigma: float, q_per_s: QDensity | None = None) -> np.ndarray:
    """Q = σa² B Bᵀ (a white acceleration error held over the step) + dt · Qs."""
    b = control(dt)
    q = accel_sigma * accel_sigma * (b @ b.T)
    if q_per_s is not None:
        q = q + dt * np.array(q_per_s).reshape(4, 4)
    return q


def mahalanobis2(d: np.ndarray, c: np.ndarray, singular: float = math.nan) -> float:
    """dᵀ c⁻¹ d for a 2×2 ``c``, in closed form (np.linalg.solve cost a tenth of a GPS fix's
    handling); ``singular`` when det(c) is not positive (or not a number: also an overflow
    beyond ~1e154), so a gate given a c that is no covariance refuses the fix."""
    x, y = float(d[0]), float(d[1])
    a, b, b2, e = float(c[0, 0]), float(c[0, 1]), float(c[1, 0]), float(c[1, 1])
    det = a * e - b * b2
    if not det > 0.0:
        return singular
    return (e * x * x - (b + b2) * x * y + a * y * y) / det


def inv2(c: np.ndarray) -> np.ndarray:
    """c⁻¹ of a 2×2 matrix in closed form: filterpy's ``inv`` hook for the update's S, where
    np.linalg.inv cost five times as much; a singular c gives NaN (the update is only run on
    an S the gate found positive definite)."""
    a, b, b2, e = c.ravel().tolist()
    det = a * e - b * b2
    if det == 0.0:
        return np.full((2, 2), math.nan)
    return np.array([[e / det, -b / det], [-b2 / det, a / det]])


@lru_cache(maxsize=256)
def _models(dt_ns: int, accel_sigma: float,
            q_per_s: QDensity | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """F, B, Q for a step of dt_ns; cached, since sensor periods repeat. Never mutated."""
    dt = dt_ns * 1e-9
    out = transition(dt), control(dt), process_noise(dt, accel_sigma, q_per_s)
    for a in out:
        a.flags.writeable = False
    return out


@dataclass(frozen=True)
class FixResult:
    """The three positions of METHOD §2 and the gate's verdict for one GPS fix."""

    mu_p: np.ndarray  # predicted position H x⁻
    cov_p: np.ndarray  # H P⁻ Hᵀ
    mu_m: np.ndarray  # measured z
    cov_m: np.ndarray  # R
    mu_f: np.ndarray  # fused H x (for a rejected fix: what it would have been)
    cov_f: np.ndarray  # H P Hᵀ (idem)
    mahalanobis: float  # sqrt(yᵀ S⁻¹ y), sigmas
    accepted: bool
    finite: bool = True  # False: the update would have left x or P non-finite (skipped)


class PositionFilter:
    """filterpy KalmanFilter with METHOD §1's models; the caller supplies dt and u."""

    def __init__(self) -> None:
        self.kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
        self.kf.H = H.copy()
        self.kf.inv = inv2  # filterpy's documented hook (its default: np.linalg.inv)
        self.initialized = False
        self._u = np.zeros((2, 1))  # predict's control, refilled per step (filterpy keeps no u)

    def init(self, z: np.ndarray, r: np.ndarray, vel: np.ndarray, vel_std: float) -> None:
        """Start at fix ``z`` (covariance ``r``) with velocity ``vel`` (± vel_std)."""
        self.kf.x = np.array([[z[0]], [z[1]], [vel[0]], [vel[1]]], dtype=float)
        p = np.zeros((4, 4))
        p[:2, :2] = r
        p[2, 2] = p[3, 3] = vel_std * vel_std
        self.kf.P = p
        self.initialized = True

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def P(self) -> np.ndarray:  # noqa: N802 - the filter's own name
        return self.kf.P

    def finite(self) -> bool:
        # on 20 numbers, a Python pass is a third of np.isfinite's cost (checked per output)
        return all(map(math.isfinite, self.kf.x.ravel().tolist())) and all(
            map(math.isfinite, self.kf.P.ravel().tolist()))

    def predict(self, dt_ns: int, u: tuple[float, float] | None, accel_sigma: float,
                q_per_s: QDensity | None = None) -> None:
        """x⁻ = F x + B u, P⁻ = F P Fᵀ + Q (METHOD §1); u None: constant velocity. Unchecked
        (the hot path): the engine checks ``finite()`` where the state is used."""
        if dt_ns <= 0:
            return
        f, b, q = _models(dt_ns, accel_sigma, q_per_s)
        if u is None:
            self.kf.predict(F=f, Q=q)
        else:
            self._u[0, 0], self._u[1, 0] = u
            self.kf.predict(u=self._u, B=b, F=f, Q=q)

    def fix(self, z: np.ndarray, r: np.ndarray, gate_sigma: float) -> FixResult:
        """Gate and (if accepted) fuse position fix ``z`` with covariance ``r``."""
        x, p = self.kf.x, self.kf.P
        mu_p = x[:2, 0].copy()
        cov_p = p[:2, :2].copy()
        y = z - mu_p
        s = cov_p + r
        d2 = mahalanobis2(y, s)  # singular S: NaN, no distance
        d = math.nan if math.isnan(d2) else math.sqrt(max(d2, 0.0))  # Mahalanobis
        # NaN > gate is False: a distance that is not a number must not pass the gate
        accepted = math.isfinite(d) and not (gate_sigma > 0 and d > gate_sigma)
        finite = True
        if accepted:
            prior = self.snapshot()
            # METHOD §1: K = P⁻Hᵀ(HP⁻Hᵀ+R)⁻¹, x = x⁻ + K(z − Hx⁻); P in filterpy's Joseph form
            with np.errstate(all="ignore"):
                self.kf.update(z, R=r)
            mu_f, cov_f = self.kf.x[:2, 0].copy(), self.kf.P[:2, :2].copy()
            if not self.finite():
                self.restore(prior)
                accepted = finite = False
        else:  # what the update would have given, for the CR; the filter is not touched
            with np.errstate(all="ignore"):
                k = p[:, :2] @ inv2(s)  # singular s: NaN, as the gate's distance
                mu_f = (x[:, 0] + k @ y)[:2]
                cov_f = ((_I4 - k @ H) @ p)[:2, :2]
        return FixResult(mu_p, cov_p, z.copy(), r.copy(), mu_f, cov_f, d, accepted, finite)

    def reset_position(self, z: np.ndarray, r: np.ndarray, vel: np.ndarray | None = None,
                       vel_std: float = 0.0) -> None:
        """Re-anchor the position on a fix (gate reset), position/velocity correlations dropped;
        the velocity and its covariance are kept, or with ``vel`` restarted as in ``init``."""
        self.kf.x[0, 0], self.kf.x[1, 0] = z[0], z[1]
        p = self.kf.P
        p[:2, :] = 0.0
        p[:, :2] = 0.0
        p[:2, :2] = r
        if vel is not None:
            self.kf.x[2, 0], self.kf.x[3, 0] = vel[0], vel[1]
            p[2:, 2:] = np.eye(2) * (vel_std * vel_std)

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, bool]:
        return self.kf.x.copy(), self.kf.P.copy(), self.initialized

    def restore(self, snap: tuple[np.ndarray, np.ndarray, bool]) -> None:
        self.kf.x, self.kf.P, self.initialized = snap[0].copy(), snap[1].copy(), snap[2]
