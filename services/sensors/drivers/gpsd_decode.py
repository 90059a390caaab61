"""gpsd JSON reports → gps_fix and compass_heading messages. Pure: lines in, messages out.

TPV (mode 2 or 3) → a fix stamped with its ``time``. gpsd reports a TPV after several sentences
of one receiver cycle, all with the cycle's time (gpsd 3.22 sends ~17 a second for the B&G log):
the first of a time gives the fix, at once (not a cycle later; it may lack what later
sentences add, e.g. GGA's altitude); the rest are counted (``repeats``), neither fixes nor
rejections, and do not count towards re-anchoring. Accuracy: gpsd's epx/epy are 95%
estimates, so accuracy_m = rms(epx, epy) / 1.96; with only eph (2-D, 95%), eph / 2.45. hdop and
num_sats come from the latest SKY report (``uSat``, else the satellites marked ``used``).
ATT (or TPV in gpsd versions that carry it) ``heading`` → a true heading; ``mheading`` → a
magnetic one, with the report's ``magvar``, else the latest TPV's. gpsd 3.22 makes no ATT of an
NMEA compass's HDT/HDG, so the driver also asks for gpsd's copy of the raw sentences and takes
HDT/THS/HDG/HDM from them (nmea_decode.heading_of), until gpsd reports a heading of its own
(ATT or TPV).
A heading without ``time`` (ATT, NMEA) is stamped like an untimed NMEA sentence: the latest TPV
time plus the receive time since it (docs/sensors.md, "Stamping"); one not after the previous
heading is moved 1 µs past it (``clamped``), as in the NMEA decoder.
A relayed sentence behind an NMEA 4 tag block is read without it (the block's time is not used).
Several receivers on one gpsd: fixes follow one device (a TPV's, SKY's or ATT's ``device``),
headings one device: ``device`` if given, else the first that reports a fix (a heading); the
other devices' reports are ignored, counted per device (``ignored_devices``), so their fixes,
SKY data and headings never interleave in one stream. Reports without a ``device`` are taken.
Other classes (VERSION, DEVICES, WATCH, ...) are ignored; bad JSON is rejected.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections import Counter
from collections.abc import Callable
from typing import Literal

import pynmea2

from schemas.registry import COMPASS, GPS, Topic
from services.sensors.drivers.nmea_decode import (
    HEADING_TYPES,
    MAX_VARIATION_DEG,
    NoHeading,
    check_heading,
    compass_msg,
    course_or_none,
    hdop_or_none,
    heading_of,
    sats_or_none,
    speed_or_none,
    untimed_stamp_ns,
)
from services.sensors.drivers.reanchor import JumpCheck, Reanchor, iso

Reject = Callable[[str, str], None]
# once-a-run events, as the decoder meets them (it does no I/O; the driver logs them):
# ("fix" | "heading", device) the device a stream follows; ("ignored", device) the first report
# of a device not followed; ("error", message) a gpsd ERROR unlike the one before it
Stream = Literal["fix", "heading"]
News = tuple[Stream | Literal["ignored", "error"], str]
# gpsd TPV "status" (gps.h STATUS_*) → GGA fix quality of the gps_fix schema: FIX 1 → GPS,
# DGPS_FIX 2 → DGPS, RTK_FIX 3 → RTK fixed, RTK_FLT 4 → RTK float, DR 5 (dead reckoning alone)
# → dead reckoning, GNSSDR 6 (a GNSS fix aided by dead reckoning, e.g. u-blox "GPS + DR") → GPS,
# TIME 7 (surveyed in, manual) → manual input, SIM 8 → simulation, PPS_FIX 9 (Precise
# Positioning Service) → PPS; anything else (0 unknown, missing) → GPS
_QUALITY = {1: 1, 2: 2, 3: 4, 4: 5, 5: 6, 6: 1, 7: 7, 8: 8, 9: 3}


def parse_time_ns(s: str) -> int:
    """ISO 8601 UTC ("2018-08-20T09:47:37.000Z") → integer ns since the Unix epoch."""
    t = dt.datetime.fromisoformat(s.replace("Z", "+00:00"))
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.UTC)
    return (int(t.timestamp()) * 10**9) + t.microsecond * 1000


def _num(d: dict, k: str) -> float | None:
    v = d.get(k)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


class GpsdDecoder:
    def __init__(self, source: str = "gpsd", reject: Reject | None = None,
                 device: str = "") -> None:
        """``device``: the one receiver to follow; empty: the first to report (module doc)."""
        self.source = source
        # the device each stream follows: "fix" (TPV, SKY) and "heading" (ATT, a TPV's heading)
        self.devices: dict[str, str] = {"fix": device, "heading": device} if device else {}
        self.ignored_devices: Counter[str] = Counter()  # reports of the devices not followed
        self.error = ""  # gpsd's latest ERROR report
        # what the driver has yet to log, and clears (a configured device: at its first line)
        self.news: list[News] = [("fix", device), ("heading", device)] if device else []
        self._reject = reject or (lambda what, why: None)
        self._time_ref: tuple[int, float] | None = None
        self.magvar: float | None = None  # latest TPV magvar, deg E: for mheading without one
        self._last: dict[str, int] = {}
        self._reanchor = Reanchor()
        self._jumps = JumpCheck()  # TPV times off the time base (reanchor.py)
        self._refused_ns = -1  # the latest TPV time refused as off the time base
        self.repeats = 0  # TPVs with the same time as the one before: the same cycle again
        # (hdop, satellites used) of each device's latest SKY; "" a SKY without a device
        self._sky: dict[str, tuple[float | None, int | None]] = {}
        self.classes: Counter[str] = Counter()  # reports by class; raw sentences as "NMEA"
        self.own_headings = False  # gpsd reports headings (ATT, TPV): raw NMEA ones not used
        self.clamped = 0

    def feed(self, line: str, recv_s: float) -> list[tuple[Topic, dict]]:
        line = line.strip()
        if not line:
            return []
        if line[0] == "\\":  # an NMEA 4 tag block ahead of a sentence, as in \s:src*hh\$HEHDT
            end = line.find("\\", 1)
            if end > 0 and line[end + 1:end + 2] in ("$", "!"):
                line = line[end + 1:]
        if line[0] in "$!":
            return self._nmea(line, recv_s)
        try:
            rep = json.loads(line)
        except Exception as exc:  # ValueError; RecursionError of deep nesting ("[" * 1500)
            self._reject("gpsd: bad json", f"{line[:40]!r}: {exc!r}")
            return []
        if not isinstance(rep, dict) or not isinstance(rep.get("class"), str):
            self._reject("gpsd: not a report", repr(line[:40]))
            return []
        cls = rep["class"]
        self.classes[cls] += 1
        try:
            if cls in ("TPV", "ATT"):
                self._drop_bad_magvar(rep)
            if cls == "TPV":
                if self._follows("fix", rep, claim=_num(rep, "lat") is not None
                                 and isinstance(rep.get("mode"), int) and rep["mode"] >= 2):
                    return self._tpv(rep, recv_s)
                return self._heading(rep, recv_s, count=False)  # counted once: the TPV
            if cls == "ATT":
                return self._heading(rep, recv_s)
            if cls == "SKY" and self._follows("fix", rep, claim=False):
                self._read_sky(rep)
            if cls == "ERROR":  # e.g. "No such device as /dev/ttyX": the driver logs it
                error = str(rep.get("message"))[:200]
                if error != self.error:
                    self.news.append(("error", error))
                self.error = error
        except Exception as exc:  # any field a report gets wrong: counted, never a crash
            self._reject(f"gpsd: bad {cls}", repr(exc))
        return []

    def _follows(self, stream: Stream, r: dict, claim: bool, count: bool = True) -> bool:
        """Is report ``r`` one of the device ``stream`` follows? A report that ``claim``s the
        stream (a fix, a heading) makes its device the stream's when none is yet. Reports
        without a device are taken (nothing to tell them apart by), and before a stream has a
        device. ``count``: a report not taken is counted as ignored."""
        dev = r.get("device")
        if not isinstance(dev, str) or not dev:
            return True
        if stream not in self.devices:
            if not claim:
                return True
            self.devices[stream] = dev
            self.news.append((stream, dev))
        if dev == self.devices[stream]:
            return True
        if count:
            self.ignored_devices[dev] += 1
            if self.ignored_devices[dev] == 1:
                self.news.append(("ignored", dev))
        return False

    def _drop_bad_magvar(self, r: dict) -> None:
        """A magvar beyond MAX_VARIATION_DEG is a corrupt field (as in the NMEA decoder): not
        taken as the report's nor as the latest (every later magnetic heading failed the
        schema), counted once here."""
        mv = _num(r, "magvar")
        if mv is not None and not abs(mv) <= MAX_VARIATION_DEG:
            self._reject("gpsd: implausible variation", f"{r['class']} magvar {mv:g} not used")
            del r["magvar"]

    def _increasing(self, topic: Topic, ns: int, moved: bool = False) -> bool:
        """``moved``: the fix confirms a jump of the time base (JumpCheck)."""
        last = self._last.get(topic.name, -1)
        if ns > last:
            if topic is GPS:
                self._reanchor.ahead()
        elif topic is GPS and moved:  # a confirmed jump back: no need for the run of 5 fixes
            self._reanchor.confirmed()
            self._last.pop(COMPASS.name, None)
        elif topic is GPS and self._reanchor.behind(ns):  # the last fix's time was the odd one
            self._last.pop(COMPASS.name, None)
        else:
            self._reject(f"{topic.schema}: time went backwards", f"gpsd {topic.name} at {ns}")
            return False
        self._last[topic.name] = ns
        return True

    @property
    def time_jumps(self) -> int:
        """TPV times off the time base: a jump, or one confirming it."""
        return self._jumps.count

    @property
    def reanchors(self) -> int:
        """Times the fix stamps were re-anchored after a jump (reanchor.py)."""
        return self._reanchor.count

    def _tpv(self, r: dict, recv_s: float) -> list[tuple[Topic, dict]]:
        out: list[tuple[Topic, dict]] = []
        if not isinstance(r.get("time"), str):
            self._reject("gpsd: TPV without time", f"mode {r.get('mode')}")
            return out
        ns = parse_time_ns(r["time"])
        if ns < 0:
            raise ValueError(f"time before 1970: {r['time']}")
        if _num(r, "magvar") is not None:
            self.magvar = _num(r, "magvar")
        if self._time_ref is not None and ns == self._time_ref[0]:  # the same cycle again
            self.repeats += 1
            if ("heading" in r or "mheading" in r) and ns > self._last.get(COMPASS.name, -1):
                # a heading the cycle's first TPV lacked
                out += self._heading(r, recv_s, count=False)
            return out
        if ns == self._refused_ns:  # the refused cycle again: one rejection per cycle
            self.repeats += 1
            return out
        # a time that moved unlike its receive time (one TPV an hour ahead) is refused until a
        # later cycle confirms it, as in the NMEA decoder: taken, it stamped the fix and every
        # heading after it an hour ahead, and the good fixes after it went backwards
        off, moved = self._jumps.check(self._time_ref, ns, recv_s)
        if off is not None:
            self._refused_ns = ns
            self._reject("gpsd: time jump", f"TPV at {iso(ns)}: {off}")
            return out
        self._time_ref = (ns, recv_s)  # the latest TPV's time, taken as a fix or not
        if moved:  # a confirmed jump: the headings follow it
            self._last.pop(COMPASS.name, None)
        if "heading" in r or "mheading" in r:
            out += self._heading(r, recv_s, count=False)
        mode = r.get("mode")
        lat, lon = _num(r, "lat"), _num(r, "lon")
        if not isinstance(mode, int) or mode < 2:
            self._reject("gpsd: no fix", f"TPV mode {mode}")
            return out
        if lat is None or lon is None or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self._reject("gpsd: no fix", "TPV without a valid lat/lon")
            return out
        epx, epy, eph = _num(r, "epx"), _num(r, "epy"), _num(r, "eph")
        if epx and epy:
            acc: float | None = math.sqrt((epx * epx + epy * epy) / 2) / 1.96
        elif eph:
            acc = eph / 2.45
        else:
            acc = None
        speed, track = _num(r, "speed"), _num(r, "track")
        alt = _num(r, "altMSL")
        if alt is None:
            alt = _num(r, "alt")
        status = r.get("status")
        if not self._increasing(GPS, ns, moved):
            return out
        hdop, sats = self._sky_of(r.get("device"))
        # the NMEA decoder's limits: an impossible speed or track is dropped, the fix kept
        if speed is not None:
            speed = speed_or_none(speed, "TPV", self._reject, "gpsd")
        course = course_or_none(track, "TPV", self._reject, "gpsd") if track is not None else None
        out.append((GPS, {
            "stamp_ns": ns, "source": self.source, "lat_deg": lat, "lon_deg": lon,
            "alt_m": alt, "fix_quality": _QUALITY.get(status, 1) if isinstance(status, int) else 1,
            "num_sats": sats, "hdop": hdop,
            "accuracy_m": acc if acc and acc > 0 else None,
            "speed_mps": speed, "course_deg": course}))
        return out

    def _read_sky(self, r: dict) -> None:
        dev = r.get("device") if isinstance(r.get("device"), str) else ""
        hdop, sats = self._sky.get(dev, (None, None))
        # a field it has replaces the last one's, an invalid one by null (counted, as NMEA's)
        if "hdop" in r:
            hdop = hdop_or_none(r["hdop"], "SKY", self._reject, "gpsd")
        used, listed = r.get("uSat"), r.get("satellites")
        if used is None and isinstance(listed, list):
            used = sum(1 for x in listed if isinstance(x, dict) and x.get("used") is True)
        if used is not None:
            sats = sats_or_none(used, "SKY", self._reject, "gpsd")
        self._sky[dev] = self._sky["*"] = (hdop, sats)  # "*": the latest of any device

    def _sky_of(self, dev: object) -> tuple[float | None, int | None]:
        """(hdop, satellites used) for a TPV of ``dev``: its device's latest SKY, else that of
        a SKY naming no device; a TPV naming none: the latest SKY."""
        if isinstance(dev, str) and dev:
            return self._sky.get(dev) or self._sky.get("", (None, None))
        return self._sky.get("*", (None, None))

    def _nmea(self, line: str, recv_s: float) -> list[tuple[Topic, dict]]:
        """gpsd's copy of a raw sentence: only headings are used (positions come as TPV)."""
        self.classes["NMEA"] += 1
        st = line[3:6]
        if st not in HEADING_TYPES or self.own_headings:
            return []
        try:
            m = pynmea2.parse(line, check=True)
            h, ref, variation = heading_of(st, m)
        except NoHeading as exc:
            self._reject(f"gpsd: {exc.what}", exc.why)
            return []
        except Exception as exc:  # as in NmeaDecoder.feed: whatever pynmea2 raises
            self._reject("gpsd: bad NMEA", f"{line[:40]!r}: {exc!r}")
            return []
        ns = self._untimed_ns(recv_s, st)
        if ns is None:
            return []
        if ref == "magnetic" and variation is None:
            variation = self.magvar
        return [compass_msg(ns, f"{self.source}.{m.talker}", h, ref, variation)]

    def _untimed_ns(self, recv_s: float, what: str) -> int | None:
        """A heading without a time of its own: the latest TPV time plus the receive time since
        it, moved 1 µs past the last heading if not after it (receive-time jitter: two read at
        once), as the NMEA decoder does; None (rejected) before any TPV time."""
        if self._time_ref is None:
            self._reject("gpsd: heading before any time", f"{what} skipped")
            return None
        ns, moved = untimed_stamp_ns(self._time_ref, recv_s, self._last.get(COMPASS.name, -1))
        self.clamped += moved
        self._last[COMPASS.name] = ns
        return ns

    def _variation(self, r: dict, ref: str) -> float | None:
        """A magnetic heading needs the variation to be made true: its own report's, else the
        latest TPV's. A true heading keeps its report's, for information."""
        own = _num(r, "magvar")
        return own if own is not None or ref == "true" else self.magvar

    def _heading(self, r: dict, recv_s: float, count: bool = True) -> list[tuple[Topic, dict]]:
        """``count``: a heading of a device not followed is counted as an ignored report (not
        for a TPV's: the TPV is taken or counted as a fix)."""
        h, ref = _num(r, "heading"), "true"
        if h is None:
            h, ref = _num(r, "mheading"), "magnetic"
        if h is None or not self._follows("heading", r, claim=True, count=count):
            return []
        self.own_headings = True  # an ATT's or a TPV's: two streams would interleave
        try:
            check_heading(h, str(r.get("class")))  # refused, not wrapped (725 was 5 deg)
        except NoHeading as exc:
            self._reject(f"gpsd: {exc.what}", exc.why)
            return []
        if isinstance(r.get("time"), str):
            ns = parse_time_ns(r["time"])
            if not self._increasing(COMPASS, ns):
                return []
        else:
            untimed = self._untimed_ns(recv_s, f"{r.get('class')} without time")
            if untimed is None:
                return []
            ns = untimed
        return [compass_msg(ns, self.source, h, ref, self._variation(r, ref))]
