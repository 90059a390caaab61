"""The gpsd driver against a small gpsd-speaking server on loopback: the handshake (VERSION,
then ?WATCH), TPV → fixes, ATT → headings, junk counted, reconnection."""

from __future__ import annotations

import datetime as dt
import json
import logging
import socket
import threading
import time

import pynmea2
import pytest
from driver_harness import Collected, Running

from services.sensors.drivers.gpsd import GpsdDriver
from services.sensors.drivers.gpsd_decode import GpsdDecoder, parse_time_ns
from services.sensors.drivers.nmea_decode import NoHeading, heading_of
from services.sensors.settings import SensorsSettings
from usv.procs import wait_until

REPORTS = [
    {"class": "DEVICES", "devices": [{"class": "DEVICE", "path": "/dev/ttyUSB0"}]},
    {"class": "TPV", "device": "/dev/ttyUSB0", "mode": 1, "time": "2024-05-01T10:00:00.000Z"},
    {"class": "TPV", "device": "/dev/ttyUSB0", "mode": 3, "status": 2,
     "time": "2024-05-01T10:00:01.000Z", "lat": 50.3574, "lon": -4.1521, "altMSL": 3.5,
     "epx": 3.92, "epy": 3.92, "speed": 1.5, "track": 60.0},
    {"class": "SKY", "hdop": 0.9},
    {"class": "ATT", "device": "/dev/ttyUSB0", "time": "2024-05-01T10:00:01.100Z",
     "heading": 61.5},
    {"class": "TPV", "mode": 2, "time": "2024-05-01T10:00:02.000Z", "lat": 50.3575,
     "lon": -4.1520, "eph": 4.9},
    {"class": "ATT", "device": "/dev/ttyUSB0", "mheading": 59.0},  # no time: latest TPV's + dt
    {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.500Z", "lat": 50.0, "lon": -4.0},
]


class FakeGpsd:
    """Speaks gpsd's side of the protocol: VERSION on connect, reports after ?WATCH."""

    def __init__(self) -> None:
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.watch: list[str] = []
        self.connections = 0
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.srv.accept()
            except OSError:
                return
            self.connections += 1
            with conn:
                conn.sendall(b'{"class":"VERSION","release":"3.25","proto_major":3,'
                             b'"proto_minor":15}\n')
                self._talk(conn)

    def _talk(self, conn: socket.socket) -> None:
        """After VERSION: read the WATCH, send the reports (a subclass: its own talk)."""
        conn.settimeout(5.0)
        self.watch.append(conn.recv(4096).decode())
        body = "".join(json.dumps(r) + "\n" for r in REPORTS) + "{not json\n"
        conn.sendall(body.encode())
        if self.connections == 1:
            return  # hang up: the driver must reconnect
        try:
            conn.recv(1)  # keep the second connection open until the client leaves
        except OSError:
            pass

    def close(self) -> None:
        self.srv.close()


def test_gpsd_driver_end_to_end() -> None:
    gpsd = FakeGpsd()
    col = Collected(SensorsSettings(driver="gpsd", gpsd_host="127.0.0.1", gpsd_port=gpsd.port))
    drv = GpsdDriver(col.ctx)
    r = Running(drv, col)
    try:
        assert wait_until(lambda: gpsd.connections >= 2 and len(col.of("gps")) >= 2, 10.0)
        assert wait_until(lambda: col.states[-1] == "running", 5.0)
    finally:
        assert r.close() < 2.0  # the 2 s stop budget
        gpsd.close()
    assert gpsd.watch[0].startswith('?WATCH={"enable":true,"json":true,"nmea":true}')
    assert drv.link.reconnects >= 1 and "degraded" in col.states
    fixes = col.of("gps")[:2]  # the second connection sends the same reports: all too old
    assert [f["stamp_ns"] for f in fixes] == [parse_time_ns("2024-05-01T10:00:01Z"),
                                              parse_time_ns("2024-05-01T10:00:02Z")]
    f = fixes[0]
    assert (f["lat_deg"], f["lon_deg"], f["alt_m"]) == (50.3574, -4.1521, 3.5)
    assert f["fix_quality"] == 2  # gpsd status 2: DGPS
    assert f["accuracy_m"] == pytest.approx(2.0)  # epx/epy are 95 %: 3.92 / 1.96
    assert (f["speed_mps"], f["course_deg"]) == (1.5, 60.0)
    assert fixes[1]["accuracy_m"] == pytest.approx(2.0) and fixes[1]["speed_mps"] is None
    heads = col.of("compass")[:2]
    assert [(h["heading_deg"], h["reference"]) for h in heads] == [(61.5, "true"),
                                                                    (59.0, "magnetic")]
    t2 = parse_time_ns("2024-05-01T10:00:02Z")
    assert t2 <= heads[1]["stamp_ns"] < t2 + 500_000_000
    assert col.rejected["gpsd: no fix"] >= 1  # mode 1
    assert col.rejected["gpsd: bad json"] >= 1
    assert col.rejected["gps_fix: time went backwards"] >= 1  # 10:00:01.5 after 10:00:02


def test_gpsd_not_running_is_degraded_and_retried() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    col = Collected(SensorsSettings(driver="gpsd", gpsd_port=port, retry_max_s=0.5))
    r = Running(GpsdDriver(col.ctx), col)
    assert wait_until(lambda: col.ctx.status.get("attempts", 0) >= 2, 5.0)
    assert col.ctx.state == "degraded" and "refused" in col.ctx.status["error"].lower()
    assert r.close() < 2.0  # the 2 s stop budget


def test_gpsd_reports_longer_than_an_nmea_line_are_read() -> None:
    # a 50-satellite SKY (5,187 bytes) in MSS-sized segments passed the 4,096 bytes of the
    # NMEA sources: cut, counted as bad json, and the fixes had no num_sats/hdop
    sats = [{"PRN": p, "gnssid": g, "svid": p, "el": 45.0, "az": 180.0, "ss": 38.0,
             "used": True, "health": 1} for g, n in ((0, 14), (2, 12), (3, 14), (6, 10))
            for p in range(1, n + 1)]
    sky = json.dumps({"class": "SKY", "device": "/dev/ttyACM0", "hdop": 0.7,
                      "nSat": len(sats), "satellites": sats}) + "\r\n"
    junk = "{" + "x" * 20000 + "}\r\n"  # beyond gpsd's 10,240: cut and counted

    def tpv(s: int) -> bytes:
        return (json.dumps({"class": "TPV", "mode": 3, "time": f"2024-05-01T12:00:{s:02d}.000Z",
                            "lat": 50.1, "lon": -4.1}) + "\r\n").encode()

    srv = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        conn, _ = srv.accept()
        with conn:
            conn.recv(100)
            for k, part in enumerate((sky.encode(), junk.encode())):
                for i in range(0, len(part), 1448):
                    conn.sendall(part[i:i + 1448])
                    time.sleep(0.01)
                conn.sendall(tpv(k))
            conn.recv(1)  # until the client leaves

    threading.Thread(target=serve, daemon=True).start()
    col = Collected(SensorsSettings(driver="gpsd", gpsd_port=srv.getsockname()[1]))
    drv = GpsdDriver(col.ctx)
    run = Running(drv, col)
    try:
        assert wait_until(lambda: len(col.of("gps")) == 2, 5.0)
    finally:
        run.close()
        srv.close()
    assert len(sky) > 5000 and drv.decoder.classes["SKY"] == 1
    assert [(m["num_sats"], m["hdop"]) for m in col.of("gps")] == [(50, 0.7)] * 2
    assert drv.details()["overlong_lines"] == 1


@pytest.mark.parametrize("status, quality", [(None, 1), (0, 1), (1, 1), (2, 2), (3, 4), (4, 5),
                                             (5, 6), (6, 1), (7, 7), (8, 8), (9, 3)])
def test_gpsd_status_maps_to_gga_fix_quality(status, quality) -> None:
    # gps.h: 5 STATUS_DR (dead reckoning alone: fusion refuses it), 6 STATUS_GNSSDR (a GNSS fix
    # aided by dead reckoning: a fix), 8 STATUS_SIM (simulated)
    tpv = {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0}
    if status is not None:
        tpv["status"] = status
    (topic, fix), = GpsdDecoder().feed(json.dumps(tpv), 0.0)
    assert topic.name == "gps" and fix["fix_quality"] == quality


def test_gpsd_magnetic_heading_gets_the_latest_tpv_magvar() -> None:
    d = GpsdDecoder()
    tpv = {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0, "magvar": -1.6}
    lines = [tpv, {"class": "ATT", "mheading": 59.0}, {"class": "ATT", "heading": 61.0},
             {"class": "ATT", "mheading": 59.5, "magvar": -1.5}]
    out = [m for i, ln in enumerate(lines) for t, m in d.feed(json.dumps(ln), 0.1 * i)
           if t.name == "compass"]
    assert [(m["reference"], m["variation_deg"]) for m in out] == [
        ("magnetic", -1.6), ("true", None), ("magnetic", -1.5)]


def test_gpsd_one_tpv_off_its_receive_time_is_refused() -> None:
    # one TPV from 2060, then the receiver runs on in 2024: the 2060 one is off the time base
    # by its receive time (the rule the NMEA decoder shares) and refused, once per cycle
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))

    def tpv(t: str) -> str:
        return json.dumps({"class": "TPV", "mode": 3, "time": t, "lat": 50.0, "lon": -4.0})

    times = ["2024-05-01T10:00:00.000Z", "2060-05-01T10:00:01.000Z",
             *[f"2024-05-01T10:00:{s:02d}.000Z" for s in range(2, 10)]]
    # gpsd reports each cycle three times here (a TPV after each sentence): the repeats are
    # neither fixes nor rejections
    stamps = [m["stamp_ns"] for i, t in enumerate(times) for _ in range(3)
              for _, m in d.feed(tpv(t), float(i))]
    assert rejected == ["gpsd: time jump"]
    assert d.reanchors == 0 and d.repeats == 2 * len(times) and d.time_jumps == 1
    assert stamps == [parse_time_ns(t) for t in times[:1] + times[2:]]


