"""Monitor.step() on its own (in this process, on a real router): it keeps to its time budget
(STEP_S) whatever one message costs, so the stop request and the flush deadline are looked at
between any two slow messages. The clock is a fake one that each handled message advances: no
wall-clock timing decides the verdict."""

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
