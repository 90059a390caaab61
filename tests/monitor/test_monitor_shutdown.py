"""Monitor.close() on its own (in this process, on a real router): a queued backlog is written
raw to its JSON channels once the fully handled part's time is up, and what cannot be written by
the deadline is dropped, counted and logged, never silently."""

from __future__ import annotations

import logging
import time

import pytest
from monitor_helpers import as_json, example, read_all

from schemas.registry import FUSED, IMU
from services.monitor import service
from services.monitor.settings import MonitorSettings
from usv.codec import encode
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings


def _monitor_with_backlog(router: str, tmp_path, n: int):
    rt = ServiceRuntime("monitor", ZenohSettings(connect=[router]), handle_signals=False)
    rt.__enter__()
    mon = service.Monitor(MonitorSettings(log_dir=str(tmp_path / "logs")), rt)
    mon.start()
    sent = []
    for i in range(n):  # as the Zenoh callback queues them
        t = FUSED if i % 10 == 0 else IMU
        m = example(t, i)
        sent.append((t.key, m))
        mon._q.append((t.key, encode(t.schema, m), time.time_ns(), time.monotonic()))
    return rt, mon, sent


def test_backlog_past_the_full_handling_time_is_written_raw(router, tmp_path,
                                                            monkeypatch) -> None:
    monkeypatch.setattr(service, "SHUTDOWN_FULL_S", 0.0)  # everything takes the raw path
    monkeypatch.setattr(service, "SHUTDOWN_DRAIN_S", 60.0)  # independent of the machine's load
    rt, mon, sent = _monitor_with_backlog(router, tmp_path, 3000)
    try:
        mon.close()
    finally:
        rt.__exit__(None, None, None)
    assert mon.raw_at_shutdown == 3000 and mon.queue_dropped == 0
    records, readers = read_all(tmp_path / "logs")
    assert readers[0].complete
    assert [(r.topic, as_json(r)) for r in records if r.topic in (IMU.key, FUSED.key)] == sent
    assert not [r for r in records if r.topic.startswith("/foxglove/")]  # raw: nothing derived
    assert {r.schema for r in records if r.topic == FUSED.key} == {"usv.nav_fused"}


def test_what_misses_the_deadline_is_counted_and_logged(router, tmp_path, monkeypatch,
                                                        caplog: pytest.LogCaptureFixture
                                                        ) -> None:
    monkeypatch.setattr(service, "SHUTDOWN_DRAIN_S", 0.0)  # no time at all
    rt, mon, _ = _monitor_with_backlog(router, tmp_path, 500)
    try:
        with caplog.at_level(logging.ERROR):
            mon.close()
    finally:
        rt.__exit__(None, None, None)
    assert mon.queue_dropped == 500
    assert mon.details()["dropped_queue"] == 500
    assert "500 queued messages not written" in caplog.text
