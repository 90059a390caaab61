"""NMEA 0183: the reference log decoded like gpsd decodes it; every other log without a crash;
bad input counted and skipped; the stamping rule; replay pacing."""

from __future__ import annotations

import datetime as dt
import json
import time
from collections import defaultdict
from pathlib import Path

import pytest
from driver_harness import Collected, Running

from services.sensors.drivers.line_sources import replay_times
from services.sensors.drivers.nmea import NmeaDriver
from services.sensors.drivers.nmea_decode import NmeaDecoder
from services.sensors.settings import SensorsSettings

ZEUS = "data/nmea/bundg_zeus_9.log"


def _replay(path: Path, speed: float = 0.0, **kw):
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"file:{path}",
                                  replay_speed=speed, **kw))
    drv = NmeaDriver(col.ctx)
    drv.run()  # a file ends: run returns
    assert drv.finished
    assert not col.invalid, col.invalid[:3]
    return col, drv


def _nmea(body: str) -> str:
    """A sentence with its checksum (XOR of the characters between $ and *)."""
    x = 0
    for ch in body[1:]:
        x ^= ord(ch)
    return f"{body}*{x:02X}"


def _iso(ns: int) -> str:
    return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def _gpsd_final_tpv(chk: Path) -> dict[str, dict]:
    """gpsd's state at the end of each second: the last TPV carrying that time."""
    ref: dict[str, dict] = {}
    for line in chk.read_text().splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            if r.get("class") == "TPV" and "time" in r:
                ref[r["time"]] = r
    return ref


def test_zeus_fixes_match_gpsd(shared) -> None:
    col, _ = _replay(shared / ZEUS)
    fixes = col.of("gps")
    ref = _gpsd_final_tpv(shared / (ZEUS + ".chk"))
    ours = {_iso(f["stamp_ns"]): f for f in fixes}
    assert len(ours) == len(fixes)  # one fix per second, never two
    # Every second gpsd reports, we report. One more: at 09:48:16 the plotter starts stamping
    # its GLL a second ahead of its GGA, and gpsd's cycle for that second ends without a TPV.
    assert set(ref) <= set(ours)
    assert set(ours) - set(ref) == {"2018-08-20T09:48:16.000Z"}
    exact = estimated = 0
    for t, r in ref.items():
        f = ours[t]
        if "track" in r and round(r["track"], 1) == r["track"]:
            # gpsd used the receiver's own RMC/VTG velocity (0.1 degree track): all must match
            assert abs(f["lat_deg"] - r["lat"]) <= 1e-6 and abs(f["lon_deg"] - r["lon"]) <= 1e-6
            assert f["speed_mps"] == pytest.approx(r["speed"], abs=1e-3), t
            assert f["course_deg"] == pytest.approx(r["track"], abs=1e-3), t
            exact += 1
        else:
            # gpsd cleared the receiver's velocity at a cycle boundary it drew differently and
            # reports its own estimate from successive positions; the positions then differ by
            # the plotter's one-second GLL/GGA disagreement at most
            assert abs(f["lat_deg"] - r["lat"]) <= 5e-5 and abs(f["lon_deg"] - r["lon"]) <= 5e-5
            estimated += 1
    assert exact >= 100 and exact + estimated == len(ref) == 147
    assert col.rejected == {"nmea: no date yet": 1, "nmea: heading before any time": 7}


def test_zeus_headings_are_the_hdg_sentences(shared) -> None:
    col, _ = _replay(shared / ZEUS)
    hdg = [ln.split("*")[0].split(",") for ln in (shared / ZEUS).read_text().splitlines()
           if ln.startswith("$SDHDG")]
    heads = col.of("compass")
    assert len(heads) == len(hdg) - 7  # those before the first dated fix have no time base
    for f, h in zip(hdg[7:], heads, strict=True):
        assert h["heading_deg"] == pytest.approx(float(f[1]), abs=1e-9)
        assert h["reference"] == "magnetic"
        assert h["variation_deg"] == pytest.approx(float(f[4]) * (1 if f[5] == "E" else -1))
    stamps = [h["stamp_ns"] for h in heads]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # stamped inside the recording: between the first and last fix (+1 s)
    fixes = col.of("gps")
    assert fixes[0]["stamp_ns"] - 1e9 <= stamps[0] and stamps[-1] <= fixes[-1]["stamp_ns"] + 2e9


@pytest.mark.parametrize("name", ["gofree-merrimac.log", "gps.log", "n2kd-183-merrimac.log",
                                  "pypilot.log", "rst39.log", "skytraq-PX1172RH_DS.log"])
