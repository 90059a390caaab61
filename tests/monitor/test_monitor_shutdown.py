"""Monitor.close() on its own (in this process, on a real router): a queued backlog is written
raw to its JSON channels once the fully handled part's time is up, and what cannot be written by
the deadline is dropped, counted and logged, never silently; what still arrives after the stop
is recorded while it keeps coming, up to the listening limit."""

from __future__ import annotations

import logging
import threading
import time

import pytest
from conftest import wait_until
from monitor_helpers import as_json, example, publishers, read_all

from schemas.registry import ALERTS, FUSED, HEALTH, IMU
from services.monitor import service
from services.monitor.settings import MonitorSettings
from usv.codec import encode
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings, open_session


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
    records, readers = read_all(tmp_path / "logs")
    # the monitor's own heartbeat can come through its subscription meanwhile, written raw too
    # (it failed 5 runs in 6 on a loaded machine as 3001 == 3000)
    heard = [r for r in records if r.topic.startswith("usv/health/")]
    assert mon.raw_at_shutdown == 3000 + len(heard) and mon.queue_dropped == 0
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


def _publish_during_close(router: str, tmp_path, n: int, period_s: float):
    """A monitor closed once the first of ``n`` IMU samples, published by another session
    ``period_s`` apart, has come in; returns what was sent, what is in the file, close's
    duration from the stop."""
    rt = ServiceRuntime("monitor", ZenohSettings(connect=[router]), handle_signals=False)
    rt.__enter__()
    pub_session = open_session(ZenohSettings(connect=[router]))
    sent: list[dict] = []
    try:
        mon = service.Monitor(MonitorSettings(log_dir=str(tmp_path / "logs")), rt)
        mon.start()
        pub = publishers(pub_session, [IMU])[IMU.name]

        def publish() -> None:
            for i in range(n):
                m = example(IMU, i)
                pub.put(encode(IMU.schema, m))
                sent.append(m)
                time.sleep(period_s)

        t = threading.Thread(target=publish)
        t.start()
        assert wait_until(lambda: mon.received > 0, 10)  # the input is flowing at the stop
        t0 = time.monotonic()
        mon.close(stopped_at=t0)
        took = time.monotonic() - t0
        t.join()
    finally:
        rt.__exit__(None, None, None)
        pub_session.close()
    got = [as_json(r) for r in read_all(tmp_path / "logs")[0] if r.topic == IMU.key]
    return sent, got, took


def test_what_keeps_arriving_after_the_stop_is_recorded(router, tmp_path, monkeypatch) -> None:
    # windows far wider than the publisher's 10 ms period: independent of the machine's load
    monkeypatch.setattr(service, "SHUTDOWN_QUIET_S", 0.5)
    monkeypatch.setattr(service, "SHUTDOWN_LISTEN_S", 30.0)
    monkeypatch.setattr(service, "SHUTDOWN_DRAIN_S", 60.0)
    sent, got, took = _publish_during_close(router, tmp_path, 100, 0.01)
    assert got == sent  # all of it, in order: the monitor listened until the input was quiet
    assert took >= 0.5  # and at least the quiet window after it


def test_input_that_never_goes_quiet_is_cut_at_the_listening_limit(router, tmp_path,
                                                                    monkeypatch) -> None:
    monkeypatch.setattr(service, "SHUTDOWN_QUIET_S", 0.5)
    monkeypatch.setattr(service, "SHUTDOWN_LISTEN_S", 0.3)
    monkeypatch.setattr(service, "SHUTDOWN_DRAIN_S", 60.0)
    sent, got, took = _publish_during_close(router, tmp_path, 300, 0.01)  # 3 s of input
    assert 0 < len(got) < len(sent) and got == sent[:len(got)]  # a prefix: stopped listening


