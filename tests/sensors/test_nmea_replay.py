"""NMEA 0183: the reference log decoded like gpsd decodes it; every other log without a crash;
bad input counted and skipped; the stamping rule; replay pacing."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import time
from collections import defaultdict
from pathlib import Path

import pynmea2
import pytest
from driver_harness import Collected, Running

from services.sensors.drivers import line_sources
from services.sensors.drivers.line_sources import replay_times
from services.sensors.drivers.nmea import NmeaDriver
from services.sensors.drivers.nmea_decode import KNOT_MPS, NmeaDecoder
from services.sensors.settings import SensorsSettings
from usv.codec import encode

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


def _last_positions(log: Path) -> dict[str, tuple[float, float]]:
    """Per UTC second of the log, the position of the last sentence stamped with it."""
    out: dict[str, tuple[float, float]] = {}
    for line in log.read_text().splitlines():
        if line[3:6] in ("GGA", "GLL", "RMC"):
            m = pynmea2.parse(line)
            if m.latitude:
                t = dt.datetime.combine(dt.date(2018, 8, 20), m.timestamp, tzinfo=dt.UTC)
                out[_iso(int(t.timestamp()) * 10**9)] = (m.latitude, m.longitude)
    return out


def _metres(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance on the WGS84 ellipsoid over a few metres: the local radii of curvature."""
    e2, lat = 6.69437999014e-3, math.radians((a[0] + b[0]) / 2)
    w = math.sqrt(1 - e2 * math.sin(lat) ** 2)
    north = 6378137.0 * (1 - e2) / w**3 * math.radians(b[0] - a[0])
    east = 6378137.0 / w * math.cos(lat) * math.radians(b[1] - a[1])
    return math.hypot(north, east)


def test_zeus_fixes_match_gpsd(shared) -> None:
    col, drv = _replay(shared / ZEUS)
    fixes = col.of("gps")
    ref = _gpsd_final_tpv(shared / (ZEUS + ".chk"))
    ours = {_iso(f["stamp_ns"]): f for f in fixes}
    assert len(ours) == len(fixes)  # one fix per second, never two
    # the seconds gpsd reports, no more: at 09:48:16 the plotter starts stamping its GLL a
    # second ahead of its GGA; that GLL starts a new cycle before the old one's ender came
    assert set(ours) == set(ref) and len(ref) == 147
    assert drv.decoder.unreported == 1  # the cycle of 09:48:16, dropped as gpsd drops it
    hdg = {float(ln.split(",")[1]) for ln in (shared / ZEUS).read_text().splitlines()
           if ln.startswith("$SDHDG")}
    last_pos = _last_positions(shared / ZEUS)
    receiver = estimated = stuck = 0
    for t, r in ref.items():
        f = ours[t]
        assert abs(f["lat_deg"] - r["lat"]) <= 1e-6 and abs(f["lon_deg"] - r["lon"]) <= 1e-6, t
        if f["speed_mps"] is not None:  # the receiver's own RMC/VTG velocity, as gpsd's
            assert f["speed_mps"] == pytest.approx(r["speed"], abs=1e-3), t
            assert f["course_deg"] == pytest.approx(r["track"], abs=1e-3), t
            receiver += 1
            continue
        # gpsd has no receiver velocity in this cycle (the GLL that reports it came before the
        # RMC): it reports its own estimate, which we do not publish (docs/sensors.md): the
        # distance from the last position stamped a second earlier over 1 s. From 09:48:17 to
        # 09:48:54 that is the previous GGA, which the GLL repeats: 0-0.4 m/s while the
        # receiver says 3 m/s. (The 39th is the log's last second, cut after its GLL.)
        assert f["course_deg"] is None
        prev = _iso(f["stamp_ns"] - 10**9)
        here = (f["lat_deg"], f["lon_deg"])
        assert r["speed"] == pytest.approx(_metres(last_pos[prev], here), abs=2e-3), t
        stuck += r["speed"] < 0.5
        # ... and where it has a track, it is the compass: the first $SDHDG magnetic heading
        # after the report, less gpsd's model variation; a heading, not a course over ground
        if "track" in r:
            assert r["magtrack"] in hdg
            assert min(abs(r["track"] + r["magvar"] - h) for h in hdg) <= 0.051, t
        estimated += 1
    assert (receiver, estimated, stuck) == (108, 39, 38)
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
        _nmea("$GPRMC,094739,A,5251.0075,N,00518.8128,E,5.8,235.1,200818,1.4,E,A"),
    ]
    out = []
    for i, ln in enumerate(lines):
        out += d.feed(ln, float(i))
    out += d.flush()
    assert rejected["nmea: bad or missing checksum"] == 2
    assert rejected["nmea: not a sentence"] == 1
    # one per cycle: a void RMC's time is not trusted (as in gpsd: receivers without a fix send
    # their clock's), so it joins and voids the cycle of the quality-0 GGA before it
    assert rejected["nmea: no fix"] == 1
    assert rejected["nmea: empty heading"] == 1
    fixes = [m for t, m in out if t.name == "gps"]
    assert [f["stamp_ns"] for f in fixes] == [
        int(dt.datetime(2018, 8, 20, 9, 47, s, tzinfo=dt.UTC).timestamp()) * 10**9
        for s in (38, 39)]
    # 37 is not lost to the bad input: it is the first cycle after the receiver changed its
    # mix (GGA, then RMC only), while the new cycle ender is learned; dropped, as by gpsd
    assert d.unreported == 1


