"""A user driver, as docs/sensors.md describes: registered by ``driver = "module:Class"``
with no change to the service. It replays a fixed list of headings from driver_options."""

from __future__ import annotations

from schemas.registry import COMPASS
from services.sensors.drivers.base import Driver


class ListCompass(Driver):
    def run(self) -> None:
        for i, h in enumerate(self.ctx.settings.driver_options.get("headings", [])):
            if self.ctx.stop.is_set():
                return
            if not isinstance(h, (int, float)):
                self.ctx.reject("listcompass: not a number", repr(h))
                continue
            self.ctx.emit(COMPASS, {"stamp_ns": (i + 1) * 100_000_000, "source": "listcompass",
                                    "heading_deg": float(h) % 360.0, "reference": "magnetic"})
