"""NMEA 0183 driver: sentences from serial, UDP, TCP or a file → usv/sensors/gps and
usv/sensors/compass. Decoding and stamping rules: nmea_decode.py; transports: line_sources.py.

A device or connection that fails, or a serial line or TCP connection silent for
``idle_timeout_s``, is reopened with back-off (0.5 s doubling to ``retry_max_s``); meanwhile
the service reports state "degraded" with the error on its health. A UDP listener has nothing
to reopen: silent for ``idle_timeout_s`` it reports "degraded" until a datagram comes.
The end of a replayed file ends the driver (the service stays up, idle).
"""

from __future__ import annotations

import datetime as dt
import logging
import time
from collections import Counter, deque
from typing import Any

from services.sensors.drivers.base import Driver, DriverContext, Reconnector, Spells
from services.sensors.drivers.line_sources import FileSource, Silence, UdpSource, make_source
from services.sensors.drivers.nmea_decode import NmeaDecoder

log = logging.getLogger(__name__)
READ_TIMEOUT_S = 0.2  # longest a read blocks before the stop event is checked


class NmeaDriver(Driver):
    def __init__(self, ctx: DriverContext) -> None:
        super().__init__(ctx)
        s = ctx.settings
        if s.replay_speed < 0:
            raise ValueError("replay_speed must be >= 0 (0 = as fast as possible)")
        fallback = dt.date.fromisoformat(s.nmea_date) if s.nmea_date else None
        if s.idle_timeout_s < 0:
            raise ValueError("idle_timeout_s must be >= 0 (0 = no limit)")
        self.source = make_source(s.nmea_source, baud=s.nmea_baud, replay_speed=s.replay_speed,
                                  stop=ctx.stop, idle_timeout_s=s.idle_timeout_s)
        self.decoder = NmeaDecoder("nmea", ctx.reject, fallback_date=fallback,
                                   date_wait_s=s.date_wait_s)
        self.lines = 0
        self.link = Reconnector(ctx, self.source.describe)
        self.finished = False
        self._reanchors_logged = 0
        self.idle_timeouts = 0  # reopenings because the source sent nothing for too long
        self.spells: Counter[str] = Counter()  # "silent" (a UDP source's: reported degraded,
        # nothing to reopen), "garbled" (below): spells begun
        self._silence_s = s.idle_timeout_s if isinstance(self.source, UdpSource) else 0.0
        # lines that arrive but none a sentence (a wrong baud rate, another protocol): degraded
        # after this long, not "running" while every line is refused; live sources only
        self._garble_s = 0.0 if isinstance(self.source, FileSource) else s.idle_timeout_s
        # lines read, not yet decoded: kept over a restart after a crash (the service calls
        # run() again), so a file replay loses none but the line it crashed on
        self._pending: deque[tuple[float, str]] = deque()

    def details(self) -> dict[str, Any]:
        d = self.decoder
        return {"source": self.source.describe, "lines": self.lines, "sentences": d.sentences,
                "ignored": dict(d.ignored.most_common(10)), "late_sentences": d.late,
                "unreported_cycles": d.unreported, "cycle_enders": d.cycle_enders,
                "headings_clamped": d.clamped, "date_fallback": d.date_is_fallback,
                "reanchors": d.reanchors, "time_jumps": d.time_jumps,
                "resynced_lines": d.resynced, "overlong_lines": self.source.overlong,
                "reconnects": self.link.reconnects, "idle_timeouts": self.idle_timeouts,
                "silences": self.silences, "garbled": self.garbled, "finished": self.finished}

    @property
    def silences(self) -> int:
        return self.spells["silent"]

    @property
    def garbled(self) -> int:
        return self.spells["garbled"]

    def _emit_all(self, out: list) -> None:
        for topic, msg in out:
            self.ctx.emit(topic, msg)
        if self.decoder.reanchors != self._reanchors_logged:  # the decoder does no I/O
            self._reanchors_logged = self.decoder.reanchors
            log.warning("%s: fix times re-anchored (%s)", self.source.describe,
                        self.decoder.last_reanchor)

    def run(self) -> None:
        s = self.ctx.settings  # consumers first (a replay is not lost on them), not forever
        if self.ctx.wait_for_services(s.lockstep_with, s.lockstep_timeout_s):
            self.link.run(self._open, self._serve, self.source.close, (OSError, ValueError))

    def _open(self) -> None:
        self.source.open()
        log.info("reading NMEA from %s", self.source.describe)

    def _serve(self) -> bool:
        try:
            self._read_until_stop()
        except Silence:
            self.idle_timeouts += 1
            raise  # an OSError: the link reports degraded and reopens
        except EOFError:
            self._emit_all(self.decoder.flush())
            self.finished = True
            log.info("%s: end of file after %d lines", self.source.describe, self.lines)
        return True

    def _read_until_stop(self) -> None:
        # wall time: this is about a live link
        last = valid_t = time.monotonic()
        spells = Spells(self.ctx, self.spells)
        sentences, lines_then = self._valid(), self.lines
        where = self.source.describe
        while not self.ctx.stop.is_set():
            if self._pending:
                self._decode_pending()
                continue
            now = time.monotonic()
            if self._valid() != sentences:
                sentences, lines_then, valid_t = self._valid(), self.lines, now
                if spells.active:  # the note is built only when a spell may end
                    spells.end("garbled", f"{where}: valid sentences again")
            elif (self._garble_s > 0 and self.lines > lines_then
                    and now - valid_t > self._garble_s and now - last < self._garble_s
                    and "garbled" not in spells.active):  # lines come, none a sentence
                spells.begin("garbled", f"{where}: lines arrive but no valid NMEA sentence for "
                             f"{self._garble_s:g} s (a wrong baud rate, or not NMEA?)")
            lines = self.source.read(READ_TIMEOUT_S)
            self._pending.extend(lines)
            if lines:
                last = time.monotonic()
                if spells.active:
                    spells.end("silent", f"{where}: data again")
            elif (self._silence_s > 0 and time.monotonic() - last > self._silence_s
                    and "silent" not in spells.active):
                spells.begin("silent", f"{where}: no data for {self._silence_s:g} s")

    def _valid(self) -> int:
        """Sentences read whole (checksum right), used or of a type we do not use (AIS too)."""
        return self.decoder.sentences + self.decoder.ignored.total()

    def _decode_pending(self) -> None:
        while self._pending and not self.ctx.stop.is_set():
            # off the queue before decoding: a line that crashed the driver is not fed again
            recv_s, line = self._pending.popleft()
            self.lines += 1
            self._emit_all(self.decoder.feed(line, recv_s))