def test_a_lost_token_waits_for_the_health_queued_just_after_it(router, tmp_path,
                                                                monkeypatch) -> None:
    # a review saw it once in five runs: fusion's "stopping" health, sent before its token went,
    # was queued just after the token's loss, and the clean shutdown was alerted as a crash
    monkeypatch.setattr(service, "LOST_GRACE_S", 0.3)
    rt, mon, _ = _monitor_with_backlog(router, tmp_path, 0)
    alerts: list = []
    monkeypatch.setattr(mon, "_emit", alerts.extend)
    try:
        mon._live.append(("fusion", True))
        mon.step()
        mon._live.append(("fusion", False))  # the token's loss, from the liveliness thread...
        mon.step()
        health = example(HEALTH) | {"service": "fusion", "state": "stopping"}
        key = HEALTH.key.format(service="fusion")
        mon._q.append((key, encode(HEALTH.schema, health), time.time_ns(), time.monotonic()))
        mon.step()  # ...and the health it sent before, from the samples' thread, after it
        assert alerts == []
        time.sleep(0.35)
        mon.step()
    finally:
        mon.close()
        rt.__exit__(None, None, None)
    assert [(a.kind, a.level, a.values) for a in alerts] == [
        ("service_lost", "info", {"service": "fusion", "clean": True})]


def _raw_shutdown(monkeypatch) -> None:
    """A stop that unsubscribes at once and writes its whole backlog raw, without a deadline
    that a loaded machine could hit."""
    monkeypatch.setattr(service, "SHUTDOWN_FULL_S", 0.0)
    monkeypatch.setattr(service, "SHUTDOWN_LISTEN_S", 0.0)  # unsubscribed with the backlog queued
    monkeypatch.setattr(service, "SHUTDOWN_DRAIN_S", 60.0)  # independent of the machine's load


def _queue_health(mon, **fields) -> None:
    """fusion's health message (with ``fields``) queued as if just received."""
    health = example(HEALTH) | {"service": "fusion", **fields}
    mon._q.append((HEALTH.key.format(service="fusion"), encode(HEALTH.schema, health),
                   time.time_ns(), time.monotonic()))


def _recorded_alerts(tmp_path) -> list[dict]:
    """The alerts of the monitor's recording in tmp_path/logs, which must be complete."""
    records, readers = read_all(tmp_path / "logs")
    assert readers[0].complete
    return [as_json(r) for r in records if r.topic == ALERTS.key]


@pytest.mark.parametrize(("state", "backlog"), [("stopping", 0), (None, 0), ("stopping", 3000)])
def test_a_loss_still_in_its_grace_at_the_stop_is_alerted_and_recorded(router, tmp_path,
                                                                         monkeypatch, state,
                                                                         backlog) -> None:
    # the whole vessel stopping at once: the monitor's own stop came within LOST_GRACE_S of a
    # service's token going, which it used to leave unjudged (no alert, nothing recorded); with
    # a backlog, the "stopping" health queued behind it must be handled before the judgement
    _raw_shutdown(monkeypatch)  # the health takes the raw path too
    rt, mon, _ = _monitor_with_backlog(router, tmp_path, backlog)
    try:
        mon._live.append(("fusion", True))
        mon.step()
        mon._live.append(("fusion", False))
        if state:
            _queue_health(mon, state=state)
        mon.close()
    finally:
        rt.__exit__(None, None, None)
    lost = [a for a in _recorded_alerts(tmp_path) if a["kind"] == "service_lost"]
    clean = state == "stopping"
    assert [(a["level"], a["values"]) for a in lost] == [
        ("info" if clean else "error", {"service": "fusion", "clean": clean})]


def test_an_alert_raised_after_unsubscribing_is_recorded(router, tmp_path, monkeypatch) -> None:
    # the raw path at shutdown still runs the health rules (a "stopping" health tells a clean
    # loss): a rise of a service's rejections there raises an alert, published, but it was not
    # in the recording: it comes back through the subscription, gone by then
    _raw_shutdown(monkeypatch)
    rt, mon, _ = _monitor_with_backlog(router, tmp_path, 0)
    try:
        for rejected in ({}, {"imu_sample: malformed": 3}):
            _queue_health(mon, rejected=rejected)
        mon.close()
    finally:
        rt.__exit__(None, None, None)
    alerts = _recorded_alerts(tmp_path)
    assert [(a["kind"], a["values"]["service"], a["values"]["new"]) for a in alerts
            if a["kind"] == "rejections"] == [("rejections", "fusion", 3)]
