"""A live run and an offline run of the same duration_s end at the same step."""

from __future__ import annotations

import threading

import pytest
from driver_harness import Collected

from services.sensors.settings import SensorsSettings
from services.sensors.sim.driver import SimDriver
from services.sensors.sim.offline import run


@pytest.mark.parametrize("duration_s", [4.1, 0.3, 2.0])
def test_live_and_offline_stop_at_the_same_step(duration_s: float) -> None:
    # 4.1 s: int(4.1 * 1e9) = 4_099_999_999 ns, so the live run used to lose the 4.10 s step
    s = SensorsSettings(seed=1, speed_factor=0.0, duration_s=duration_s)
    offline = [(t.name, m["stamp_ns"]) for t, m in run(s, duration_s)]
    col = Collected(s)
    drv = SimDriver(col.ctx)
    th = threading.Thread(target=drv.run, daemon=True)
    th.start()
    th.join(60)
    assert not th.is_alive() and drv.finished
    assert [(t, m["stamp_ns"]) for t, m in col.msgs] == offline
    assert offline[-1][1] == round(duration_s * 1e9)  # 50 Hz steps: the last one is duration_s