def test_every_other_log_goes_through(shared, name) -> None:
    col, drv = _replay(shared / "data/nmea" / name, nmea_date="2020-01-01",
                       date_wait_s=1.0)
    assert drv.lines > 0
    for topic in ("gps", "compass"):
        stamps = [m["stamp_ns"] for m in col.of(topic)]
        assert stamps == sorted(stamps)
    if name in ("gps.log", "rst39.log", "skytraq-PX1172RH_DS.log", "gofree-merrimac.log"):
        assert col.of("gps")
    if name in ("n2kd-183-merrimac.log", "skytraq-PX1172RH_DS.log", "rst39.log"):
        assert col.of("compass")


def test_bad_input_is_counted_and_skipped() -> None:
    rejected: defaultdict[str, int] = defaultdict(int)
    d = NmeaDecoder(reject=lambda what, why: rejected.__setitem__(what, rejected[what] + 1))
    good = "$GPRMC,094737,A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A*1F"
    lines = [
        "$GPRMC,094737,A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A*10",  # checksum
        "$GPRMC,094737,A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A",  # no checksum
        "garbage \x00\xff",
        _nmea("$GPGGA,094735,,,,,0,,,,,,,,"),  # no fix: empty fields, quality 0
        _nmea("$GPRMC,094736,V,,,,,,,200818,,,N"),  # void RMC
        _nmea("$SDHDG,,,,,"),  # empty heading
        good,
        "$GPRMC,094738,A,5251.0084,N,00518.8149,E,5.8,235.1,200818,1.4,E,A*13",
    ]
    out = []
    for i, ln in enumerate(lines):
        out += d.feed(ln, float(i))
    out += d.flush()
    assert rejected["nmea: bad or missing checksum"] == 2
    assert rejected["nmea: not a sentence"] == 1
    assert rejected["nmea: no fix"] == 2  # one per epoch
    assert rejected["nmea: empty heading"] == 1
    fixes = [m for t, m in out if t.name == "gps"]
    assert [f["stamp_ns"] for f in fixes] == [
        int(dt.datetime(2018, 8, 20, 9, 47, s, tzinfo=dt.UTC).timestamp()) * 10**9
        for s in (37, 38)]


def test_any_talker_and_each_heading_type() -> None:
    d = NmeaDecoder(fallback_date=dt.date(2020, 1, 1), date_wait_s=0.0)
    out = []
    for i, ln in enumerate(["$GNGGA,120000.00,5000.0000,N,00400.0000,W,1,08,1.0,5.0,M,,M,,",
                            "$GNHDT,123.4,T", "$04HDM,200.5,M", "$24HDG,182.1,00.0,E,2.0,W",
                            "$GNTHS,244.28,A"]):
        out += d.feed(_nmea(ln), 0.1 * i)
    heads = [m for t, m in out if t.name == "compass"]
    assert [(h["heading_deg"], h["reference"], h["variation_deg"]) for h in heads] == [
        (123.4, "true", None), (200.5, "magnetic", None), (182.1, "magnetic", -2.0),
        (244.28, "true", None)]
    assert [h["stamp_ns"] - heads[0]["stamp_ns"] for h in heads] == [
        0, 100_000_000, 200_000_000, 300_000_000]


def test_replay_times_spread_lines_between_timed_sentences() -> None:
    hdg = _nmea("$SDHDG,1.0,,,,")
    lines = [hdg, _nmea("$GPGGA,100000,,,,,0,,,,,,,,"), hdg, hdg, hdg,
             _nmea("$GPGGA,100001,,,,,0,,,,,,,,"), hdg]
    assert replay_times(lines) == pytest.approx([36000, 36000, 36000.25, 36000.5, 36000.75,
                                                 36001, 36001.01])


def test_recorded_speed_replay_paces_and_stamps_like_fast_replay(shared) -> None:
    fast, _ = _replay(shared / "data/nmea/rst39.log")
    t0 = time.monotonic()
    paced, _ = _replay(shared / "data/nmea/rst39.log", speed=40.0)
    took = time.monotonic() - t0
    assert [m for _, m in paced.msgs] == [m for _, m in fast.msgs]
    span_s = (fast.of("gps")[-1]["stamp_ns"] - fast.of("gps")[0]["stamp_ns"]) / 1e9
    assert took >= 0.8 * span_s / 40.0


def test_replay_stops_promptly_mid_file(shared) -> None:
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"file:{shared / ZEUS}",
                                  replay_speed=1.0))
    r = Running(NmeaDriver(col.ctx), col)
    time.sleep(0.5)
    assert r.close() < 0.5