def test_gpsd_tpv_an_hour_ahead_does_not_move_the_headings() -> None:
    # the +3603 s TPV was published, the 45 headings after it stamped 3603.1... then crept on
    # 1 us at a time, and 4 good fixes were refused as going backwards until re-anchoring
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    t0 = parse_time_ns("2024-05-01T12:00:00.000Z")
    fixes, heads = [], []
    for k in range(10):
        t = dt.datetime(2024, 5, 1, 12, 0, 0, tzinfo=dt.UTC) + dt.timedelta(
            seconds=k + (3600 if k == 3 else 0))
        tpv = {"class": "TPV", "mode": 3, "time": t.isoformat().replace("+00:00", "Z"),
               "lat": 52.1, "lon": 4.5}
        fixes += [m["stamp_ns"] - t0 for _, m in d.feed(json.dumps(tpv), float(k))]
        for j in range(1, 10):
            heads += [m["stamp_ns"] - t0 for _, m in
                      d.feed(json.dumps({"class": "ATT", "heading": 10.0}), k + j / 10)]
    assert fixes == [k * 10**9 for k in range(10) if k != 3]
    assert heads == [round((k + j / 10) * 1e9) for k in range(10) for j in range(1, 10)]
    assert rejected == ["gpsd: time jump"] and d.clamped == 0


