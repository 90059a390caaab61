"""The monitor's sample queue (Zenoh's threads -> its loop): a full queue drops, counts, and
says so in its log, once per overflow."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest

from schemas.registry import IMU
from services.monitor import service
from services.monitor.settings import MonitorSettings
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings


def _sample(key: str) -> SimpleNamespace:  # what _on_sample reads of a zenoh.Sample
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: b"{}"))


def test_a_full_queue_logs_each_overflow_once(router, tmp_path,
                                              caplog: pytest.LogCaptureFixture) -> None:
    # it dropped silently: only health's dropped_queue told
    rt = ServiceRuntime("monitor", ZenohSettings(connect=[router]), handle_signals=False)
    rt.__enter__()
    try:
        mon = service.Monitor(MonitorSettings(log_dir=str(tmp_path / "logs"), queue_max=4), rt)
        with caplog.at_level(logging.WARNING):
            for _ in range(10):  # 4 queued, 6 dropped: one overflow
                mon._on_sample(_sample(IMU.key))
            assert mon.queue_dropped == 6 and mon.details()["dropped_queue"] == 6
            assert caplog.text.count("monitor: sample queue full (4 messages)") == 1
            mon._q.popleft()  # 3 left, above half: still the same overflow
            mon._on_sample(_sample(IMU.key))
            mon._on_sample(_sample(IMU.key))
            assert mon.queue_dropped == 7 and caplog.text.count("queue full") == 1
            mon._q.clear()  # drained: the next overflow is a new one
            for _ in range(6):
                mon._on_sample(_sample(IMU.key))
        assert mon.queue_dropped == 9 and mon.received == 9
        assert caplog.text.count("queue full") == 2
    finally:
        rt.__exit__(None, None, None)
