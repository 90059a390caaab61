"""The lockstep rules of the simulated vessel (services/sensors/sim/driver.py) in-process, with a
stand-in planner feeding usv/plan/progress as the simulation advances (the closed loop with real
processes is tests/test_closed_loop_reproduces.py)."""

from __future__ import annotations

import threading

from driver_harness import Collected

from schemas.registry import PROGRESS
from services.sensors.settings import SensorsSettings
from services.sensors.sim.driver import SimDriver


def test_a_plan_announced_but_never_received_is_counted_lost_and_lockstep_goes_on() -> None:
    s = SensorsSettings(speed_factor=0.0, duration_s=3.0, lockstep_with=["planner"],
                        lockstep_timeout_s=0.5)
    col = Collected(s)
    col.ctx.alive = lambda: ["planner"]
    drv = SimDriver(col.ctx)
    done = threading.Event()

    def planner() -> None:  # progress that keeps up, naming plan 1, whose path never comes
        while not done.wait(0.005):
            drv._on_plan(PROGRESS, {"stamp_ns": drv.sim.t_ns, "source": "planner",
                                    "last_plan_id": 1})

    feeder = threading.Thread(target=planner, daemon=True)
    feeder.start()
    runner = threading.Thread(target=drv.run, daemon=True)
    runner.start()
    runner.join(30)
    done.set()
    col.stop.set()
    assert not runner.is_alive(), drv.details()
    d = drv.details()
    assert d["finished"] and d["lost_plans"] == 1 and d["lockstep_timeouts"] == 0, d