def test_a_line_the_parser_chokes_on_is_a_rejection_not_a_crash() -> None:
    # a checksum-valid ZDA with a 20-digit year: dt.date raised OverflowError out of feed(),
    # which restarted the driver (a file replay from its first line)
    rejected: list[str] = []
    d = NmeaDecoder(reject=lambda what, _why: rejected.append(what))
    rmc = "$GPRMC,0947{:02d},A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A"
    out = [m for s in (30, 31) for _, m in d.feed(_nmea(rmc.format(s)), float(s))]
    out += [m for _, m in d.feed(_nmea("$GPZDA,094732,20,08,99999999999999999999,00,00"), 32.)]
    out += [m for s in (33, 34) for _, m in d.feed(_nmea(rmc.format(s)), float(s))]
    assert rejected == ["nmea: corrupt ZDA"]
    assert len(out) == 4  # the fixes on either side of it


def _cycles(sentences: list[str], **kw) -> tuple[NmeaDecoder, list[tuple[int, dict]]]:
    """Feed sentences 0.1 s apart; (index of the sentence that released it, fix) per fix."""
    d = NmeaDecoder(fallback_date=dt.date(2020, 1, 1), date_wait_s=0.0, **kw)
    out = []
    for i, ln in enumerate(sentences):
        out += [(i, m) for t, m in d.feed(_nmea(ln), 0.1 * i) if t.name == "gps"]
    out += [(len(sentences), m) for t, m in d.flush() if t.name == "gps"]
    return d, out


def _gga(s: int, lat: str) -> str:
    return f"$GPGGA,1200{s:02d}.00,{lat},N,00400.0000,W,1,08,1.0,5.0,M,,M,,"


def _gll(s: int, lat: str) -> str:
    return f"$GPGLL,{lat},N,00400.0000,W,1200{s:02d}.00,A,A"


def _rmc(s: int, lat: str, kn: float) -> str:
    return f"$GPRMC,1200{s:02d}.00,A,{lat},N,00400.0000,W,{kn},90.0,010120,,,A"


def test_a_vtg_after_the_cycle_ender_belongs_to_the_fix() -> None:
    # GGA, RMC, VTG each second (as gps.log): RMC ends the cycle (the timed sentence before the
    # next cycle's GGA), and gpsd's last report of it comes after the VTG, with the VTG's
    # velocity; the fix is released by that VTG, not a second later
    lines = []
    for s in range(4):
        lat = f"50{s:02d}.0000"
        lines += [_gga(s, lat), _rmc(s, lat, 2.0), f"$GPVTG,45.0,T,,M,{3.0 + s},N,,K,A"]
    d, fixes = _cycles(lines)
    assert [round(f["lat_deg"] - 50, 4) for _, f in fixes] == [0.0, round(1 / 60, 4),
                                                                  round(2 / 60, 4), 0.05]
    assert [f["speed_mps"] / KNOT_MPS for _, f in fixes][1:] == pytest.approx([4.0, 5.0, 6.0])
    assert [f["course_deg"] for _, f in fixes][1:] == [45.0, 45.0, 45.0]
    assert [i for i, _ in fixes][1:] == [5, 8, 11]  # each at its own VTG
    assert d.cycle_enders == ["RMC"] and d.unreported == 0


