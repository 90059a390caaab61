"""NMEA 0183 sentences → gps_fix and compass_heading messages. Pure: lines and their receive
times in, messages out; parsing by pynmea2, checksums required.

Position: RMC, GGA, GLL (+ VTG for speed/course, GST for accuracy), any talker id, assembled
into one fix per receiver cycle by gpsd's rule (docs/sensors.md, "One fix per receiver cycle"):
a cycle starts at a GGA/GLL/RMC/ZDA whose time of day differs from the previous one's (a void
RMC's time does not count); the timed sentence before that becomes a cycle ender (not when a
GLL starts the cycle); gpsd reports the cycle at each ender and on each sentence after one up to
the next timed sentence, and the fix is the cycle as of its last such report. That point is
learned from the previous cycle; the fix goes out there, or when the cycle closes. A cycle
with no report is dropped (``unreported``); sentences after the fix is out are ``late``. Within
a cycle a later sentence's field wins, and a sentence saying "no fix" voids the cycle. Heading:
HDT, THS (true), HDG, HDM (magnetic); a magnetic heading without its own variation gets the
latest valid RMC's.

Stamping (docs/sensors.md, "Stamping"):
- a fix is stamped with its own UTC time (time of day of the sentences + the date of the latest
  RMC/ZDA; rolled over at midnight, judged against the latest time of day seen). No date yet:
  the fix is skipped until ``date_wait_s`` of NMEA time have passed, then the fallback date is
  used (``fallback_date``, else the host's UTC date).
- a sentence that carries no time (HDG, HDM, HDT, THS, VTG) is stamped T + (r - r_T): T the
  UTC time of the latest timed sentence, r and r_T the receive times (source clock) of this
  sentence and of that one. Before the first timed sentence with a date it is skipped.
- stamps on each topic strictly increase: a fix that would go back is rejected; a heading that
  would (receive-time jitter) is moved to 1 microsecond after the previous one and counted;
  except that a run of fixes behind the last one re-anchors both (``reanchors``, reanchor.py).

Rejected inputs (bus.stats.reject reasons) are reported through the ``reject`` callback.
"""

from __future__ import annotations

import datetime as dt
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import pynmea2

from schemas.registry import COMPASS, GPS, Topic
from services.sensors.drivers.reanchor import CYCLE_TOLERANCE_S, JumpCheck, Reanchor, iso
from usv.geo import wrap360

KNOT_MPS = 1852.0 / 3600.0
# Limits of the fields both decoders (NMEA, gpsd) take; a value beyond is corrupt, not wrapped:
MAX_SPEED_MPS = 100.0  # a speed over ground above this (194 kn) is a corrupt field, not a boat
MAX_VARIATION_DEG = 180.0  # magnetic variation (and HDG deviation), east or west
MAX_SATS = 255  # satellites used: some 150 GNSS satellites orbit; 10**30 made the fix unpackable
_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
POSITION_TYPES = ("RMC", "GGA", "GLL")
HEADING_TYPES = ("HDT", "THS", "HDG", "HDM")
# dates taken from RMC/ZDA; outside: rejected (GPS time starts 1980; 2100 is far enough)
DATE_RANGE = (dt.date(1980, 1, 1), dt.date(2100, 12, 31))

Reject = Callable[[str, str], None]


class THS(pynmea2.TalkerSentence):
    """True heading and status (NMEA 0183 v4; dual-antenna receivers), which pynmea2 lacks.
    Defining the class registers it with pynmea2's parser (its extension mechanism)."""

    fields = (("Heading", "heading", float), ("Mode indicator", "status"))


