"""Helpers for the sensors tests: run a driver in a thread with a real DriverContext whose
emit encodes (validate + msgpack, as the service's publisher does) and collects: what the
service does, minus Zenoh."""

from __future__ import annotations

import threading
from collections import Counter

from schemas.registry import Topic
from services.sensors.drivers.base import Driver, DriverContext
from services.sensors.settings import SensorsSettings
from usv.codec import MessageError, PackError, encode


class Collected:
    def __init__(self, settings: SensorsSettings) -> None:
        self.stop = threading.Event()
        self.msgs: list[tuple[str, dict]] = []
        self.rejected: Counter[str] = Counter()
        self.invalid: list[str] = []
        self.states: list[str] = []
        self._lock = threading.Lock()
        self.ctx = DriverContext(settings, self.stop, self._emit, self._reject,
                                 lambda topic, handler: None, self.states.append)

    def _emit(self, topic: Topic, msg: dict) -> bool:
        try:
            encode(topic.schema, msg)  # the service's path: what it cannot pack fails here too
        except MessageError as exc:  # as service.emit counts them
            self.invalid.append(("unencodable: " if isinstance(exc, PackError) else "") + str(exc))
            return False
        with self._lock:
            self.msgs.append((topic.name, msg))
        return True

    def _reject(self, what: str, why: str) -> None:
        with self._lock:
            self.rejected[what] += 1

    def of(self, name: str) -> list[dict]:
        with self._lock:
            return [m for t, m in self.msgs if t == name]


class Running:
    """A driver running on a thread until ``close``."""

    def __init__(self, driver: Driver, col: Collected) -> None:
        self.driver, self.col = driver, col
        self.thread = threading.Thread(target=driver.run, daemon=True)
        self.thread.start()

    def close(self, timeout: float = 2.0) -> float:
        import time

        t0 = time.monotonic()
        self.col.stop.set()
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "driver did not stop within its timeout"
        return time.monotonic() - t0


