"""The simulated vessel as a live driver: runs services/sensors/sim/engine.py paced against the
wall clock by ``speed_factor`` (0 = as fast as possible) and follows the latest usv/plan/path.

Reads usv/plan/path (its ``en_m`` waypoints). Writes usv/sensors/gps, usv/sensors/imu,
usv/sensors/compass and usv/sim/truth, all stamped with simulation time. A path arriving is
applied at the simulation time it is handled, so a live run depends on when plans arrive; the
offline generator applies its path at t = 0.
"""

from __future__ import annotations

import logging
import queue
import time
from typing import Any

from schemas.registry import PATH, Topic
from services.sensors.drivers.base import Driver, DriverContext
from services.sensors.sim.engine import Simulation

log = logging.getLogger(__name__)
MAX_LAG_S = 1.0  # further behind the wall clock than this: re-anchor instead of bursting


class SimDriver(Driver):
    def __init__(self, ctx: DriverContext) -> None:
        super().__init__(ctx)
        if ctx.settings.speed_factor < 0:
            raise ValueError("speed_factor must be >= 0 (0 = as fast as possible)")
        self.sim = Simulation(ctx.settings)
        self._paths: queue.SimpleQueue[dict] = queue.SimpleQueue()
        self.lag_resets = 0
        self.finished = False
        self._map_warned = False
        ctx.subscribe(PATH, self._on_path)

    def _on_path(self, _topic: Topic, msg: dict) -> None:
        self._paths.put(msg)  # Zenoh thread: hand over to the simulation loop

    def details(self) -> dict[str, Any]:
        return {**self.sim.details(), "speed_factor": self.ctx.settings.speed_factor,
                "lag_resets": self.lag_resets, "finished": self.finished}

    def _apply_paths(self) -> None:
        while True:
            try:
                msg = self._paths.get_nowait()
            except queue.Empty:
                return
            en = msg.get("en_m") or []
            if not en:
                self.ctx.reject("plan_path: no waypoints", f"plan {msg.get('plan_id')}")
                continue
            if msg.get("map_id") != self.sim.chart.map_id and not self._map_warned:
                self._map_warned = True
                log.warning("path planned on map %r, simulating on %r: check both use the same "
                            "chart", msg.get("map_id"), self.sim.chart.map_id)
            self.sim.set_path(en)
            log.info("following plan %s (%d waypoints) from t=%.1f s", msg.get("plan_id"),
                     len(en), self.sim.t_ns / 1e9)

    def run(self) -> None:
        s, sim, stop = self.ctx.settings, self.sim, self.ctx.stop
        factor = s.speed_factor
        end_ns = int(s.duration_s * 1e9) if s.duration_s > 0 else None
        wall0, sim0 = time.monotonic(), sim.t_ns
        while not stop.is_set():
            self._apply_paths()
            if end_ns is not None and sim.t_ns > end_ns:
                self.finished = True
                log.info("simulation reached duration_s = %.1f", s.duration_s)
                return
            if factor > 0:
                due = wall0 + (sim.t_ns - sim0) / 1e9 / factor
                now = time.monotonic()
                if due > now:
                    stop.wait(min(due - now, 0.1))
                    continue
                if now - due > MAX_LAG_S:  # the machine cannot keep up: slow down, no burst
                    wall0 += now - due
                    self.lag_resets += 1
            for topic, msg in sim.step():
                self.ctx.emit(topic, msg)