def test_a_gga_vtg_receiver_gets_the_vtg_velocity() -> None:
    lines = []
    for s in range(3):
        lines += [_gga(s, f"50{s:02d}.0000"), "$GPVTG,10.0,T,,M,1.0,N,1.9,K"]
    _, fixes = _cycles(lines)
    assert len(fixes) == 3
    assert all(f["speed_mps"] == pytest.approx(KNOT_MPS) and f["course_deg"] == 10.0
               for _, f in fixes)


def test_the_last_of_several_enders_gives_the_fix() -> None:
    # GGA, GLL, RMC, ZDA each second: GLL and ZDA both end a cycle (gpsd reports at each), so
    # the fix is the cycle as of the ZDA: the RMC's position and velocity
    lines = ["$GPGLL,4959.0000,N,00400.0000,W,115959.00,A,A"]  # a GLL-ended cycle first
    for s in range(4):
        lines += [_gga(s, f"50{s:02d}.0000"), _gll(s, f"50{s:02d}.0000"),
                  _rmc(s, f"50{s:02d}.5000", 1.0), f"$GPZDA,1200{s:02d}.00,01,01,2020,00,00"]
    d, fixes = _cycles(lines)
    assert d.cycle_enders == ["GLL", "ZDA"]
    assert [round((f["lat_deg"] - 50) * 60, 4) for _, f in fixes[-3:]] == [1.5, 2.5, 3.5]
    assert all(f["speed_mps"] == pytest.approx(KNOT_MPS) for _, f in fixes[-3:])


def test_a_cycle_whose_ender_is_lost_is_dropped() -> None:
    # as gpsd: a corrupt GLL (the ender) leaves its cycle unreported; counted, not guessed
    lines = []
    for s in range(4):
        lines += [_gga(s, f"50{s:02d}.0000"), _gll(s, f"50{s:02d}.0000")]
    d = NmeaDecoder(fallback_date=dt.date(2020, 1, 1), date_wait_s=0.0)
    fixes = []
    for i, ln in enumerate(lines):
        ln = _nmea(ln)
        if i == 5:
            ln = ln[:-2] + "00"  # checksum broken: the GLL of 12:00:02
        fixes += [m for t, m in d.feed(ln, 0.1 * i) if t.name == "gps"]
    fixes += [m for t, m in d.flush() if t.name == "gps"]
    assert [round((f["lat_deg"] - 50) * 60) for f in fixes] == [0, 1, 3]
    assert d.unreported == 1


def test_a_void_sentence_voids_its_cycle() -> None:
    rejected: list[str] = []
    lines = [_gga(0, "5000.0000"), _rmc(0, "5000.0000", 1.0),
             _gga(1, "5001.0000"), "$GPRMC,120001.00,V,,,,,,,010120,,,N",
             _gga(2, "5002.0000"), _rmc(2, "5002.0000", 1.0)]
    _, fixes = _cycles(lines, reject=lambda what, why: rejected.append(f"{what}: {why}"))
    assert [round((f["lat_deg"] - 50) * 60) for _, f in fixes] == [0, 2]
    assert rejected == ["nmea: no fix: RMC status void"]


def test_fixes_roll_over_midnight() -> None:
    def stamps(lines: list[str]) -> list[str]:
        return [_iso(f["stamp_ns"]) for _, f in _cycles(lines)[1]]

    # with the date in the sentences (RMC), and on the fallback date (GGA alone)
    assert stamps(["$GPRMC,235959.00,A,5000.0000,N,00400.0000,W,1.0,90.0,311219,,,A",
                   "$GPRMC,000000.00,A,5000.0000,N,00400.0000,W,1.0,90.0,010120,,,A"]) == [
        "2019-12-31T23:59:59.000Z", "2020-01-01T00:00:00.000Z"]
    assert stamps(["$GPGGA,235959.00,5000.0000,N,00400.0000,W,1,08,1.0,5.0,M,,M,,",
                   "$GPGGA,000000.00,5000.0000,N,00400.0000,W,1,08,1.0,5.0,M,,M,,"]) == [
        "2020-01-01T23:59:59.000Z", "2020-01-02T00:00:00.000Z"]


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


