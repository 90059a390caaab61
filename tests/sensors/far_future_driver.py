"""A user driver that hands the service what it must survive: a stamp past int64 (the schema
rejects it) and a valid number msgpack cannot pack, then good headings until stopped."""

from __future__ import annotations

from schemas.registry import COMPASS
from services.sensors.drivers.base import Driver


class FarFutureCompass(Driver):
    def run(self) -> None:
        good = {"source": "farfuture", "heading_deg": 10.0, "reference": "true"}
        self.ctx.emit(COMPASS, {**good, "stamp_ns": 2**64})  # a ZDA dated 9999 gave this
        self.ctx.emit(COMPASS, {**good, "stamp_ns": 1, "accuracy_deg": 2**70})
        i = 2
        while not self.ctx.wait(0.1):  # until stopped: a subscriber may join late
            self.ctx.emit(COMPASS, {**good, "stamp_ns": i})
            i += 1
