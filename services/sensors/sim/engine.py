"""The simulated vessel and its sensors, advanced one IMU period at a time. Pure: no Zenoh, no
clock. The live service (services/sensors/sim/driver.py) and the offline generator
(services/sensors/sim/offline.py) both run exactly this; only pacing and transport differ.

Produces messages for usv/sensors/gps, usv/sensors/imu, usv/sensors/compass and usv/sim/truth,
stamped with simulation time (stamp_ns from 0).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from schemas.registry import COMPASS, GPS, IMU, TRUTH, Topic
from services.sensors.settings import SensorsSettings
from services.sensors.sim import scenario
from services.sensors.sim.degradation import Effects, effects
from services.sensors.sim.guidance import Guidance, GuidanceParams
from services.sensors.sim.sensor_models import (
    CompassModel,
    CompassParams,
    GpsModel,
    GpsParams,
    ImuModel,
    ImuParams,
)
from services.sensors.sim.vessel import VesselParams, VesselState, step
from usv.chart import Chart

log = logging.getLogger(__name__)


def _period_ns(hz: float, what: str) -> int:
    if not hz > 0:
        raise ValueError(f"{what} must be positive")
    return int(round(1e9 / hz))


def end_ns(duration_s: float) -> int:
    """Sim time of the last step of a run of ``duration_s``, live and offline alike: rounded
    like the periods above (int() made 4.1 s 4.099999999 s and lost the step at 4.10 s)."""
    return int(round(duration_s * 1e9))


class Simulation:
    def __init__(self, s: SensorsSettings, chart: Chart | None = None) -> None:
        self.s = s
        self.chart = chart or scenario.load_chart(s)
        self.geo = self.chart.geo
        self.episodes = scenario.episodes(s)
        if s.no_plan not in ("hold", "loiter"):
            raise ValueError(f"no_plan must be hold or loiter, got {s.no_plan!r}")
        cx, cy = scenario.start_cell(s, self.chart)
        e0, n0 = self.geo.cell_to_en(cx, cy)
        # the start state of Table III: heading start_heading_deg, under way at speed_mps
        u0 = s.speed_mps if s.start_speed_mps is None else s.start_speed_mps
        if not (math.isfinite(u0) and u0 >= 0):
            raise ValueError(f"start_speed_mps must be >= 0, got {u0!r}")
        self.vessel = VesselState(e0, n0, math.radians(s.start_heading_deg) % (2 * math.pi), u0)
        self.vp = VesselParams(s.max_turn_rate_dps, s.yaw_time_constant_s, s.heading_gain,
                               s.max_accel_mps2)
        self.guidance = Guidance(GuidanceParams(s.speed_mps, s.lookahead_m, s.goal_radius_m,
                                                s.max_accel_mps2, s.no_plan, s.loiter_radius_m),
                                 home=(e0, n0))
        # one independent stream per sensor: changing one model leaves the others' noise alone
        seeds = np.random.SeedSequence(s.seed).spawn(3)
        self.gps = GpsModel(GpsParams(s.gps_noise_m, s.gps_bias_m, s.gps_bias_tau_s,
                                      s.gps_speed_noise_mps, s.gps_num_sats),
                            np.random.default_rng(seeds[0]))
        self.imu = ImuModel(ImuParams(s.accel_noise_mps2, s.accel_bias_mps2, s.gyro_noise_radps,
                                      s.gyro_bias_radps), np.random.default_rng(seeds[1]))
        self.compass = CompassModel(CompassParams(s.compass_noise_deg, s.compass_bias_deg),
                                    np.random.default_rng(seeds[2]))
        self.step_ns = _period_ns(s.imu_hz, "imu_hz")
        self._period = {GPS.name: _period_ns(s.gps_hz, "gps_hz"),
                        COMPASS.name: _period_ns(s.compass_hz, "compass_hz"),
                        TRUTH.name: _period_ns(s.truth_hz, "truth_hz")}
        self._due = dict.fromkeys(self._period, 0)
        self.t_ns = 0
        self.fx = Effects()
        self.plans = 0
        self.aground = 0  # steps with the true position on a land cell (the vessel is kinematic)

    # --- inputs ------------------------------------------------------------------------------
    def set_path(self, en_m: Sequence[Sequence[float]]) -> None:
        """Follow a new path (east/north metres about the chart datum), e.g. a PATH's en_m."""
        self.guidance.set_path(en_m, (self.vessel.east_m, self.vessel.north_m))
        self.plans += 1

    # --- state -------------------------------------------------------------------------------
    @property
    def state(self) -> str:
        return self.guidance.state

    @property
    def cell_xy(self) -> tuple[float, float]:
        return self.geo.en_to_cell(self.vessel.east_m, self.vessel.north_m)

    def land_distance_m(self) -> float:
        return self.chart.distance_at(*self.cell_xy) * self.geo.cell_m

    def details(self) -> dict:
        g = self.guidance.goal
        v = self.vessel
        return {"sim_time_s": self.t_ns / 1e9, "vessel_state": self.state, "plans": self.plans,
                "goal_distance_m": None if g is None else math.dist(g, (v.east_m, v.north_m)),
                "land_distance_m": self.land_distance_m(), "degraded_by": list(self.fx.active),
                "aground": self.aground}

    # --- one step ----------------------------------------------------------------------------
    def step(self) -> list[tuple[Topic, dict]]:
        """Messages due at the current sim time, then advance the vessel one IMU period."""
        t_ns, v = self.t_ns, self.vessel
        t_s = t_ns / 1e9
        cell = self.cell_xy  # once per step: it is most of the step's chart cost
        land_cells = self.chart.distance_at(*cell)  # 0 on land (and off the chart)
        self.fx = effects(self.episodes, t_s, cell, land_cells * self.geo.cell_m)
        if land_cells == 0.0 and self.geo.contains_cell(*cell):
            self._aground(t_s, cell)
        out: list[tuple[Topic, dict]] = []
        heading_deg = math.degrees(v.heading_rad) % 360.0
        if t_ns >= self._due[TRUTH.name]:
            self._due[TRUTH.name] += self._period[TRUTH.name]
            out.append((TRUTH, self._truth(t_ns, heading_deg)))
        if t_ns >= self._due[GPS.name]:
            self._due[GPS.name] += self._period[GPS.name]
            fix = self._gps(t_ns)
            if fix is not None:
                out.append((GPS, fix))
        if t_ns >= self._due[COMPASS.name]:
            self._due[COMPASS.name] += self._period[COMPASS.name]
            h, acc = self.compass.measure(heading_deg, self.fx)
            out.append((COMPASS, {"stamp_ns": t_ns, "source": "sim.compass", "heading_deg": h,
                                  "reference": "true", "variation_deg": None,
                                  "accuracy_deg": acc}))
        accel, gyro = self.imu.measure(v.accel_mps2, v.speed_mps, v.yaw_rate_radps)
        out.append((IMU, {"stamp_ns": t_ns, "source": "sim.imu", "accel_mps2": accel,
                          "gyro_radps": gyro}))
        cmd = self.guidance.command((v.east_m, v.north_m), v.heading_rad, v.speed_mps)
        self.vessel = step(v, self.vp, cmd.heading_rad, cmd.speed_mps, self.step_ns / 1e9)
        self.t_ns += self.step_ns
        return out

    def _aground(self, t_s: float, cell: tuple[float, float]) -> None:
        """Count a step on land: nothing stops the kinematic vessel there, so a path or start
        across land would otherwise go unnoticed. Off the chart is not counted."""
        self.aground += 1
        if self.aground == 1:
            log.warning("vessel aground at t=%.2f s: true position on land cell (%d, %d)", t_s,
                        *map(math.floor, cell))

    def _truth(self, t_ns: int, heading_deg: float) -> dict:
        v = self.vessel
        lat, lon = self.geo.en_to_latlon(v.east_m, v.north_m)
        return {"stamp_ns": t_ns, "source": "sim", "lat_deg": lat, "lon_deg": lon,
                "east_m": v.east_m, "north_m": v.north_m,
                "heading_deg": heading_deg if heading_deg < 360.0 else 0.0,
                "speed_mps": v.speed_mps, "yaw_rate_dps": math.degrees(v.yaw_rate_radps),
                "state": self.state}

    def _gps(self, t_ns: int) -> dict | None:
        v = self.vessel
        vel = (v.speed_mps * math.sin(v.heading_rad), v.speed_mps * math.cos(v.heading_rad))
        m = self.gps.measure(t_ns / 1e9, v.east_m, v.north_m, vel, self.fx)
        if m is None:
            return None
        lat, lon = self.geo.en_to_latlon(m["east_m"], m["north_m"])
        return {"stamp_ns": t_ns, "source": "sim.gps", "lat_deg": lat, "lon_deg": lon,
                "alt_m": 0.0, "fix_quality": 8, "num_sats": m["num_sats"], "hdop": m["hdop"],
                "accuracy_m": m["accuracy_m"], "speed_mps": m["speed_mps"],
                "course_deg": m["course_deg"]}