def test_replay_times_across_midnight_with_a_late_sentence_are_fixed_numbers() -> None:
    # fixed expectations (the streamed replay shares replay_times' stamper, so comparing the
    # two cannot catch a change in the stamps): lines before the first anchor take its time,
    # midnight adds a day, a late sentence of before midnight is no anchor (it was one a day
    # ahead: a replay at the recorded pace waited a day for the next line), the tail 10 ms apart
    hdg = _nmea("$SDHDG,1.0,,,,")

    def gga(hhmmss: str) -> str:
        return _nmea(f"$GPGGA,{hhmmss},,,,,0,,,,,,,,")

    lines = [hdg, gga("235959"), hdg, gga("000000"), gga("235958"), hdg, gga("000001"), hdg]
    assert replay_times(lines) == pytest.approx([86399, 86399, 86399.5, 86400, 86400 + 1 / 3,
                                                 86400 + 2 / 3, 86401, 86401.01])


def test_a_log_spliced_on_more_than_12_h_later_is_still_anchored() -> None:
    # a late sentence is one at most LATE_S older than the last anchor; two logs joined (01:00,
    # then 14:00) must keep their own pace, not be held whole and stamped 10 ms apart
    hdg = _nmea("$SDHDG,1.0,,,,")

    def gga(hhmmss: str) -> str:
        return _nmea(f"$GPGGA,{hhmmss},,,,,0,,,,,,,,")

    lines = [gga("010000"), hdg, gga("010001"), gga("140000"), hdg, gga("140001"), hdg]
    assert replay_times(lines) == pytest.approx([3600, 3600.5, 3601, 50400, 50400.5, 50401,
                                                 50401.01])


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
    assert r.close() < 2.0  # the 2 s stop budget


