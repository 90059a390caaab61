"""gpsd driver: connect to gpsd's JSON socket (``gpsd_host``:``gpsd_port``), ask it to WATCH,
and turn its TPV and ATT reports into usv/sensors/gps and usv/sensors/compass (gpsd_decode.py).
A lost connection is retried with back-off and reported as "degraded" on the health message.
"""

from __future__ import annotations

import logging
from typing import Any

from services.sensors.drivers.base import Driver, DriverContext, backoff
from services.sensors.drivers.gpsd_decode import GpsdDecoder
from services.sensors.drivers.line_sources import TcpSource

log = logging.getLogger(__name__)
WATCH = b'?WATCH={"enable":true,"json":true};\n'


class GpsdDriver(Driver):
    def __init__(self, ctx: DriverContext) -> None:
        super().__init__(ctx)
        s = ctx.settings
        self.source = TcpSource(f"{s.gpsd_host}:{s.gpsd_port}")
        self.decoder = GpsdDecoder("gpsd", ctx.reject)
        self.reconnects = 0

    def details(self) -> dict[str, Any]:
        return {"source": f"gpsd {self.source.describe}", "reports": dict(self.decoder.classes),
                "reconnects": self.reconnects}

    def run(self) -> None:
        attempt = 0
        while not self.ctx.stop.is_set():
            try:
                self.source.open()
                self.source.send(WATCH)
            except OSError as exc:
                self.source.close()
                wait = backoff(attempt, self.ctx.settings.retry_max_s)
                self.ctx.set_status("degraded", error=f"gpsd {self.source.describe}: {exc}",
                                    retry_in_s=wait, attempts=attempt + 1)
                log.warning("gpsd %s: %s; retry in %.1f s", self.source.describe, exc, wait)
                attempt += 1
                self.ctx.wait(wait)
                continue
            if attempt:
                self.reconnects += 1
            attempt = 0
            self.ctx.set_status("running")
            try:
                while not self.ctx.stop.is_set():
                    for recv_s, line in self.source.read(0.2):
                        for topic, msg in self.decoder.feed(line, recv_s):
                            self.ctx.emit(topic, msg)
            except OSError as exc:
                self.ctx.set_status("degraded", error=f"gpsd {self.source.describe}: {exc}",
                                    retry_in_s=0.5, attempts=1)
                log.warning("gpsd %s: lost (%s); reconnecting", self.source.describe, exc)
                attempt = 1
                self.ctx.wait(0.5)
            finally:
                self.source.close()
