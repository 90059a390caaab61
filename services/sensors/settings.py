"""Settings of the sensors service; each field's comment is its documentation.

Times are simulation/sensor seconds unless a name says wall. Distances metres, angles degrees.
Degradation episodes are TOML array-of-tables (``[[sensors.degradation]]``) or come from a
``scenario`` file; their format is in docs/sensors.md and services/sensors/sim/degradation.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from usv.settings import require, require_in

MIN_RATE_HZ = 1e-3  # the simulated sensors' slowest rate: one sample per 1,000 s


@dataclass
class SensorsSettings:
    # --- which driver ------------------------------------------------------------------------
    # "sim" (simulated vessel), "nmea", "gpsd", an entry point name of the group
    # "usv.sensors.drivers", or "package.module:Class" for a user driver (docs/sensors.md).
    driver: str = "sim"
    # Free-form options for a user driver (TOML table [sensors.driver_options]; file only).
    driver_options: dict[str, Any] = field(default_factory=dict)
    # This process's name when a boat runs several sensors services, one per device (a GPS and
    # a compass on two serial ports): its health and liveliness are then sensors-<instance>.
    # Letters, digits, "_" and "-"; empty: "sensors".
    instance: str = ""

    # --- simulated vessel ----------------------------------------------------------------------
    chart: str = "default"  # chart image with a .json sidecar, or "default" (usv.chart.load)
    # Start cell (x, y) on the chart grid; empty: the sidecar's paper_start_xy, else its
    # default_start_xy. The vessel starts at that cell's centre.
    start_xy: list[float] = field(default_factory=list)
    start_heading_deg: float = 60.0  # initial heading, clockwise from true north (Table III)
    speed_mps: float = 1.5  # cruise speed through the water (Table III)
    # Speed at t = 0, live and offline alike; none: speed_mps (under way, Table III); 0: at rest.
    start_speed_mps: float | None = None
    max_turn_rate_dps: float = 8.0  # turn-rate limit of the kinematic vessel
    yaw_time_constant_s: float = 1.0  # first-order lag of the yaw rate behind its command
    heading_gain: float = 0.5  # commanded yaw rate per heading error, 1/s
    max_accel_mps2: float = 0.15  # limit on speed change (start, stop at goal)
    lookahead_m: float = 20.0  # line-of-sight look-ahead distance Delta of the guidance law
    goal_radius_m: float = 4.0  # arrived when the vessel is this close to the path's last point
    no_plan: str = "hold"  # before any path: "hold" (stop) or "loiter"; at the goal it stops
    loiter_radius_m: float = 20.0  # circle radius about the start when no_plan = "loiter"
    # Simulation speed: 1 = real time, 50 = fifty times faster, 0 = as fast as possible.
    speed_factor: float = 1.0
    seed: int = 0  # seed of every random stream; same seed + same inputs = same run
    duration_s: float = 0.0  # stop the simulation after this much sim time; 0 = run forever
    # Lockstep (docs/sensors.md, Closed loop): before t = 0 wait for these services' liveliness,
    # e.g. ["fusion", "planner", "monitor"]; with "planner" among them, run at most
    # plan_delay_s of sim time ahead of its usv/plan/progress and apply each plan at its stamp
    # + plan_delay_s, so a closed-loop run is the same on any machine, at any speed_factor.
    # Empty: free-running (a plan is applied when it arrives). `usv up` sets it. The NMEA and
    # gpsd drivers wait for them too (a replay is not lost on a consumer still starting), at
    # most lockstep_timeout_s, then start without the missing ones.
    lockstep_with: list[str] = field(default_factory=list)
    plan_delay_s: float = 0.5  # lockstep: sim time from a plan's stamp to the vessel taking it
    lockstep_timeout_s: float = 10.0  # wall s without planner progress: warn, count, run on

    # --- simulated sensors ---------------------------------------------------------------------
    gps_hz: float = 1.0  # GPS fix rate
    gps_noise_m: float = 1.5  # white position noise, 1-sigma per axis
    gps_bias_m: float = 1.0  # wandering bias (first-order Gauss-Markov), stationary 1-sigma/axis
    gps_bias_tau_s: float = 120.0  # correlation time of the wandering bias
    gps_speed_noise_mps: float = 0.05  # white noise on each velocity axis behind SOG/COG
    gps_num_sats: int = 10  # satellites reported in a healthy fix
    imu_hz: float = 50.0  # IMU rate; also the vessel's integration step (1 / imu_hz)
    accel_noise_mps2: float = 0.05  # white accelerometer noise, 1-sigma per axis per sample
    accel_bias_mps2: float = 0.02  # per-run constant accelerometer bias, 1-sigma per axis
    gyro_noise_radps: float = 0.002  # white gyro noise, 1-sigma per axis per sample
    gyro_bias_radps: float = 0.0005  # per-run constant gyro bias, 1-sigma per axis
    compass_hz: float = 10.0  # compass rate
    compass_noise_deg: float = 1.0  # white heading noise, 1-sigma
    compass_bias_deg: float = 0.0  # constant heading offset (e.g. residual deviation)
    truth_hz: float = 10.0  # rate of usv/sim/truth

    # --- degradation ---------------------------------------------------------------------------
    scenario: str = ""  # TOML file with [[sensors.degradation]] (or [[degradation]]) tables
    degradation: list[dict[str, Any]] = field(default_factory=list)  # inline episodes

    # --- NMEA 0183 driver ----------------------------------------------------------------------
    # Where sentences come from: "serial:/dev/ttyUSB0", "udp:0.0.0.0:10110" (listen),
    # "tcp:host:port" (connect), "file:path.log" (replay).
    nmea_source: str = "udp:127.0.0.1:10110"
    nmea_baud: int = 4800  # serial baud rate
    replay_speed: float = 1.0  # file replay: 1 = recorded speed, 10 = ten times, 0 = at once
    nmea_date: str = ""  # YYYY-MM-DD for streams without RMC/ZDA; empty: host UTC date
    date_wait_s: float = 3.0  # NMEA seconds to wait for a date sentence before using nmea_date
    retry_max_s: float = 10.0  # longest back-off between reconnects of a lost device
    # Wall seconds without any byte from a serial or TCP source before it is reopened (a
    # half-open connection, a dead device), or without a datagram on a UDP source before it is
    # reported degraded (until one comes: nothing to reopen); 0 = no limit. Not for files.
    idle_timeout_s: float = 5.0

    # --- gpsd driver ---------------------------------------------------------------------------
    gpsd_host: str = "127.0.0.1"  # where gpsd listens
    gpsd_port: int = 2947  # gpsd's TCP port
    # the receiver to follow when gpsd reads several (its path, as gpsd names it: /dev/ttyUSB0,
    # tcp://host:port); empty: the first device that reports a fix (headings: the first that
    # reports a heading), the others' reports ignored (counted)
    gpsd_device: str = ""

    def __post_init__(self) -> None:
        require(self, "finite", ("start_heading_deg", "compass_bias_deg"))
        require(self, "positive", (
            "speed_mps", "max_turn_rate_dps", "yaw_time_constant_s", "heading_gain",
            "max_accel_mps2", "lookahead_m", "goal_radius_m", "loiter_radius_m", "plan_delay_s",
            "lockstep_timeout_s", "gps_hz", "imu_hz", "compass_hz", "truth_hz", "retry_max_s"))
        require(self, "non-negative", (
            "start_speed_mps", "speed_factor", "duration_s", "gps_noise_m", "gps_bias_m",
            "gps_speed_noise_mps", "accel_noise_mps2", "accel_bias_mps2", "gyro_noise_radps",
            "gyro_bias_radps", "compass_noise_deg", "replay_speed", "date_wait_s",
            "idle_timeout_s"))
        require(self, "count", ("nmea_baud",))
        require(self, "whole", ("gps_num_sats", "seed"))
        if not self.gps_bias_tau_s > 0:  # inf: a constant bias
            raise ValueError(f"gps_bias_tau_s must be a positive number (inf: a constant bias), "
                             f"got {self.gps_bias_tau_s!r}")
        # the step, whole ns; at most one sample per MIN_RATE_HZ: 1e-300 Hz overflowed the
        # period's ns (OverflowError at start, a traceback)
        require_in(self, ("imu_hz", "gps_hz", "compass_hz", "truth_hz"), MIN_RATE_HZ, 1000.0)
        for name in ("gps_hz", "compass_hz", "truth_hz"):  # on the simulation's IMU steps
            if getattr(self, name) > self.imu_hz:
                raise ValueError(f"{name} must be at most imu_hz ({self.imu_hz:g}), got "
                                 f"{getattr(self, name)!r}")
        require(self, "count", ("gpsd_port",))
        require_in(self, ("gpsd_port",), 1, 65535)
        if self.gpsd_device != self.gpsd_device.strip() or not self.gpsd_device.isprintable():
            # a path with a stray space or newline names no device gpsd has: silence
            raise ValueError(f"gpsd_device: a device path without spaces around it or control "
                             f"characters, got {self.gpsd_device!r}")