def test_gpsd_time_that_moves_for_good_is_followed() -> None:
    # the first TPV was the wrong one: the second on the new time confirms the jump back, and
    # the stamps follow at once (no run of 5 fixes refused first)
    d = GpsdDecoder()
    times = ["2024-05-01T11:00:00.000Z",
             *[f"2024-05-01T10:00:{s:02d}.000Z" for s in range(1, 5)]]
    stamps = [m["stamp_ns"] for i, t in enumerate(times) for _, m in d.feed(json.dumps(
        {"class": "TPV", "mode": 3, "time": t, "lat": 50.0, "lon": -4.0}), float(i))]
    assert stamps == [parse_time_ns(t) for t in times[:1] + times[2:]]
    assert d.reanchors == 1 and d.time_jumps == 2


def _nmea(body: str) -> str:
    """A sentence with its checksum (XOR of the characters between $ and *)."""
    x = 0
    for ch in body[1:]:
        x ^= ord(ch)
    return f"{body}*{x:02X}"


def test_gpsd_relayed_nmea_headings_until_gpsd_sends_att() -> None:
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    tpv = {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0, "magvar": -1.5}
    feed = [(0.0, _nmea("$HEHDT,100.0,T")),  # before any time: skipped
            (0.1, json.dumps(tpv)),
            (0.2, _nmea("$HEHDT,100.5,T")), (0.2, _nmea("$SDHDG,229.8,1.0,W,1.3,E")),
            (0.3, _nmea("$HCHDM,59.0,M")),
            (0.3, _nmea("$GPGGA,100001.00,5000.0,N,00400.0,W,1,9,1.0,,M,,M,,")),
            (0.4, _nmea("$HEHDT,101.0,T")[:-2] + "00"),  # bad checksum
            (0.5, json.dumps({"class": "ATT", "heading": 102.0})),
            (0.5, json.dumps({"class": "ATT", "heading": 102.5})),  # an untimed ATT: same rule
            (0.6, _nmea("$HEHDT,103.0,T"))]  # gpsd reports headings itself now: not used
    out = [m for recv, line in feed for t, m in d.feed(line, recv) if t.name == "compass"]
    t1 = parse_time_ns("2024-05-01T10:00:01Z")
    assert [(m["heading_deg"], m["reference"], m["variation_deg"], m["stamp_ns"] - t1)
            for m in out] == [
        (100.5, "true", None, 100_000_000),
        (228.8, "magnetic", 1.3, 100_001_000),  # deviation 1.0 W applied; same read: +1 µs
        (59.0, "magnetic", -1.5, 200_000_000),  # no variation of its own: the TPV's
        (102.0, "true", None, 400_000_000), (102.5, "true", None, 400_001_000)]
    assert out[0]["source"] == "gpsd.HE" and d.clamped == 2
    assert rejected == ["gpsd: heading before any time", "gpsd: bad NMEA"]
    assert d.classes["NMEA"] == 7


