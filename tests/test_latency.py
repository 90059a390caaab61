"""usv.latency: the sliding window of a service's own latencies reported in health."""

from __future__ import annotations

import threading

from usv.latency import LatencyWindow


def test_summary_in_ms_over_the_window() -> None:
    w = LatencyWindow(size=100)
    assert w.summary() == {"n": 0, "window": 0, "p50_ms": None, "p90_ms": None,
                           "p99_ms": None, "max_ms": None}
    for k in range(1, 201):  # 1..200 ms; the window keeps the last 100 (101..200)
        w.add(k / 1000)
    s = w.summary()
    assert s["n"] == 200 and s["window"] == 100
    assert s["p50_ms"] == 150.5 and s["max_ms"] == 200.0
    assert s["p90_ms"] == 190.1 and s["p99_ms"] == 199.01  # numpy's linear percentiles
    one = LatencyWindow(size=2)
    one.add(0.0123456789)
    assert one.summary()["p90_ms"] == one.summary()["max_ms"] == 12.3457  # to 0.1 µs


def test_concurrent_add_and_summary() -> None:
    w = LatencyWindow(size=50)
    stop = threading.Event()

    def writer() -> None:
        while not stop.is_set():
            w.add(0.001)

    th = threading.Thread(target=writer)
    th.start()
    try:
        for _ in range(200):  # a copy under the lock: never "deque mutated during iteration"
            assert w.summary()["max_ms"] in (None, 1.0)
    finally:
        stop.set()
        th.join()
