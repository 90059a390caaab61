"""Offline simulation: the simulated vessel's messages as a Python iterator, no Zenoh, no clock.

For benchmarks and tests (fusion's among them). The same engine as the live service
(services/sensors/sim/engine.py), from the same start state (heading start_heading_deg, speed
start_speed_mps, by default speed_mps); a live run differs only in when its paths arrive (here:
at t = 0).

    from services.sensors.settings import SensorsSettings
    from services.sensors.sim.offline import run
    for topic, msg in run(SensorsSettings(scenario="scenarios/degraded_default.toml"), 600.0):
        ...
"""

from __future__ import annotations

import math
from collections.abc import Iterator

from schemas.registry import Topic
from services.sensors.settings import SensorsSettings
from services.sensors.sim.engine import Simulation, end_ns
from usv.chart import Chart


def run(settings: SensorsSettings, duration_s: float,
        path_en: list[tuple[float, float]] | None = None,
        goal_en: tuple[float, float] | None = None, *,
        chart: Chart | None = None) -> Iterator[tuple[Topic, dict]]:
    """(topic, message) for GPS, IMU, COMPASS and TRUTH in sim-time order, for ``duration_s``.

    ``path_en``: waypoints (east, north metres about the chart datum) followed from t = 0 with
    the live service's LOS guidance; its last point is the goal. ``goal_en`` alone: a straight
    path from the start to it; with ``path_en``: appended as the final goal. Neither: the vessel
    holds (or loiters) at the start: under way at t = 0 (``start_speed_mps``, by default
    ``speed_mps``), "hold" slows it to a stop within ``max_accel_mps2``. ``chart``: an already
    loaded chart (saves reloading it per run).
    """
    return run_sim(Simulation(settings, chart), duration_s, path_en, goal_en)


def run_sim(sim: Simulation, duration_s: float,
            path_en: list[tuple[float, float]] | None = None,
            goal_en: tuple[float, float] | None = None) -> Iterator[tuple[Topic, dict]]:
    """``run`` on a Simulation the caller made, who may read its models' hidden state between
    messages (a benchmark's ground truth of the receiver's bias)."""
    pos = (sim.vessel.east_m, sim.vessel.north_m)
    path = list(path_en) if path_en else []
    if goal_en is not None and (not path or math.dist(path[-1], goal_en) > 1e-6):
        path = (path or [pos]) + [tuple(goal_en)]
    if path:
        sim.set_path(path)
    last_ns = end_ns(duration_s)
    while sim.t_ns <= last_ns:
        yield from sim.step()
