"""usv.bus.InlineWhenIdle: one message at a time, in arrival order; an inline topic runs on the
caller's thread, after what is queued ahead of it, only when nothing is running."""

from __future__ import annotations

import logging
import threading

import pytest

from schemas.registry import GPS, IMU
from usv.bus import InlineWhenIdle


class _Recorder:
    def __init__(self) -> None:
        self.seen: list[tuple[str, int, str]] = []  # (topic, n, thread name)
        self.hold = threading.Event()
        self.hold.set()
        self.entered = threading.Event()

    def __call__(self, topic, msg, *extra) -> None:
        self.entered.set()
        self.hold.wait(5)
        self.seen.append((topic.name, msg["n"], threading.current_thread().name))


def test_inline_topic_runs_on_the_callers_thread_after_what_is_queued_ahead() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (GPS,))
    me = threading.current_thread().name
    d.put(GPS, {"n": 1})
    assert rec.seen == [("gps", 1, me)] and d.inlined == 1
    d.put(IMU, {"n": 2})
    d.put(IMU, {"n": 3})
    assert len(rec.seen) == 1 and d.qsize() == 2  # other topics wait for the main thread
    d.put(GPS, {"n": 4})  # runs here, after the two samples that arrived before it
    assert rec.seen[1:] == [("imu", 2, me), ("imu", 3, me), ("gps", 4, me)]
    assert d.qsize() == 0 and d.inlined == 2
    assert not d.run_once(0.01)  # nothing left: returns after the timeout


def test_a_fix_behind_a_long_backlog_is_queued() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (GPS,), max_ahead=3)
    for n in range(4):
        d.put(IMU, {"n": n})
    d.put(GPS, {"n": 4})  # 4 ahead > max_ahead: not on this thread
    assert rec.seen == [] and d.qsize() == 5 and d.inlined == 0
    while d.run_once(0.01):
        pass
    assert [n for _, n, _ in rec.seen] == [0, 1, 2, 3, 4]


def test_a_fix_arriving_while_the_main_thread_works_is_queued_not_run_beside_it() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (GPS,))
    d.put(IMU, {"n": 1})
    rec.hold.clear()
    worker = threading.Thread(target=d.run_once, args=(1.0,), name="main-loop")
    worker.start()
    assert rec.entered.wait(5)  # the IMU sample is being handled
    d.put(GPS, {"n": 2})  # must not run now, on this thread, beside it
    assert rec.seen == [] and d.qsize() == 1
    rec.hold.set()
    worker.join(5)
    assert d.run_once(1.0)
    assert [(t, n) for t, n, _ in rec.seen] == [("imu", 1), ("gps", 2)]
    assert rec.seen[1][2] == threading.current_thread().name and d.inlined == 0


def test_no_inline_topics_queue_everything_and_a_full_queue_counts_drops() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (), maxsize=2)
    for n in range(3):
        d.put(GPS, {"n": n})
    assert rec.seen == [] and d.qsize() == 2 and d.dropped == 1
    while d.run_once(0.01):
        pass
    assert [n for _, n, _ in rec.seen] == [0, 1]


def test_a_failing_handler_is_logged_and_counted_and_the_rest_still_run(caplog) -> None:
    calls = []

    def handle(topic, msg) -> None:
        calls.append(msg["n"])
        if msg["n"] == 0:
            raise RuntimeError("boom")

    d = InlineWhenIdle(handle, (GPS,))
    d.put(IMU, {"n": 0})
    d.put(GPS, {"n": 1})  # the sample ahead fails; the fix still runs
    d.put(GPS, {"n": 2})  # inline again: the failure released it
    assert calls == [0, 1, 2] and d.inlined == 2 and d.errors == 1
    assert "handler for imu failed" in caplog.text


def test_an_interrupted_run_puts_the_rest_back_in_order() -> None:
    calls = []

    def handle(topic, msg) -> None:
        calls.append(msg["n"])
        if msg["n"] == 1 and calls.count(1) == 1:
            raise KeyboardInterrupt

    d = InlineWhenIdle(handle, (GPS,))
    d.put(IMU, {"n": 0})
    d.put(IMU, {"n": 1})
    d.put(IMU, {"n": 2})
    with pytest.raises(KeyboardInterrupt):
        d.put(GPS, {"n": 3})
    assert d.qsize() == 3  # 1 (interrupted), 2, 3: not lost
    d.put(GPS, {"n": 4})
    assert calls == [0, 1, 1, 2, 3, 4]


def test_exactly_max_ahead_queued_still_runs_inline() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (GPS,), max_ahead=3)
    for n in range(3):
        d.put(IMU, {"n": n})
    d.put(GPS, {"n": 3})
    assert [n for _, n, _ in rec.seen] == [0, 1, 2, 3] and d.inlined == 1


def test_a_waiting_main_thread_is_woken_by_a_queued_message() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (GPS,))
    worker = threading.Thread(target=d.run_once, args=(30.0,))
    worker.start()
    d.put(IMU, {"n": 0})
    worker.join(10)  # without the wake-up it would sleep its whole 30 s timeout
    assert not worker.is_alive() and [n for _, n, _ in rec.seen] == [0]


def test_a_waiting_main_thread_does_not_run_beside_an_inline_run() -> None:
    rec = _Recorder()
    d = InlineWhenIdle(rec, (GPS,))
    worker = threading.Thread(target=d.run_once, args=(30.0,), name="main-loop")
    worker.start()
    rec.hold.clear()
    fix = threading.Thread(target=d.put, args=(GPS, {"n": 0}), name="zenoh-1")
    fix.start()
    assert rec.entered.wait(5)  # the fix is being handled inline
    rec.entered.clear()
    d.put(IMU, {"n": 1})  # queued, and the waiting main thread is notified...
    assert not rec.entered.wait(0.3)  # ...but must not start it beside the fix
    rec.hold.set()
    fix.join(5)
    worker.join(10)
    assert [(n, th) for _, n, th in rec.seen] == [(0, "zenoh-1"), (1, "main-loop")]


def test_a_full_queue_logs_each_overflow_once(caplog) -> None:
    # fusion's queue dropped silently: only health's inbox_dropped said so (the planner's Inbox
    # logged); now the start of each overflow is one warning, until it has drained to half
    d = InlineWhenIdle(_Recorder(), (), maxsize=4, name="fusion: inbox")
    with caplog.at_level(logging.WARNING, logger="usv.bus"):
        for n in range(10):  # 4 queued, 6 dropped: one overflow
            d.put(IMU, {"n": n})
        assert d.dropped == 6
        assert caplog.text.count("fusion: inbox full (4 messages)") == 1
        d.run_once(0.01)  # 3 left, above half: a drop now is the same overflow
        d.put(IMU, {"n": 10})
        d.put(IMU, {"n": 11})
        assert d.dropped == 7 and caplog.text.count("inbox full") == 1
        while d.run_once(0.01):
            pass
        for n in range(6):  # drained: the next overflow is a new one, logged
            d.put(IMU, {"n": 20 + n})
    assert d.dropped == 9 and caplog.text.count("inbox full") == 2
