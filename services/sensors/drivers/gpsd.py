"""gpsd driver: connect to gpsd's JSON socket (``gpsd_host``:``gpsd_port``), ask it to WATCH,
and turn its TPV and ATT reports, and the headings among the raw sentences it relays, into
usv/sensors/gps and usv/sensors/compass (gpsd_decode.py).
A lost connection is retried with back-off and reported as "degraded" on the health message.
"""

from __future__ import annotations

import logging
from typing import Any

from services.sensors.drivers.base import Driver, DriverContext, Reconnector
from services.sensors.drivers.gpsd_decode import GpsdDecoder
from services.sensors.drivers.line_sources import TcpSource

log = logging.getLogger(__name__)
# json: the reports; nmea: gpsd's copy of the raw sentences too, for the headings it does not
# report (gpsd 3.22 makes no ATT of HDT/HDG)
WATCH = b'?WATCH={"enable":true,"json":true,"nmea":true};\n'
# gpsd's replies are up to GPS_JSON_RESPONSE_MAX (10,240 bytes; a 50-satellite SKY is 5,187):
# the NMEA sources' 4,096 bytes cut them; 16 KiB leaves a margin
MAX_REPORT = 16384


class GpsdDriver(Driver):
    def __init__(self, ctx: DriverContext) -> None:
        super().__init__(ctx)
        s = ctx.settings
        self.source = TcpSource(f"{s.gpsd_host}:{s.gpsd_port}", max_line=MAX_REPORT)
        self.decoder = GpsdDecoder("gpsd", ctx.reject)
        self.link = Reconnector(ctx, f"gpsd {self.source.describe}")

    def details(self) -> dict[str, Any]:
        return {"source": f"gpsd {self.source.describe}", "reports": dict(self.decoder.classes),
                "reconnects": self.link.reconnects, "reanchors": self.decoder.reanchors,
                "time_jumps": self.decoder.time_jumps,
                "tpv_repeats": self.decoder.repeats, "clamped": self.decoder.clamped,
                "overlong_lines": self.source.overlong}

    def run(self) -> None:
        s = self.ctx.settings  # consumers first (a replay is not lost on them), not forever
        if self.ctx.wait_for_services(s.lockstep_with, s.lockstep_timeout_s):
            self.link.run(self._open, self._serve, self.source.close)

    def _open(self) -> None:
        self.source.open()
        self.source.send(WATCH)

    def _serve(self) -> bool:
        while not self.ctx.stop.is_set():
            for recv_s, line in self.source.read(0.2):
                for topic, msg in self.decoder.feed(line, recv_s):
                    self.ctx.emit(topic, msg)
        return True