def test_replay_stops_promptly_while_a_large_log_is_opened(tmp_path: Path) -> None:
    # FileSource.open parsed every line of the log (replay_times) before checking the stop
    # event: a 53 MB log took 22 s, SIGTERM was answered after 13 s
    rmc = "$GPRMC,{:02d}{:02d}{:02d},A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A"
    with (tmp_path / "day.log").open("w") as f:
        for s in range(150_000):  # about 3 s of replay_times on the development VM
            f.write(_nmea(rmc.format(s // 3600 % 24, s // 60 % 60, s % 60)) + "\n")
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"file:{tmp_path / 'day.log'}",
                                    replay_speed=0.0))
    r = Running(NmeaDriver(col.ctx), col)
    time.sleep(0.5)
    assert r.close(timeout=10.0) < 1.0  # within the 2 s stop budget, with room to spare
    # streamed: fixes from the first lines on (none, when the log was stamped whole first),
    # and stopped mid-file
    assert 0 < len(col.of("gps")) < 150_000 and not r.driver.finished


def test_a_large_log_is_streamed_not_read_whole_first(tmp_path: Path, monkeypatch) -> None:
    # FileSource.open read and stamped every line of the log before the first went out: 200k
    # lines took some 20 s. Counted, not timed: the lines parsed before the first is returned
    rmc = "$GPRMC,{:02d}{:02d}{:02d},A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A"
    with (tmp_path / "big.log").open("w") as f:
        for s in range(200_000):
            f.write(_nmea(rmc.format(s // 3600 % 24, s // 60 % 60, s % 60)) + "\n")
    parsed, parse = [], line_sources.time_of_day_s

    def counting(line: str) -> float | None:
        parsed.append(line)
        return parse(line)

    monkeypatch.setattr(line_sources, "time_of_day_s", counting)
    for speed in (0.0, 1.0):
        parsed.clear()
        src = line_sources.FileSource(str(tmp_path / "big.log"), speed)
        src.open()
        first: list = []
        for _ in range(10):
            first = src.read(0.2)
            if first:
                break
        src.close()
        assert first and first[0][1] == _nmea(rmc.format(0, 0, 0))
        assert len(parsed) < 2_000  # one 64 KiB read (~900 lines) of the 200,000


def _streamed(path: Path, speed: float = 0.0, reopen_every: int = 3) -> list[tuple[float, str]]:
    """Every (time, line) of a file source, closed and opened again every few reads."""
    src, out, reads = line_sources.FileSource(str(path), speed), [], 0
    src.open()
    while True:
        try:
            out += src.read(0.05)
        except EOFError:
            break
        reads += 1
        if reads % reopen_every == 0:  # as after a crash: it goes on where it was
            src.close()
            src.open()
    src.close()
    return out


def test_streamed_replay_stamps_as_the_whole_log_did(tmp_path: Path) -> None:
    hdg = _nmea("$SDHDG,1.0,,,,")
    gga = [_nmea(f"$GPGGA,{t},,,,,0,,,,,,,,") for t in ("235958", "235959", "000000",
                                                       "235959", "000001")]
    lines = [hdg, hdg, gga[0], *[hdg] * 7, gga[1], hdg, gga[2], hdg, gga[3], hdg, gga[4],
             *[hdg] * 3]  # before the first anchor, midnight, spliced back, the tail
    log = tmp_path / "mixed.log"
    ends = ["\n", "\r\n", "\r"]
    log.write_bytes(b"# a comment\n\n" + b"".join(
        (ln + ends[i % 3]).encode() for i, ln in enumerate(lines)) + b"$GPHDT,\xff*00\n")
    text = log.read_text(encoding="ascii", errors="replace").splitlines()
    kept = [ln for ln in text if ln.strip() and not ln.startswith("#")]
    assert len(kept) == len(lines) + 1
    want = list(zip(replay_times(kept), kept, strict=True))
    assert _streamed(log) == want
    assert _streamed(log, reopen_every=1) == want
    assert _streamed(log, speed=1000.0) == want
    untimed = tmp_path / "untimed.log"  # no timed sentence: 10 lines a second, from 0
    untimed.write_text("\n".join([hdg] * 5) + "\n")
    assert _streamed(untimed) == [(pytest.approx(0.1 * k), hdg) for k in range(5)]


def test_a_far_future_date_is_rejected_not_taken() -> None:
    # a ZDA dated 9999 with a good checksum: taken, it stamped fixes past what msgpack packs
    rejected: list[str] = []
    lines = [_rmc(0, "5000.0000", 1.0), "$GPZDA,120000.50,01,01,9999,00,00",
             _rmc(1, "5001.0000", 1.0), "$GPZDA,120001.50,01,01,1975,00,00",
             _rmc(2, "5002.0000", 1.0), _rmc(3, "5003.0000", 1.0)]
    _, fixes = _cycles(lines, reject=lambda what, why: rejected.append(what))
    assert [_iso(f["stamp_ns"]) for _, f in fixes] == [
        f"2020-01-01T12:00:0{s}.000Z" for s in range(4)]
    assert rejected == ["nmea: implausible date"] * 2
    for _, f in fixes:
        encode("gps_fix", f)


def test_one_wrong_date_is_dropped_and_the_time_base_kept() -> None:
    # one RMC dated 2060 (in range, so taken), then the receiver runs on in 2020 with a 10 Hz
    # heading: that cycle is off the time base (its time moved 40 years, its receive time
    # 0.2 s) and no later cycle confirms it, so it alone is dropped; the headings stay on 2020
    # (once, they were stamped 2060 until 4 fixes later, and fusion took that for a time gap)
    rejected: list[str] = []
    lines = [_rmc(0, "5000.0000", 1.0), "$GPHDT,10.0,T",
             "$GPRMC,120001.00,A,5000.0100,N,00400.0000,W,1.0,90.0,010160,,,A", "$GPHDT,11.0,T"]
    for s in range(2, 10):
        lines += [_rmc(s, f"50{s:02d}.0000", 1.0), "$GPHDT,12.0,T"]
    out = []
    d = NmeaDecoder(date_wait_s=0.0, reject=lambda what, why: rejected.append(what))
    for i, ln in enumerate(lines):
        out += d.feed(_nmea(ln), 0.1 * i)
    out += d.flush()
    fixes = [_iso(m["stamp_ns"]) for t, m in out if t.name == "gps"]
    assert fixes == [f"2020-01-01T12:00:0{s}.000Z" for s in (0, *range(2, 10))]
    assert rejected == ["nmea: time jump"] and d.time_jumps == 1 and d.reanchors == 0
    heads = [_iso(m["stamp_ns"]) for t, m in out if t.name == "compass"]
    assert all(h.startswith("2020-01-01T12:00:0") for h in heads) and d.clamped == 0


def test_a_time_base_that_moves_for_good_is_followed() -> None:
    # the receiver's time goes back an hour and stays there: the first cycle on it is dropped,
    # the second confirms it and the stamps start again from it (a review's -1 h feed lost 5
    # fixes and had 40 headings squeezed into 36 us while 5 fixes re-anchored them)
    rejected: list[str] = []
    lines = []
    for s in range(14):
        hh = "11" if s >= 6 else "12"
        lines += [_rmc(s, "5000.0000", 1.0).replace("$GPRMC,12", f"$GPRMC,{hh}"),
                  "$HCHDT,90.0,T"]
    d = NmeaDecoder(date_wait_s=0.0, reject=lambda what, why: rejected.append(what))
    out = [(t.name, m) for i, ln in enumerate(lines) for t, m in d.feed(_nmea(ln), 0.5 * i)]
    out += [(t.name, m) for t, m in d.flush()]
    assert [_iso(m["stamp_ns"])[11:19] for t, m in out if t == "gps"] == [
        *(f"12:00:0{s}" for s in range(6)), *(f"11:00:{s:02d}" for s in range(7, 14))]
    assert rejected == ["nmea: time jump"] and d.reanchors == 1 and d.clamped == 0
    heads = [_iso(m["stamp_ns"])[11:21] for t, m in out if t == "compass"]
    assert heads[-7:] == [f"11:00:{s:02d}.5" for s in range(7, 14)]


def test_a_late_sentence_before_midnight_does_not_roll_the_date_twice() -> None:
    # GGA only (fallback date): 00:00:00 then a late 23:59:59.5 must not put the day ahead
    lines = [_gga_at("235958.00"), _gga_at("235959.00"), _gga_at("000000.00"),
             _gga_at("235959.50"), _gga_at("000001.00"), _gga_at("000002.00")]
    _, fixes = _cycles(lines)
    assert [_iso(f["stamp_ns"]) for _, f in fixes] == [
        "2020-01-01T23:59:58.000Z", "2020-01-01T23:59:59.000Z", "2020-01-02T00:00:00.000Z",
        "2020-01-02T00:00:01.000Z", "2020-01-02T00:00:02.000Z"]


def _gga_at(hhmmss: str) -> str:
    return f"$GPGGA,{hhmmss},5000.0000,N,00400.0000,W,1,08,1.0,5.0,M,,M,,"


def test_magnetic_headings_get_the_latest_rmc_variation() -> None:
    d = NmeaDecoder(date_wait_s=0.0)
    out = []
    for i, ln in enumerate(["$GPHDM,200.5,M",  # before any RMC: no variation known
                            "$GPRMC,120000.00,A,5000.0000,N,00400.0000,W,1.0,90.0,010120,1.4,E,A",
                            "$GPHDM,200.5,M", "$GPHDG,182.1,,,2.0,W", "$GPHDT,123.4,T",
                            "$GPRMC,120001.00,V,,,,,,,010120,9.9,E,N",  # void: not taken
                            "$GPRMC,120002.00,A,5000.0000,N,00400.0000,W,1.0,90.0,010120,3.1,W,A",
                            "$GPHDG,182.1,,,,"]):
        out += d.feed(_nmea(ln), 0.1 * i)
    heads = [(m["reference"], m["variation_deg"]) for t, m in out if t.name == "compass"]
    assert heads == [("magnetic", None), ("magnetic", 1.4), ("magnetic", -2.0), ("true", None),
                     ("magnetic", -3.1)]


def test_impossible_fields_are_counted_not_wrapped() -> None:
    # a review fed these over UDP: headings were wrapped (400 -> 40), 99.9' of latitude became
    # 1.665 deg, 1e308 kn went out as a speed; each is now refused and counted
    rejected: defaultdict[str, int] = defaultdict(int)
    d = NmeaDecoder(fallback_date=dt.date(2020, 1, 1), date_wait_s=0.0,
                    reject=lambda what, why: rejected.__setitem__(what, rejected[what] + 1))
    lines = ["$GPRMC,120000.00,A,5000.0000,N,00400.0000,W,5.0,90.0,010120,,,A",
             "$HCHDT,400.0,T", "$HCHDT,-10.0,T", "$HCHDG,10.0,200.0,E,0.0,E",
             "$HCHDT,360.0,T",  # some compasses say 360 for north
             "$GPRMC,120001.00,A,5299.9999,N,00400.0000,W,5.0,90.0,010120,,,A",
             "$GPRMC,120002.00,A,5000.0000,N,00400.0000,W,1e308,90.0,010120,,,A",
             "$GPRMC,120003.00,A,5000.0000,N,00400.0000,W,-5,-720,010120,,,A",
             "$GPRMC,120004.00,A,5000.0000,N,00400.0000,W,5.0,90.0,010120,,,A"]
    out = []
    for i, ln in enumerate(lines):
        out += d.feed(_nmea(ln), 0.1 * i)
    out += d.flush()
    assert rejected["nmea: heading out of range"] == 3
    assert [m["heading_deg"] for t, m in out if t.name == "compass"] == [0.0]
    assert rejected["nmea: no fix"] == 1  # minutes >= 60: a position out of range
    assert rejected["nmea: implausible speed"] == 2
    assert rejected["nmea: implausible course"] == 1
    fixes = [m for t, m in out if t.name == "gps"]
    assert [f["lat_deg"] for f in fixes] == [50.0, 50.0, 50.0, 50.0]  # 12:00:00, :02, :03, :04
    kn5 = pytest.approx(5.0 * 1852 / 3600)
    assert [(f["speed_mps"], f["course_deg"]) for f in fixes] == [
        (kn5, 90.0), (None, 90.0), (None, None), (kn5, 90.0)]


def test_a_replay_waits_for_its_consumers_then_not_forever(shared) -> None:
    # `usv up` starts sensors ~1.4 s before fusion: a fast replay had lost its first 23 s
    s = SensorsSettings(driver="nmea", nmea_source=f"file:{shared / ZEUS}",
                        replay_speed=0.0, lockstep_with=["fusion", "monitor"],
                        lockstep_timeout_s=30.0)
    col = Collected(s)
    alive: list[str] = ["monitor"]
    col.ctx.alive = lambda: list(alive)
    r = Running(NmeaDriver(col.ctx), col)
    time.sleep(0.6)
    assert not col.msgs and col.ctx.status == {"waiting_for": ["fusion"]}
    alive.append("fusion")
    r.thread.join(10.0)
    assert len(col.of("gps")) == 147  # every fix of the log, from its first
    col = Collected(dataclasses.replace(s, lockstep_timeout_s=0.3))
    t0 = time.monotonic()
    NmeaDriver(col.ctx).run()  # nobody comes: it starts after the timeout
    assert time.monotonic() - t0 >= 0.3 and len(col.of("gps")) == 147
    col = Collected(s)  # stopped while it waits: within the stop budget
    r = Running(NmeaDriver(col.ctx), col)
    time.sleep(0.3)
    assert r.close() < 2.0 and not col.msgs


def test_one_cycle_an_hour_ahead_costs_that_cycle_only() -> None:
    # the review's UDP feed: GGA + RMC of one cycle stamped 13:00:08 among 12:00:xx ones; its
    # two sentences agree with each other, which must not pass for a confirmation
    rejected: list[str] = []
    d = NmeaDecoder(fallback_date=dt.date(2020, 1, 1), date_wait_s=0.0,
                    reject=lambda what, why: rejected.append(what))
    out = []
    for s in range(15):
        hh = 13 if s == 8 else 12
        cycle = [_gga(s, "5000.0000").replace("$GPGGA,12", f"$GPGGA,{hh}"),
                 _rmc(s, "5000.0000", 1.0).replace("$GPRMC,12", f"$GPRMC,{hh}"),
                 "$HCHDT,90.0,T"]
        for k, ln in enumerate(cycle):
            out += d.feed(_nmea(ln), s + 0.1 * k)
    out += d.flush()
    secs = [_iso(m["stamp_ns"])[11:19] for t, m in out if t.name == "gps"]
    assert "13:00:08" not in secs and secs[-1] == "12:00:14" and len(secs) == 14
    heads = [_iso(m["stamp_ns"])[11:19] for t, m in out if t.name == "compass"]
    assert heads == [f"12:00:{s:02d}" for s in range(15)]  # the one after 13:00:08 too
    assert rejected == ["nmea: time jump"]
