"""A small NMEA log reader for the fusion tests: GGA → gps_fix, HDG → compass_heading (pynmea2).

Stamps: a fix at its GGA time of day; the untimed HDG sentences between two fixes spread evenly
over that second (the log has no receive times). Only what the bundg_zeus_9 test needs.
"""

from __future__ import annotations

from pathlib import Path

import pynmea2

from schemas.registry import COMPASS, GPS, Topic
from usv.codec import validate

NS = 1_000_000_000


def read(path: Path) -> list[tuple[Topic, dict]]:
    cycles: list[tuple[pynmea2.GGA | None, list[pynmea2.HDG]]] = [(None, [])]
    for line in path.read_text(errors="replace").splitlines():
        if not line.startswith("$"):
            continue
        try:
            s = pynmea2.parse(line, check=True)
        except pynmea2.ParseError:
            continue
        if isinstance(s, pynmea2.GGA) and s.timestamp is not None and s.gps_qual:
            cycles.append((s, []))
        elif isinstance(s, pynmea2.HDG) and s.heading:
            cycles[-1][1].append(s)
    out: list[tuple[Topic, dict]] = []
    for gga, hdgs in cycles[1:]:
        assert gga is not None
        t = gga.timestamp
        t_ns = (t.hour * 3600 + t.minute * 60 + t.second) * NS
        out.append((GPS, validate("gps_fix", {
            "stamp_ns": t_ns, "source": "log.gps", "lat_deg": gga.latitude,
            "lon_deg": gga.longitude, "alt_m": float(gga.altitude),
            "fix_quality": int(gga.gps_qual),
            "num_sats": int(gga.num_sats), "hdop": float(gga.horizontal_dil),
            "accuracy_m": None, "speed_mps": None, "course_deg": None})))
        for i, h in enumerate(hdgs):
            var = float(h.variation) if h.variation else None
            if var is not None and h.var_dir == "W":
                var = -var
            out.append((COMPASS, validate("compass_heading", {
                "stamp_ns": t_ns + (i + 1) * NS // (len(hdgs) + 1), "source": "log.compass",
                "heading_deg": float(h.heading) % 360.0, "reference": "magnetic",
                "variation_deg": var, "accuracy_deg": None})))
    return out
