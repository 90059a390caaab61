"""Kinematic vessel: position, heading, speed, yaw rate with a turn-rate and acceleration limit.

Pure (numbers in, numbers out). Heading is clockwise from true north, so the velocity is
(east, north) = speed * (sin psi, cos psi); yaw rate is positive turning to starboard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class VesselParams:
    max_turn_rate_dps: float = 8.0
    yaw_time_constant_s: float = 1.0
    heading_gain: float = 0.5  # 1/s
    max_accel_mps2: float = 0.15


@dataclass
class VesselState:
    east_m: float
    north_m: float
    heading_rad: float  # clockwise from north, wrapped to [0, 2 pi)
    speed_mps: float
    yaw_rate_radps: float = 0.0
    accel_mps2: float = 0.0  # d(speed)/dt of the last step (what the IMU's x axis feels)


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def step(s: VesselState, p: VesselParams, heading_cmd_rad: float, speed_cmd_mps: float,
         dt: float) -> VesselState:
    """Advance ``s`` by ``dt`` seconds toward a commanded heading and speed."""
    r_max = math.radians(p.max_turn_rate_dps)
    r_cmd = max(-r_max, min(r_max, p.heading_gain * wrap_pi(heading_cmd_rad - s.heading_rad)))
    # first-order yaw-rate response: a smooth rate is what a gyro on a real hull sees
    r = s.yaw_rate_radps + (r_cmd - s.yaw_rate_radps) * min(1.0, dt / p.yaw_time_constant_s)
    r = max(-r_max, min(r_max, r))
    dv = max(-p.max_accel_mps2 * dt, min(p.max_accel_mps2 * dt, speed_cmd_mps - s.speed_mps))
    u = max(0.0, s.speed_mps + dv)
    psi_mid = s.heading_rad + 0.5 * r * dt  # midpoint heading: exact for a constant turn rate
    u_mid = 0.5 * (s.speed_mps + u)
    return VesselState(
        east_m=s.east_m + u_mid * math.sin(psi_mid) * dt,
        north_m=s.north_m + u_mid * math.cos(psi_mid) * dt,
        heading_rad=(s.heading_rad + r * dt) % (2 * math.pi),
        speed_mps=u,
        yaw_rate_radps=r,
        accel_mps2=(u - s.speed_mps) / dt if dt > 0 else 0.0,
    )