def _f(v: object) -> float | None:
    """A numeric field, or None when empty or not a finite number ("nan", "inf")."""
    if v is None or v == "":
        return None
    try:
        x = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _minutes(field: object) -> float:
    """The minutes of an NMEA ``(d)ddmm.mmmm`` latitude or longitude field."""
    x = abs(float(field))  # type: ignore[arg-type]
    return x - 100.0 * (x // 100.0)


def _source(base: str, talker: str) -> str:
    """Sensor id: the driver name and the talker id, e.g. "nmea.GP", "nmea.SD"."""
    return f"{base}.{talker}" if talker else base


def angle_ok(deg: float) -> bool:
    """A heading or course in [0, 360] (the fields are 0-359.9; some compasses say 360 for
    north), give or take a float's rounding (a gpsd track of -1e-17 is 0)."""
    return -1e-9 <= deg <= 360.0 + 1e-9


def speed_or_none(mps: float, where: str, reject: Reject, driver: str) -> float | None:
    """A speed over ground, or None (counted as ``<driver>: implausible speed``) when negative
    or above MAX_SPEED_MPS: its fix keeps its position, not a corrupt speed."""
    if 0.0 <= mps <= MAX_SPEED_MPS:
        return mps
    reject(f"{driver}: implausible speed", f"{where} speed {mps:.3g} m/s not used")
    return None


def course_or_none(deg: float, where: str, reject: Reject, driver: str) -> float | None:
    """A course over ground (wrapped to [0, 360)), or None (counted) when not ``angle_ok``."""
    if angle_ok(deg):
        return wrap360(deg)
    reject(f"{driver}: implausible course", f"{where} course {deg:g} not used")
    return None


def sats_or_none(raw: object, where: str, reject: Reject, driver: str) -> int | None:
    """A count of satellites used (an int, or a field of digits) up to MAX_SATS; None when
    absent, or (counted as ``<driver>: bad satellites``) when not such a count (-1, "x", 7.5):
    its fix keeps its position (gps_fix's num_sats >= 0 refused the whole fix)."""
    if raw is None or raw == "":
        return None
    n = raw if isinstance(raw, int) and not isinstance(raw, bool) else None
    if isinstance(raw, str) and raw.strip().isascii() and raw.strip().isdigit():
        n = int(raw)
    if n is not None and 0 <= n <= MAX_SATS:
        return n
    reject(f"{driver}: bad satellites", f"{where} satellites {str(raw)[:20]!r} not used")
    return None


def hdop_or_none(raw: object, where: str, reject: Reject, driver: str) -> float | None:
    """An HDOP (a finite number >= 0, or a field of one); None when absent, or (counted as
    ``<driver>: bad hdop``) when not such a number."""
    if raw is None or raw == "":
        return None
    x = None if isinstance(raw, bool) else _f(raw)
    if x is not None and x >= 0:
        return x
    reject(f"{driver}: bad hdop", f"{where} hdop {str(raw)[:20]!r} not used")
    return None


def check_heading(h: float, where: str) -> None:
    """Raise NoHeading("heading out of range") for a heading not ``angle_ok``."""
    if not angle_ok(h):
        raise NoHeading("heading out of range", f"{where} heading {h:g}")


class NoHeading(Exception):
    """A heading sentence that gives no heading: ``what`` names the rejection."""

    def __init__(self, what: str, why: str) -> None:
        super().__init__(f"{what}: {why}")
        self.what, self.why = what, why


def heading_of(st: str, m: pynmea2.NMEASentence) -> tuple[float, str, float | None]:
    """An HDT/THS/HDG/HDM sentence → (heading deg, "true" | "magnetic", its own variation deg
    east or None); HDG's deviation is applied. Raises NoHeading."""
    h = _f(m.heading)
    if h is None:
        raise NoHeading("empty heading", f"{st} without a value")
    check_heading(h, st)
    variation: float | None = None
    if st == "HDG":
        dev, var = _f(m.deviation), _f(m.variation)
        for name, v in (("deviation", dev), ("variation", var)):
            if v is not None and not 0.0 <= v <= MAX_VARIATION_DEG:  # magnitudes: E/W sign
                raise NoHeading("heading out of range", f"HDG {name} {v:g}")
        if dev is not None:
            h += dev if (m.dev_dir or "E") == "E" else -dev
        if var is not None:
            variation = var if (m.var_dir or "E") == "E" else -var
        return h, "magnetic", variation
    if st == "HDM":
        return h, "magnetic", None
    if st == "THS" and getattr(m, "status", "A") not in ("A", "E"):
        raise NoHeading("heading not valid", f"THS status {m.status}")
    return h, "true", None


def untimed_stamp_ns(time_ref: tuple[int, float], recv_s: float, last_ns: int
                     ) -> tuple[int, bool]:
    """(stamp, moved) of a heading without a time of its own: the reference time plus the
    receive time since it, moved 1 µs past ``last_ns`` if not after it (receive-time jitter:
    two sentences read at once share a receive time). Shared with the gpsd decoder."""
    ns = time_ref[0] + int(round(max(0.0, recv_s - time_ref[1]) * 1e9))
    return (ns, False) if ns > last_ns else (last_ns + 1000, True)


def compass_msg(ns: int, source: str, heading: float, reference: str,
                variation: float | None) -> tuple[Topic, dict]:
    return (COMPASS, {"stamp_ns": ns, "source": source, "heading_deg": wrap360(heading),
                      "reference": reference, "variation_deg": variation, "accuracy_deg": None})


def _tod_s(t: dt.time) -> float:
    return t.hour * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6


@dataclass
class _Epoch:
    tod_s: float
    types: set[str] = field(default_factory=set)
    lat: float | None = None
    lon: float | None = None
    alt: float | None = None
    quality: int | None = None
    sats: int | None = None
    hdop: float | None = None
    speed: float | None = None
    course: float | None = None
    accuracy: float | None = None
    void: str | None = None  # why this epoch has no usable fix
    jumped: str = ""  # its time is off the time base, not (yet) confirmed: why
    moved: bool = False  # its time confirmed a jump: the time base moved here
    talker: str = ""  # talker id of the sentence the position came from


class NmeaDecoder:
    def __init__(self, source: str = "nmea", reject: Reject | None = None, *,
                 fallback_date: dt.date | None = None, date_wait_s: float = 3.0,
                 require_checksum: bool = True) -> None:
        self.source = source
        self._reject = reject or (lambda what, why: None)
        self.fallback_date = fallback_date
        self.date_wait_s = date_wait_s
        self.require_checksum = require_checksum
        self.date: dt.date | None = None
        self.date_is_fallback = False
        self.variation: float | None = None  # magnetic variation of the latest valid RMC, deg E
        self._first_tod: float | None = None
        self._max_tod: float | None = None  # latest time of day seen on the current date
        # the reporting cycle (docs/sensors.md, "One fix per receiver cycle")
        self._cycle_tod: float | None = None  # time of day of the cycle in progress
        self._epoch: _Epoch | None = None  # what the cycle's sentences say so far
        self._snap: _Epoch | None = None  # the cycle as of gpsd's latest report of it
        self._published = False  # this cycle's fix is out: later sentences of it are late
        self._seq: list[tuple[str, bool]] = []  # (type, marks the time) of the cycle's sentences
        self._counts: Counter[str] = Counter()  # occurrences per type in the cycle
        self._chain = False  # at or after an ender, before the next timed sentence
        self._enders: set[str] = set()  # sentence types that end a cycle (learned, as gpsd)
        self._last_timed: str | None = None  # type of the last sentence that marked a time
        self._trigger: tuple[str, int] | None = None  # where this cycle's last report falls
        self._time_ref: tuple[int, float] | None = None  # (stamp ns, receive s) of last timed
        self._time_ref_is_host = False  # no timed sentence in the stream: host clock base
        self._jumps = JumpCheck()  # timed sentences off the time base (reanchor.py)
        self._first_recv: float | None = None
        self._last_stamp: dict[str, int] = {}
        self._reanchor = Reanchor()  # a run of fixes behind the last one (reanchor.py)
        self.last_reanchor = ""  # "from -> to" of the latest (for the driver's log)
        self.ignored: Counter[str] = Counter()  # valid sentences we have no use for, per type
        self.clamped = 0  # headings moved forward to keep stamps increasing
        self.late = 0  # sentences of a cycle already published, or of none
        self.unreported = 0  # cycles with a position that gpsd would not report: dropped
        self.sentences = 0
        self.resynced = 0  # lines with junk ahead of their sentence, skipped

    # --- entry points ------------------------------------------------------------------------
    def feed(self, line: str, recv_s: float) -> list[tuple[Topic, dict]]:
        line = line.strip()
        if not line:
            return []
        # binary (UBX, a multiplexer's framing) ahead of a sentence on the same line: start at
        # the last $ or !, as gpsd does. A clean printable line is left whole: some talkers
        # send $ inside a sentence, under a checksum that covers it (gofree-merrimac.log)
        clean = line[0] in "$!" and line.isascii() and line.isprintable()
        start = -1 if clean else max(line.rfind("$"), line.rfind("!"))
        if start > 0:
            line = line[start:]
            self.resynced += 1
        if line.startswith("!"):  # AIS and other encapsulated data: not ours
            self.ignored["!" + line[1:6]] += 1
            return []
        if not line.startswith("$"):
            self._reject("nmea: not a sentence", repr(line[:40]))
            return []
        if "*" not in line and not self.require_checksum:
            check = False
        else:
            check = True
        try:
            msg = pynmea2.parse(line, check=check)
        except pynmea2.SentenceTypeError:  # checksum was fine; a type we do not use
            self.ignored[line[3:6] if len(line) > 6 else line] += 1
            return []
        except pynmea2.ChecksumError as exc:
            self._reject("nmea: bad or missing checksum", f"{line[:40]!r}: {exc.args[0]}")
            return []
        except Exception as exc:  # pynmea2 raises what its field parsers do: any bad line
            # is a counted rejection, never a driver crash (a restart would cost the stream)
            self._reject("nmea: corrupt sentence", f"{line[:40]!r}: {exc!r}")
            return []
        self.sentences += 1
        st = getattr(msg, "sentence_type", "")
        try:
            if st in POSITION_TYPES or st in ("ZDA", "GST"):
                return self._timed(st, msg, recv_s)
            if st == "VTG":
                return self._vtg(msg)
            if st in HEADING_TYPES:
                return self._heading(st, msg, recv_s)
        except Exception as exc:  # e.g. OverflowError of a 20-digit ZDA year: as above
            self._reject(f"nmea: corrupt {st}", f"{line[:40]!r}: {exc!r}")
            return []
        self.ignored[st or "proprietary"] += 1
        return []

    @property
    def cycle_enders(self) -> list[str]:
        """The sentence types learned to end the receiver's cycle (health)."""
        return sorted(self._enders)

    def flush(self) -> list[tuple[Topic, dict]]:
        """End of input: publish the cycle in progress if gpsd would have reported it."""
        return self._close(bool(self._enders))

    # --- time --------------------------------------------------------------------------------
    def _stamp_ns(self, tod_s: float) -> int | None:
        if self.date is None:
            return None
        day = self.date
        if self._max_tod is not None and tod_s > self._max_tod + 43200:
            day -= dt.timedelta(days=1)  # a late sentence from before midnight
        d = dt.datetime.combine(day, dt.time(), tzinfo=dt.UTC)
        return int(round((d - _EPOCH).total_seconds() * 1e9 + tod_s * 1e9))

    def _see_tod(self, tod_s: float) -> None:
        if self._first_tod is None:
            self._first_tod = tod_s
        # midnight is judged against the latest time seen, not the last one: a late sentence
        # from before midnight must not make the next one roll the date over a second time
        if self._max_tod is None:
            self._max_tod = tod_s
        elif tod_s < self._max_tod - 43200:
            if self.date:
                self.date += dt.timedelta(days=1)  # past midnight UTC
            self._max_tod = tod_s
        elif tod_s <= self._max_tod + 43200:  # (else: from the previous day, late)
            self._max_tod = max(self._max_tod, tod_s)
        if self.date is None and (tod_s - self._first_tod) % 86400 >= self.date_wait_s:
            self.date = self.fallback_date or dt.datetime.now(dt.UTC).date()
            self.date_is_fallback = True

    def _set_date(self, d: dt.date, tod_s: float) -> None:
        if d != self.date:
            self._max_tod = tod_s  # the sentence's own date: its time is that day's latest
        self.date, self.date_is_fallback = d, False

    # --- position: gpsd's reporting cycle ----------------------------------------------------
    def _timed(self, st: str, m: pynmea2.NMEASentence, recv_s: float) -> list:
        t = getattr(m, "timestamp", None)
        if not isinstance(t, dt.time):
            self._reject(f"nmea: {st} without time", str(m)[:40])
            return []
        tod = _tod_s(t)
        if st == "RMC" and m.status != "A":
            # a void RMC's time and date are not trusted (receivers send their RTC's there): it
            # neither starts a cycle nor dates one; it voids the cycle in progress (and, after
            # an ender, is in gpsd's report like any untimed sentence)
            self._void("RMC status void")
            return self._after(st, False) if self._epoch is not None else []
        if st == "RMC":
            var = _f(m.mag_variation)
            if var is not None and 0.0 <= var <= MAX_VARIATION_DEG:  # kept for headings that
                # carry none (HDM, most HDG); a magnitude beyond 180 is a corrupt field
                self.variation = var if (m.mag_var_dir or "E") == "E" else -var
        date = self._zda_date(m) if st == "ZDA" else getattr(m, "datestamp", None)
        if isinstance(date, dt.date) and not DATE_RANGE[0] <= date <= DATE_RANGE[1]:
            # a receiver's garbage date (a bad RTC, a bit flip behind a good checksum) would
            # stamp everything after it decades away: not a date we take
            self._reject("nmea: implausible date", f"{st} date {date.isoformat()}")
            date = None
        # which sentences mark the cycle's time: ZDA only with a usable date (as in gpsd)
        marks = st in ("RMC", "GGA", "GLL") or (st == "ZDA" and date is not None)
        out: list[tuple[Topic, dict]] = []
        if marks and (self._cycle_tod is None or abs(tod - self._cycle_tod) > CYCLE_TOLERANCE_S):
            out += self._new_cycle(st, tod)  # closes the previous cycle on its own date
        self._see_tod(tod)  # midnight rollover first: a date the sentence carries overrides it
        if st in ("ZDA", "RMC") and isinstance(date, dt.date):
            self._set_date(date, tod)
        ns = self._stamp_ns(tod)
        if ns is not None:
            if self._time_ref_is_host:  # a real time base replaces the host clock's
                self._last_stamp.pop(COMPASS.name, None)
                self._time_ref_is_host = False
                self._time_ref = (ns, recv_s)
            else:
                off, moved = self._jumps.check(self._time_ref, ns, recv_s)
                if off is None:
                    self._time_ref = (ns, recv_s)  # headings are stamped from here
                    if moved:  # a confirmed jump: headings follow it
                        self._last_stamp.pop(COMPASS.name, None)
                if marks and self._epoch is not None:
                    if off is not None:
                        self._epoch.jumped = off
                    if moved:
                        self._epoch.moved = True
        if marks:
            self._last_timed = st
        ep = self._epoch
        if ep is None or (st == "GST" and abs(tod - ep.tod_s) > CYCLE_TOLERANCE_S):
            self.late += st != "ZDA"  # GST of another cycle; a sentence before any cycle
            return out
        if st == "GST":
            slat, slon = _f(m.std_dev_latitude), _f(m.std_dev_longitude)
            if slat and slon and slat > 0 and slon > 0:
                self._merge(ep, st, lambda e: setattr(e, "accuracy",
                                                      ((slat * slat + slon * slon) / 2) ** 0.5))
        elif st == "ZDA":
            self._merge(ep, st, None)
        else:
            self._merge(ep, st, lambda e: self._position(st, m, e))
        return out + self._after(st, marks)

    def _zda_date(self, m: pynmea2.NMEASentence) -> dt.date | None:
        if not (m.day and m.month and m.year):
            return None
        year = int(m.year)
        year += 2000 if year < 100 else 0  # some talkers send a two-digit year
        return dt.date(year, int(m.month), int(m.day))

    def _new_cycle(self, st: str, tod: float) -> list[tuple[Topic, dict]]:
        """A timed sentence with a new time of day starts a cycle. The timed sentence before it
        becomes a cycle ender, unless this one is a GLL (gpsd: GLL continues a cycle, some
        receivers stamp it apart from the rest)."""
        had_enders = bool(self._enders)
        if self._last_timed is not None and st != "GLL":
            self._enders.add(self._last_timed)
        out = self._close(had_enders)
        self._trigger = self._last_report_point(self._seq)
        self._epoch, self._snap, self._published = _Epoch(tod), None, False
        self._seq, self._counts, self._chain = [], Counter(), False
        self._cycle_tod = tod
        return out

    def _merge(self, ep: _Epoch, st: str, apply: Callable[[_Epoch], None] | None) -> None:
        """Apply a sentence to the cycle, unless the cycle's fix is out (then it is late)."""
        if self._published:
            self.late += 1
        else:
            ep.types.add(st)
            if apply is not None:
                apply(ep)

    def _after(self, st: str, marks: bool) -> list[tuple[Topic, dict]]:
        """gpsd reports the cycle at each ender and on every sentence after it up to the next
        timed one; its last report of the cycle is what it shows for that second. We snapshot
        the cycle at those points and publish the snapshot at the point where the previous
        cycle's last report was (learned), else at the first, else when the cycle closes."""
        self._seq.append((st, marks))
        self._counts[st] += 1
        if marks:
            self._chain = st in self._enders
        if not self._chain or self._published or self._epoch is None:
            return []
        self._snap = replace(self._epoch, types=set(self._epoch.types))
        # no learned point (the previous cycle had no report): the first report is the guess
        point = self._trigger in (None, (st, self._counts[st]))
        if point and self._snap.lat is not None:
            self._published = True
            return self._emit(self._snap)
        return []

    def _last_report_point(self, seq: list[tuple[str, bool]]) -> tuple[str, int] | None:
        """Where in a cycle like ``seq`` gpsd's last report falls, with the enders known now:
        the last fix sentence at or after an ender and before the next timed sentence, as
        (type, occurrence). None if no ender occurs in ``seq``."""
        chain, point, counts = False, None, Counter[str]()
        for st, marks in seq:
            counts[st] += 1
            if marks:
                chain = st in self._enders
            if chain:
                point = (st, counts[st])
        return point

    def _close(self, had_enders: bool) -> list[tuple[Topic, dict]]:
        """The cycle in progress ends: publish what gpsd last reported of it, if not yet done.
        A cycle with no report is dropped, as gpsd drops it (``unreported``); before any
        ender is known (the first cycle) the whole cycle is published."""
        ep, self._epoch = self._epoch, None
        if ep is None or self._published:
            return []
        self._published = True
        fix = self._snap if self._snap is not None else (ep if not had_enders else None)
        if fix is None:
            if ep.lat is not None:
                self.unreported += 1
                return []
            fix = ep
        if fix.lat is None or fix.lon is None:
            if fix.types & set(POSITION_TYPES) or fix.void:
                self._reject("nmea: no fix", fix.void or "empty position fields")
            return []
        return self._emit(fix)

    def _void(self, why: str) -> list[tuple[Topic, dict]]:
        """A sentence saying there is no fix voids the open cycle (a later sentence wins, as
        in gpsd); with no open cycle it is a rejection of its own."""
        ep = self._epoch
        if ep is None or self._published:
            self._reject("nmea: no fix", why)
        else:
            ep.lat = ep.lon = None
            ep.void = ep.void or why
        return []

    def _position(self, st: str, m: pynmea2.NMEASentence, ep: _Epoch) -> None:
        if st == "GLL" and getattr(m, "status", "A") != "A":
            self._void("GLL status void")
            return
        if st == "GGA":
            q = int(m.gps_qual) if str(m.gps_qual).strip() not in ("", "None") else 0
            if q == 0:
                self._void("GGA quality 0")
                return
            ep.quality = q
            ep.sats = sats_or_none(m.num_sats, "GGA", self._reject, "nmea")
            ep.hdop = hdop_or_none(m.horizontal_dil, "GGA", self._reject, "nmea")
            ep.alt = _f(m.altitude)
        if not (m.lat and m.lat_dir and m.lon and m.lon_dir):
            self._void(f"{st} without position")
            return
        lat, lon = float(m.latitude), float(m.longitude)
        minutes = max(_minutes(m.lat), _minutes(m.lon))  # pynmea2 takes 99.9' as 1.665 deg
        if not (-90 <= lat <= 90 and -180 <= lon <= 180) or not minutes < 60.0:
            self._void(f"{st} position out of range")
            return
        ep.lat, ep.lon, ep.talker = lat, lon, getattr(m, "talker", "")
        if st == "RMC":
            sog, cog = _f(m.spd_over_grnd), _f(m.true_course)
            if sog is not None:
                ep.speed = speed_or_none(sog * KNOT_MPS, "RMC", self._reject, "nmea")
            if cog is not None:
                ep.course = course_or_none(cog, "RMC", self._reject, "nmea")

    def _vtg(self, m: pynmea2.NMEASentence) -> list[tuple[Topic, dict]]:
        ep = self._epoch
        if ep is None:
            self.late += 1
            return []

        def apply(e: _Epoch) -> None:
            kn, kmh, cog = (_f(m.spd_over_grnd_kts), _f(m.spd_over_grnd_kmph),
                            _f(m.true_track))
            if kn is not None:
                e.speed = speed_or_none(kn * KNOT_MPS, "VTG", self._reject, "nmea")
            elif kmh is not None:
                e.speed = speed_or_none(kmh / 3.6, "VTG", self._reject, "nmea")
            if cog is not None:
                e.course = course_or_none(cog, "VTG", self._reject, "nmea")

        self._merge(ep, "VTG", apply)
        return self._after("VTG", False)

    @property
    def time_jumps(self) -> int:
        """Timed sentences off the time base: a jump, or one confirming it."""
        return self._jumps.count

    @property
    def reanchors(self) -> int:
        """Times the fix stamps were re-anchored after a jump."""
        return self._reanchor.count

    def _emit(self, ep: _Epoch) -> list[tuple[Topic, dict]]:
        ns = self._stamp_ns(ep.tod_s)
        if ns is None:
            self._reject("nmea: no date yet", f"fix at {ep.tod_s:.0f} s of day skipped")
            return []
        if ep.jumped:
            self._reject("nmea: time jump", f"fix at {iso(ns)}: {ep.jumped}")
            return []
        last = self._last_stamp.get(GPS.name, -1)
        if ns <= last:
            if ep.moved:  # a confirmed jump back: no need for the re-anchoring's 5 fixes
                self._reanchor.confirmed()
            elif not self._reanchor.behind(ns):
                self._reject("gps_fix: time went backwards", f"fix at {ep.tod_s:.3f} s of day")
                return []
            self.last_reanchor = f"{iso(last)} -> {iso(ns)}"
            self._last_stamp.pop(COMPASS.name, None)  # headings were held at the wrong time too
        else:
            self._reanchor.ahead()
        self._last_stamp[GPS.name] = ns
        speed = ep.speed if ep.speed is not None and ep.speed >= 0 else None
        msg = {"stamp_ns": ns, "source": _source(self.source, ep.talker),
               "lat_deg": ep.lat, "lon_deg": ep.lon,
               "alt_m": ep.alt, "fix_quality": ep.quality if ep.quality in range(1, 9) else 1,
               "num_sats": ep.sats, "hdop": ep.hdop,
               "accuracy_m": ep.accuracy, "speed_mps": speed,
               "course_deg": ep.course if ep.course is None or ep.course < 360 else 0.0}
        return [(GPS, msg)]

    # --- heading -----------------------------------------------------------------------------
    def _heading(self, st: str, m: pynmea2.NMEASentence, recv_s: float) -> list:
        try:
            h, reference, variation = heading_of(st, m)
        except NoHeading as exc:
            self._reject(f"nmea: {exc.what}", exc.why)
            return []
        if reference == "magnetic" and variation is None:
            variation = self.variation  # fusion needs it to make the heading true
        if self._time_ref is None:
            if self._first_recv is None:
                self._first_recv = recv_s
            if recv_s - self._first_recv < self.date_wait_s:
                self._reject("nmea: heading before any time", f"{st} skipped")
                return []
            # a heading-only stream: its time base is the fallback date's midnight, else the
            # host's UTC clock, at this sentence
            if self.fallback_date is not None:
                base = dt.datetime.combine(self.fallback_date, dt.time(), tzinfo=dt.UTC)
            else:
                base = dt.datetime.now(dt.UTC)
            self._time_ref = (int((base - _EPOCH).total_seconds() * 1e9), recv_s)
            self._time_ref_is_host = True
        ns, moved = untimed_stamp_ns(self._time_ref, recv_s,
                                     self._last_stamp.get(COMPASS.name, -1))
        self.clamped += moved
        self._last_stamp[COMPASS.name] = ns
        return [compass_msg(ns, _source(self.source, m.talker), h, reference, variation)]


def time_of_day_s(line: str) -> float | None:
    """UTC seconds of day a sentence carries (GGA, RMC, GLL, ZDA, GST), else None. Used to
    give the lines of a recorded log their receive times; no checksum or validity checks."""
    try:
        m = pynmea2.parse(line.strip().split("*")[0], check=False)
    except (pynmea2.ParseError, ValueError, TypeError, AttributeError):
        return None
    if getattr(m, "sentence_type", "") not in POSITION_TYPES + ("ZDA", "GST"):
        return None
    try:
        t = m.timestamp
    except (ValueError, TypeError, AttributeError):
        return None
    return _tod_s(t) if isinstance(t, dt.time) else None
