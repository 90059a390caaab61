"""Monitor.step() and _handle() on their own (in this process, on a real router): step keeps to
its time budget (STEP_S) whatever one message costs, so the stop request and the flush deadline
are looked at between any two slow messages (the clock is a fake one that each handled message
advances: no wall-clock timing decides the verdict); the health stamp is the alert rules' sensor
time, re-based with it."""

from __future__ import annotations

import time
import types

from monitor_helpers import example

from schemas.registry import IMU
from services.monitor import service
from services.monitor.settings import MonitorSettings
from usv.codec import encode
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings


def test_a_step_of_slow_messages_keeps_to_its_time_budget(router, tmp_path,
                                                          monkeypatch) -> None:
    rt = ServiceRuntime("monitor", ZenohSettings(connect=[router]), handle_signals=False)
    rt.__enter__()
    try:
        mon = service.Monitor(MonitorSettings(log_dir=str(tmp_path / "logs")), rt)
        mon.start()
        clock = [time.monotonic()]
        monkeypatch.setattr(service, "time", types.SimpleNamespace(
            monotonic=lambda: clock[0], time_ns=time.time_ns, sleep=time.sleep))
        handled = []

        def slow(*item):  # each message costs 0.2 s: a 1024 x 1024 map on a loaded machine
            handled.append(item)
            clock[0] += 0.2

        monkeypatch.setattr(mon, "_handle", slow)
        for i in range(100):
            mon._q.append((IMU.key, encode(IMU.schema, example(IMU, i)), time.time_ns(),
                           clock[0]))
        mon.step()
        # the budget is looked at before each message: the one that overran it is the last
        # (it was 64 of them, 12.8 s, with the check at every 64th message: the stop request
        # and the flush waited that long)
        assert len(handled) == 1, len(handled)
        assert len(mon._q) == 99
    finally:
        mon.recorder.close()
        rt.__exit__(None, None, None)


def test_health_stamp_follows_sensor_time_when_it_is_re_based(router, tmp_path) -> None:
    # one IMU sample stamped 10 years ahead, then the sensors on time: the alert rules re-base
    # sensor time on them after resync_after samples; the health stamp (rt.sim_time_ns) stayed
    # 10 years ahead for good, through a later clock reset too
    rt = ServiceRuntime("monitor", ZenohSettings(connect=[router]), handle_signals=False)
    rt.__enter__()
    try:
        mon = service.Monitor(MonitorSettings(log_dir=str(tmp_path / "logs"), resync_after=50),
                              rt)
        mon.start()

        def imu(stamp_ns: int) -> None:
            m = {**example(IMU), "stamp_ns": stamp_ns}
            mon._handle(IMU.key, encode(IMU.schema, m), time.time_ns(), time.monotonic())

        s = 1_000_000_000
        imu(1000 * s)
        imu(1000 * s + 10 * 365 * 86400 * s)
        for i in range(60):
            imu(1000 * s + i * s // 10)
        assert rt.sim_time_ns == mon.rules.now_ns == 1000 * s + 59 * s // 10
    finally:
        mon.recorder.close()
        rt.__exit__(None, None, None)
