"""A real NMEA-only boat (B&G Zeus² log, 1 Hz GGA, 10 Hz HDG, no IMU) through fusion: the fused
track follows the fixes and is smoother than them. The log is decoded by the sensors service's
NMEA decoder, as the live driver would."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from schemas.registry import COMPASS, CR, FUSED, GPS
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from services.sensors.drivers.line_sources import replay_times
from services.sensors.drivers.nmea_decode import NmeaDecoder
from usv.geo import GeoReference


def read(path: Path) -> list:
    lines = path.read_text(errors="replace").splitlines()
    dec = NmeaDecoder("log", fallback_date=dt.date(2018, 8, 20))
    out = []
    for line, recv in zip(lines, replay_times(lines), strict=True):
        out += dec.feed(line, recv)
    return out + dec.flush()


def _second_difference(track: np.ndarray) -> float:
    """Mean size of the second difference: a straight, steady track scores 0."""
    return float(np.mean(np.linalg.norm(track[2:] - 2 * track[1:-1] + track[:-2], axis=1)))


def test_bundg_zeus_log_fused_track_is_smoother(shared) -> None:
    msgs = read(shared / "data/nmea/bundg_zeus_9.log")
    fixes = [m for t, m in msgs if t is GPS]
    assert len(fixes) > 100 and sum(t is COMPASS for t, _ in msgs) > 1000
    geo = GeoReference(500, 500, 4.0, fixes[0]["lat_deg"], fixes[0]["lon_deg"])
    eng = FusionEngine(FusionSettings(), geo)
    track: list[tuple[int, float, float]] = []
    cr_modes: list[str] = []
    offsets: list[float | None] = []
    for topic, msg in msgs:
        for out_topic, out in eng.handle(topic, msg):
            if out_topic is FUSED:
                track.append((out["stamp_ns"], out["east_m"], out["north_m"]))
            elif out_topic is CR:
                cr_modes.append(out["mode"])
                offsets.append(out["offset_m"])
    assert not eng.rejected, eng.rejected
    assert eng.details()["mode"] == "cv"
    # most fixes arrive after later headings: until 09:48:55 the plotter's cycle (gpsd's rule)
    # ends with its GLL, late in the second; fused by replay, each with its CR
    assert eng.events["replays"] > 0.6 * len(fixes)
    assert cr_modes.count("update") == len(fixes) - 1 and "outage" not in cr_modes
    assert len(track) > 5 * len(fixes)  # output between fixes from compass-driven CV predicts
    t = np.array([p[0] for p in track], dtype=float)
    assert np.all(np.diff(t) >= 0)
    # the published track where the fixes are (fused output is on a 10 Hz grid)
    ft = np.array([f["stamp_ns"] for f in fixes], dtype=float)
    fused = np.column_stack([np.interp(ft, t, [p[1] for p in track]),
                             np.interp(ft, t, [p[2] for p in track])])
    raw = np.array([geo.latlon_to_en(f["lat_deg"], f["lon_deg"]) for f in fixes])
    # skip the filter's first seconds (velocity unknown at start)
    raw_sd, fused_sd = _second_difference(raw[10:]), _second_difference(fused[10:])
    rms_gap = float(np.sqrt(np.mean(np.sum((fused[10:] - raw[10:]) ** 2, axis=1))))
    print(f"second difference raw {raw_sd:.3f} m, fused {fused_sd:.3f} m; "
          f"fused-raw RMS {rms_gap:.2f} m")
    assert fused_sd < 0.7 * raw_sd
    assert rms_gap < 3.0  # smoother, not detached from the fixes
    # the estimate's offset from the fixes' level (docs/fusion.md) on a real boat at 3 m/s: the
    # plotter's speed and course carry the level without drifting off (measured: median 0.55 m,
    # max 1.73 m over 107 fixes; the other 40 carry no speed and course, or are the first)
    known = [o for o in offsets if o is not None]
    assert len(known) > 0.6 * len(fixes)
    assert float(np.median(known)) < 1.0 and max(known) < 2.5