def test_gpsd_relayed_sentence_behind_a_tag_block_is_read() -> None:
    """NMEA 4 tag blocks (a multiplexer's source and time) ahead of a relayed sentence: the
    sentence is read; it is not bad JSON."""
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    d.feed(json.dumps({"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z",
                       "lat": 50.0, "lon": -4.0}), 0.1)
    out = d.feed("\\s:GP0001,c:1714557601*5A\\" + _nmea("$HEHDT,100.5,T"), 0.2)
    assert [m["heading_deg"] for t, m in out if t.name == "compass"] == [100.5]
    d.feed("\\s:broken", 0.3)  # no closing backslash: not a sentence, and not JSON either
    assert rejected == ["gpsd: bad json"] and d.classes["NMEA"] == 1


def test_json_nested_too_deep_is_bad_json_not_a_crash() -> None:
    # json.loads raises RecursionError, not ValueError, on 1,500 "[": it left the decoder
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    assert d.feed("[" * 1500, 0.0) == []
    tpv = {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0}
    assert [t.name for t, _ in d.feed(json.dumps(tpv), 0.1)] == ["gps"]
    assert rejected == ["gpsd: bad json"]


def test_non_finite_heading_fields_count_as_empty() -> None:
    # shared by the NMEA and gpsd decoders: "nan" is no heading, an "inf" variation no variation
    with pytest.raises(NoHeading):
        heading_of("HDT", pynmea2.parse(_nmea("$HEHDT,nan,T")))
    hdg = pynmea2.parse(_nmea("$HCHDG,10.0,1.0,E,inf,E"))
    assert heading_of("HDG", hdg) == (11.0, "magnetic", None)


