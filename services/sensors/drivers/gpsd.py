"""gpsd driver: connect to gpsd's JSON socket (``gpsd_host``:``gpsd_port``), ask it to WATCH,
and turn its TPV and ATT reports, and the headings among the raw sentences it relays, into
usv/sensors/gps and usv/sensors/compass (gpsd_decode.py).
A lost connection is retried with back-off and reported as "degraded" on the health message.
gpsd sends nothing while its receivers are silent (or it has none), so a connection without a
line for ``idle_timeout_s`` is asked ``?VERSION;``: answered, gpsd is alive and the driver
reports "degraded" (no reports) until a report comes; unanswered for another
``idle_timeout_s``, the daemon is hung or the link dead, and the connection is reopened.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from typing import Any

from services.sensors.drivers.base import Driver, DriverContext, Reconnector, Spells
from services.sensors.drivers.gpsd_decode import GpsdDecoder
from services.sensors.drivers.line_sources import Silence, TcpSource

log = logging.getLogger(__name__)
# gpsd's replies are up to GPS_JSON_RESPONSE_MAX (10,240 bytes; a 50-satellite SKY is 5,187):
# the NMEA sources' 4,096 bytes cut them; 16 KiB leaves a margin
MAX_REPORT = 16384
PROBE = b"?VERSION;\n"  # any gpsd answers it at once, watching or not
ANSWER = '{"class":"VERSION"'  # the probe's answer (gpsd's compact JSON): not a report


def watch_command(device: str = "") -> bytes:
    """json: the reports; nmea: gpsd's copy of the raw sentences too, for the headings it does
    not report (gpsd 3.22 makes no ATT of HDT/HDG); device: only that receiver's reports and
    sentences (gpsd 3.22 then sends no other's; the relayed sentences carry no device name)."""
    watch: dict[str, Any] = {"enable": True, "json": True, "nmea": True}
    if device:
        watch["device"] = device
    return b"?WATCH=" + json.dumps(watch, separators=(",", ":")).encode() + b";\n"


class GpsdDriver(Driver):
    def __init__(self, ctx: DriverContext) -> None:
        super().__init__(ctx)
        s = ctx.settings
        self.source = TcpSource(f"{s.gpsd_host}:{s.gpsd_port}", idle_timeout_s=s.idle_timeout_s,
                                max_line=MAX_REPORT, stop=ctx.stop)
        self.spells: Counter[str] = Counter()  # "silent": idle_timeout_s without a report,
        # gpsd still answering: spells begun
        self.idle_timeouts = 0  # reopenings: the probe not answered either
        self.decoder = GpsdDecoder("gpsd", ctx.reject, device=s.gpsd_device)
        self.link = Reconnector(ctx, f"gpsd {self.source.describe}")

    def details(self) -> dict[str, Any]:
        return {"source": f"gpsd {self.source.describe}", "reports": dict(self.decoder.classes),
                "reconnects": self.link.reconnects, "reanchors": self.decoder.reanchors,
                "time_jumps": self.decoder.time_jumps,
                "tpv_repeats": self.decoder.repeats, "clamped": self.decoder.clamped,
                "overlong_lines": self.source.overlong, "devices": dict(self.decoder.devices),
                "ignored_devices": dict(self.decoder.ignored_devices),
                "silences": self.silences, "idle_timeouts": self.idle_timeouts}

    @property
    def silences(self) -> int:
        return self.spells["silent"]

    def run(self) -> None:
        s = self.ctx.settings  # consumers first (a replay is not lost on them), not forever
        if self.ctx.wait_for_services(s.lockstep_with, s.lockstep_timeout_s):
            self.link.run(self._open, self._serve, self.source.close)

    def _open(self) -> None:
        self.source.open()
        self.source.send(watch_command(self.ctx.settings.gpsd_device))
        # as the NMEA driver's "reading NMEA from": else the log ends on the last "cannot open"
        log.info("connected to gpsd %s", self.source.describe)

    def _serve(self) -> bool:
        probed = False  # a probe unanswered
        spells = Spells(self.ctx, self.spells)  # "silent": no report for idle_timeout_s
        while not self.ctx.stop.is_set():
            try:
                lines = self.source.read(0.2)
            except Silence:
                if probed:  # not even an answer: hung or cut off; the link reopens
                    self.idle_timeouts += 1
                    raise
                # a live gpsd whose receivers are silent (or that has none) sends nothing too:
                # ask it, rather than reopen every idle_timeout_s for as long as they are
                probed = True
                self.source.send(PROBE)
                self.source.restart_idle()
                spells.begin("silent", f"gpsd {self.source.describe}: no reports for "
                             f"{self.ctx.settings.idle_timeout_s:g} s")
                continue
            probed = probed and not lines
            for recv_s, line in lines:
                if spells.active and not line.startswith(ANSWER):
                    spells.end("silent", f"gpsd {self.source.describe}: reports again")
                for topic, msg in self.decoder.feed(line, recv_s):
                    self.ctx.emit(topic, msg)
                if self.decoder.news:
                    self._log_news()
        return True

    def _log_news(self) -> None:
        """The decoder's news of the line just read (it does no I/O): the device each stream
        follows, each one whose reports are ignored (a second receiver on this gpsd: its fixes
        would interleave with the first's), gpsd's ERROR reports."""
        d = self.decoder
        # the ignored last (sorted is stable), naming the devices followed after the line: a TPV
        # may claim the headings for the device whose fix it had ignored
        news = sorted(d.news, key=lambda n: n[0] == "ignored")
        d.news.clear()
        for kind, what in news:
            if kind == "error":
                log.warning("gpsd says: %s", what)
            elif kind == "ignored":
                log.warning("gpsd: reports of %s ignored (following %s; gpsd_device chooses)",
                            what, ", ".join(sorted(set(d.devices.values()))) or "none")
            else:
                log.info("gpsd: %s from %s", "fixes" if kind == "fix" else "headings", what)
