"""A service's own processing latency (wall time from a message's arrival to its outputs leaving),
kept over a sliding window for the health message. Operational only: no computation of the
system reads it, so runs stay reproducible from message timestamps."""

from __future__ import annotations

import threading
from collections import deque

import numpy as np


class LatencyWindow:
    """The last ``size`` latencies (seconds), summarised in milliseconds; thread-safe."""

    def __init__(self, size: int = 1000) -> None:
        self._xs: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()
        self.count = 0

    def add(self, seconds: float) -> None:
        with self._lock:
            self._xs.append(seconds)
            self.count += 1

    def values(self) -> list[float]:
        with self._lock:
            return list(self._xs)

    def summary(self) -> dict:
        """n (all ever added), window (in the summary), p50/p90/p99/max in ms (None: empty)."""
        xs = np.array(self.values()) * 1e3
        if xs.size == 0:
            return {"n": self.count, "window": 0, "p50_ms": None, "p90_ms": None,
                    "p99_ms": None, "max_ms": None}
        p50, p90, p99 = np.percentile(xs, [50, 90, 99])
        return {"n": self.count, "window": int(xs.size), "p50_ms": round(float(p50), 4),
                "p90_ms": round(float(p90), 4), "p99_ms": round(float(p99), 4),
                "max_ms": round(float(xs.max()), 4)}