def test_a_tpv_heading_also_ends_the_relayed_ones() -> None:
    d = GpsdDecoder()
    tpv = {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0}
    feed = [(0.1, json.dumps(tpv)), (0.2, _nmea("$HEHDT,100.5,T")),
            (1.1, json.dumps({**tpv, "time": "2024-05-01T10:00:02.000Z", "heading": 101.0})),
            (1.2, _nmea("$HEHDT,101.5,T"))]  # gpsd's own headings now: not used
    out = [m["heading_deg"] for recv, line in feed for t, m in d.feed(line, recv)
           if t.name == "compass"]
    assert out == [100.5, 101.0]


def test_gpsd_impossible_values_are_refused_as_by_the_nmea_decoder() -> None:
    # were published: speed 1e6 as it was, track -30 as course 330, ATT heading 725 as 5, and
    # a magvar of 500 on every later magnetic heading (each then failing the schema)
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    tpv = {"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0, "speed": 1e6, "track": -30.0, "magvar": 500.0}
    [(_, fix)] = d.feed(json.dumps(tpv), 1.0)
    assert fix["speed_mps"] is None and fix["course_deg"] is None  # the position is kept
    assert d.feed(json.dumps({"class": "ATT", "heading": 725.0}), 1.1) == []
    [(_, head)] = d.feed(json.dumps({"class": "ATT", "mheading": 20.0}), 1.2)
    assert head["variation_deg"] is None
    [(_, head)] = d.feed(json.dumps({"class": "ATT", "mheading": 20.0, "magvar": -181.0}), 1.3)
    assert head["variation_deg"] is None
    assert rejected == ["gpsd: implausible variation", "gpsd: implausible speed",
                        "gpsd: implausible course", "gpsd: heading out of range",
                        "gpsd: implausible variation"]


def test_a_track_a_hair_below_zero_is_a_course_of_zero() -> None:
    # -1e-17 % 360 is 360.0, which gps_fix's course_deg (< 360) refuses: the whole fix was lost
    d = GpsdDecoder()
    tpv = {"class": "TPV", "mode": 2, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
           "lon": -4.0, "track": -1e-17, "speed": 1.0}
    [(_, fix)] = d.feed(json.dumps(tpv), 0.0)
    assert fix["course_deg"] == 0.0


def test_each_connection_to_gpsd_is_logged(caplog: pytest.LogCaptureFixture) -> None:
    # a journey: after gpsd came back, the service log still ended on "cannot open ...;
    # retry in 4.0 s" while fixes flowed (the NMEA driver logs each open, gpsd's did not)
    gpsd = FakeGpsd()
    caplog.set_level(logging.INFO, logger="services.sensors.drivers.gpsd")
    col = Collected(SensorsSettings(driver="gpsd", gpsd_port=gpsd.port, retry_max_s=0.5))
    r = Running(GpsdDriver(col.ctx), col)
    try:
        assert wait_until(lambda: gpsd.connections >= 2 and col.states[-1] == "running", 10.0)
    finally:
        assert r.close() < 2.0
        gpsd.close()
    opened = [m for m in caplog.messages if m == f"connected to gpsd tcp:127.0.0.1:{gpsd.port}"]
    assert len(opened) == 2
