"""Error models of the simulated GPS, IMU and compass. Pure: truth and a random stream in,
a measurement out (as the numbers of the message, without stamp/source).

GPS: position = truth + white noise + a wandering bias (first-order Gauss-Markov, exact
discretisation: b_k+1 = phi b_k + sqrt(1 - phi^2) sigma w, phi = exp(-dt / tau)) + whatever the
active degradation adds (each multipath episode its own coloured process). Reported accuracy
(1-sigma per axis) = sqrt(noise^2 + bias^2), plus any extra error an episode marked ``report``
admits.
IMU: body FRD specific force of the kinematic hull (surge acceleration; centripetal u*r to
starboard; +g on z as the schema states) and yaw rate, plus a per-run constant bias and white
noise per sample.
Compass: true heading + constant bias + white noise (+ disturbance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.sensors.sim.degradation import Effects
from usv.geo import wrap360

G_MPS2 = 9.80665
NO_MULTIPATH_TAU_S = 5.0  # τ of the first multipath process while no episode is active


@dataclass
class GpsParams:
    noise_m: float = 1.5
    bias_m: float = 1.0
    bias_tau_s: float = 120.0
    speed_noise_mps: float = 0.05
    num_sats: int = 10


class GpsModel:
    def __init__(self, p: GpsParams, rng: np.random.Generator) -> None:
        self.p, self.rng = p, rng
        self.bias = rng.standard_normal(2) * p.bias_m  # start in the stationary distribution
        # unit-variance coloured processes, scaled by their multipath episode's σ: the first,
        # drawn at every fix (a run without overlaps draws as it always did), is owned by one
        # active episode; while episodes overlap, each other one has its own
        self.multipath = np.zeros(2)
        self._owner: int | None = None  # index of the episode owning self.multipath
        self._more: dict[int, np.ndarray] = {}  # episode index: its process's state
        self._t: float | None = None
        self._last_en: tuple[float, float] | None = None  # the last fix's position (a freeze)

    def _advance(self, t_s: float, fx: Effects) -> None:
        dt = 0.0 if self._t is None else t_s - self._t
        self._t = t_s
        taus = {i: tau for i, _, tau in fx.multipath}
        if self._owner not in taus:  # its episode ended: the next to start without one takes it
            self._owner = None
        if self._owner is None:
            self._owner = next((i for i in taus if i not in self._more), None)
        if dt > 0:
            self.bias = _gauss_markov(self.bias, dt, self.p.bias_tau_s, self.rng, self.p.bias_m)
            tau = NO_MULTIPATH_TAU_S if self._owner is None else taus[self._owner]
            self.multipath = _gauss_markov(self.multipath, dt, tau, self.rng)
        self._advance_more(dt, taus)

    def _advance_more(self, dt: float, taus: dict[int, float]) -> None:
        """The processes of the active multipath episodes but the owner of the first: each from
        a stationary draw when it starts beside another, then with its own τ, kept as long as
        its episode is active (one process for all, with the last episode's τ, made an 8 s
        multipath white beside a 1 s one). Drawn only while episodes overlap. Each is advanced
        at every fix, as the first is: by ``dt``, the time since the model's previous fix."""
        more = {}
        for i, tau in taus.items():
            if i == self._owner:
                continue
            prev = self._more.get(i)
            if prev is None:
                more[i] = self.rng.standard_normal(2)
            elif dt > 0:
                more[i] = _gauss_markov(prev, dt, tau, self.rng)
            else:  # the same instant again
                more[i] = prev
        self._more = more

    def _multipath_error(self, fx: Effects) -> np.ndarray:
        err = np.zeros(2)
        for i, sigma, _ in fx.multipath:
            err = err + sigma * (self.multipath if i == self._owner else self._more[i])
        return err

    def measure(self, t_s: float, east_m: float, north_m: float, vel_en: tuple[float, float],
                fx: Effects) -> dict | None:
        """Measured east/north, speed/course and reported quality; None during an outage."""
        self._advance(t_s, fx)
        white = self.rng.standard_normal(2) * self.p.noise_m
        vel_noise = self.rng.standard_normal(2) * self.p.speed_noise_mps
        if fx.gps_out:
            return None
        err = white + self.bias + self._multipath_error(fx)
        ve, vn = vel_en[0] + vel_noise[0], vel_en[1] + vel_noise[1]
        sog = math.hypot(ve, vn)
        accuracy = math.sqrt(self.p.noise_m ** 2 + self.p.bias_m ** 2 + fx.reported_extra_m ** 2)
        en = (east_m + err[0] + fx.gps_offset_en_m[0], north_m + err[1] + fx.gps_offset_en_m[1])
        if fx.gps_frozen and self._last_en is not None:
            en = self._last_en  # the noise above is still drawn: the rest of the run is the same
        self._last_en = en
        return {
            "east_m": en[0],
            "north_m": en[1],
            "speed_mps": sog,
            "course_deg": wrap360(math.degrees(math.atan2(ve, vn))) if sog > 0.1 else None,
            "accuracy_m": max(accuracy, 0.01),
            # HDOP as a receiver would derive it from a user range error of about 1.5 m
            "hdop": round(max(accuracy, 0.01) / 1.5, 2),
            "num_sats": self.p.num_sats,
        }


@dataclass
class ImuParams:
    accel_noise: float = 0.05
    accel_bias: float = 0.02
    gyro_noise: float = 0.002
    gyro_bias: float = 0.0005


class ImuModel:
    def __init__(self, p: ImuParams, rng: np.random.Generator) -> None:
        self.p, self.rng = p, rng
        self.accel_bias = rng.standard_normal(3) * p.accel_bias
        self.gyro_bias = rng.standard_normal(3) * p.gyro_bias

    def measure(self, surge_accel: float, speed: float, yaw_rate: float) -> tuple[list, list]:
        f = np.array([surge_accel, speed * yaw_rate, G_MPS2])  # FRD specific force
        w = np.array([0.0, 0.0, yaw_rate])
        a = f + self.accel_bias + self.rng.standard_normal(3) * self.p.accel_noise
        g = w + self.gyro_bias + self.rng.standard_normal(3) * self.p.gyro_noise
        return a.tolist(), g.tolist()


@dataclass
class CompassParams:
    noise_deg: float = 1.0
    bias_deg: float = 0.0


class CompassModel:
    def __init__(self, p: CompassParams, rng: np.random.Generator) -> None:
        self.p, self.rng = p, rng

    def measure(self, heading_deg: float, fx: Effects) -> tuple[float, float]:
        """(heading in [0, 360), reported 1-sigma)."""
        n = self.rng.standard_normal(2)
        h = heading_deg + self.p.bias_deg + n[0] * self.p.noise_deg + fx.compass_offset_deg + \
            n[1] * fx.compass_noise_deg
        return wrap360(h), max(self.p.noise_deg, 0.01)


def _gauss_markov(x: np.ndarray, dt: float, tau_s: float, rng: np.random.Generator,
                  sigma: float = 1.0) -> np.ndarray:
    """A first-order Gauss-Markov process (2 axes) of stationary 1-sigma ``sigma`` advanced by
    dt. sigma scales the draw, not a unit-variance state afterwards (that rounds differently):
    a seed's receiver bias stays bit for bit what it was, and ``* 1.0`` is exact."""
    phi = math.exp(-dt / tau_s)
    return phi * x + math.sqrt(1 - phi * phi) * sigma * rng.standard_normal(2)
