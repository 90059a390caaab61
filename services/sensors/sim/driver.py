"""The simulated vessel as a live driver: runs services/sensors/sim/engine.py paced against the
wall clock by ``speed_factor`` (0 = as fast as possible) and follows the latest usv/plan/path.

Reads usv/plan/path (its ``en_m`` waypoints) and usv/plan/progress. Writes usv/sensors/gps,
usv/sensors/imu, usv/sensors/compass and usv/sim/truth, all stamped with simulation time.

Two ways to close the loop (docs/sensors.md, *Closed loop*):
- free-running (``lockstep_with`` empty): a path is applied at the simulation time it is
  handled, so a live run depends on when plans arrive;
- lockstep: wait for the listed services' liveliness before t = 0; with the planner among them,
  never run more than ``plan_delay_s`` of simulation time ahead of its usv/plan/progress, and
  apply each path at its stamp + ``plan_delay_s``. The run is then the same on any machine and
  at any ``speed_factor``.
The offline generator applies its path at t = 0.
"""

from __future__ import annotations

import bisect
import logging
import queue
import time
from typing import Any

from schemas.registry import PATH, PROGRESS, Topic
from services.sensors.drivers.base import Driver, DriverContext
from services.sensors.sim.engine import Simulation, end_ns

log = logging.getLogger(__name__)
MAX_LAG_S = 1.0  # further behind the wall clock than this: re-anchor instead of bursting
PLANNER = "planner"  # the service whose usv/plan/progress paces a lockstep run


class SimDriver(Driver):
    def __init__(self, ctx: DriverContext) -> None:
        super().__init__(ctx)
        s = ctx.settings
        if s.speed_factor < 0:
            raise ValueError("speed_factor must be >= 0 (0 = as fast as possible)")
        if not s.plan_delay_s > 0:
            raise ValueError("plan_delay_s must be > 0 (a plan needs time to reach the vessel)")
        if not s.lockstep_timeout_s > 0:
            raise ValueError("lockstep_timeout_s must be > 0")
        self.sim = Simulation(s)
        self.lockstep = sorted(set(s.lockstep_with))
        self._paced = PLANNER in self.lockstep  # keep pace with the planner's progress
        self._delay_ns = int(round(s.plan_delay_s * 1e9))
        self._inbox: queue.SimpleQueue[tuple[Topic, dict]] = queue.SimpleQueue()
        self._pending: list[dict] = []  # lockstep: paths waiting for stamp + plan_delay_s
        self._progress_ns = -1  # the planner's progress, usable once its plan has arrived
        self._progress_plan: int | None = None
        self._last_plan_id = -1  # highest plan_id received
        self._free = False  # lockstep timed out: run on until the planner's progress moves
        self.lag_resets = 0
        self.lockstep_timeouts = 0
        self.late_plans = 0
        self.lost_plans = 0  # announced by the planner's progress, never received
        self.finished = False
        self._map_warned = False
        # one subscriber: a path arrives before the progress message that covers it
        ctx.subscribe((PATH, PROGRESS), self._on_plan)

    def _on_plan(self, topic: Topic, msg: dict) -> None:
        self._inbox.put((topic, msg))  # Zenoh thread: hand over to the simulation loop

    def details(self) -> dict[str, Any]:
        return {**self.sim.details(), "speed_factor": self.ctx.settings.speed_factor,
                "lockstep_with": self.lockstep, "planner_progress_s": self._progress_ns / 1e9,
                "lockstep_timeouts": self.lockstep_timeouts, "late_plans": self.late_plans,
                "lost_plans": self.lost_plans,
                "lag_resets": self.lag_resets, "finished": self.finished}

    # --- inputs --------------------------------------------------------------------------------
    def _drain(self, timeout: float = 0.0) -> None:
        """Take every queued path and progress message; wait up to ``timeout`` for the first."""
        while True:
            try:
                topic, msg = self._inbox.get(timeout=timeout) if timeout else \
                    self._inbox.get_nowait()
            except queue.Empty:
                return
            timeout = 0.0
            if topic is PROGRESS:
                self._progress_ns = max(self._progress_ns, int(msg["stamp_ns"]))
                self._progress_plan = msg["last_plan_id"]
                self._free = False
            else:
                self._take_path(msg)

    def _take_path(self, msg: dict) -> None:
        self._last_plan_id = max(self._last_plan_id, int(msg["plan_id"]))
        if not msg.get("en_m"):
            self.ctx.reject("plan_path: no waypoints", f"plan {msg.get('plan_id')}")
            return
        if msg.get("map_id") != self.sim.chart.map_id and not self._map_warned:
            self._map_warned = True
            log.warning("path planned on map %r, simulating on %r: check both use the same "
                        "chart", msg.get("map_id"), self.sim.chart.map_id)
        if not self._paced:
            self._apply(msg)
        elif self._due(msg)[0] < self.sim.t_ns:  # only after a timeout
            self.late_plans += 1
            log.warning("plan %s arrived %.2f s of sim time late: applied now", msg["plan_id"],
                        (self.sim.t_ns - int(msg["stamp_ns"]) - self._delay_ns) / 1e9)
            self._apply(msg)
        else:  # kept in the order they fall due (the planner sends them in it anyway)
            bisect.insort(self._pending, msg, key=self._due)

    def _apply(self, msg: dict) -> None:
        self.sim.set_path(msg["en_m"])
        # the planner's routine replan comes every replan_interval_s (also after arrival): at
        # INFO it was 720 lines an hour; a first plan, a grade change, a shore request stay INFO
        level = logging.DEBUG if msg.get("reason") == "interval" else logging.INFO
        log.log(level, "following plan %s (%s, %d waypoints) from t=%.1f s", msg.get("plan_id"),
                msg.get("reason"), len(msg["en_m"]), self.sim.t_ns / 1e9)

    def _due(self, msg: dict) -> tuple[int, int]:
        """(sim time the path falls due, its plan_id): the order paths are applied in."""
        return int(msg["stamp_ns"]) + self._delay_ns, int(msg["plan_id"])

    def _apply_due(self) -> None:
        while self._pending and self._due(self._pending[0])[0] <= self.sim.t_ns:
            self._apply(self._pending.pop(0))

    # --- lockstep --------------------------------------------------------------------------------
    def _ahead(self) -> bool:
        """Would the next step run more than plan_delay_s ahead of the planner's progress (or
        of a plan it has announced but that has not arrived yet)?"""
        if self._free or not self._paced:
            return False
        plan = self._progress_plan
        known = self._progress_ns if plan is None or plan <= self._last_plan_id else -1
        return self.sim.t_ns - self._delay_ns > known

    def _wait_for_services(self) -> bool:
        """Before t = 0: wait for the liveliness of every service in lockstep_with. False if
        stopped first."""
        return self.ctx.wait_for_services(self.lockstep)

    def _wait_for_planner(self) -> bool:
        """Block until the planner's progress lets the next step run; False if stopped. After
        lockstep_timeout_s of wall time in which progress did not move: warn, count and run on
        until it moves again (a stalled planner must not freeze the vessel); if progress moved
        but names a plan that never arrived, that plan is counted lost and the wait goes on."""
        timeout = self.ctx.settings.lockstep_timeout_s
        t0 = time.monotonic()
        deadline, next_alive_check, seen = t0 + timeout, t0 + 1.0, self._progress_ns
        while self._ahead():
            if self.ctx.stop.is_set():
                return False
            now = time.monotonic()
            if self._progress_ns != seen:  # a slow planner that moves is waited for
                deadline, seen = now + timeout, self._progress_ns
            if now > next_alive_check:  # a planner that is gone will not catch up: do not wait
                next_alive_check = now + 1.0
                if PLANNER not in self.ctx.alive():
                    self._run_on("the planner's liveliness token is gone")
                    break
            if now > deadline:
                plan = self._progress_plan
                if plan is not None and plan > self._last_plan_id:
                    # progress names a plan that never came (lost on the way): stop waiting
                    # for it, keep the lockstep
                    self.lost_plans += 1
                    log.warning("lockstep: plan %s announced by the planner never arrived; "
                                "going on without it", plan)
                    self._last_plan_id = plan
                    deadline = now + timeout
                    continue
                self._run_on(f"no planner progress for {timeout:.0f} s of wall time")
                break
            self._drain(timeout=0.05)
        return True

    def _run_on(self, why: str) -> None:
        self._free = True
        self.lockstep_timeouts += 1
        log.warning("lockstep: %s (planner progress %.1f s); running on without it until it "
                    "moves again: this run is no longer reproducible", why,
                    self._progress_ns / 1e9)

    # --- the loop --------------------------------------------------------------------------------
    def run(self) -> None:
        s, sim, stop = self.ctx.settings, self.sim, self.ctx.stop
        factor = s.speed_factor
        last_ns = end_ns(s.duration_s) if s.duration_s > 0 else None
        if self.lockstep and not self._wait_for_services():
            return
        wall0, sim0 = time.monotonic(), sim.t_ns
        while not stop.is_set():
            self._drain()
            if self._paced and not self._wait_for_planner():
                return
            self._apply_due()
            if last_ns is not None and sim.t_ns > last_ns:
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
