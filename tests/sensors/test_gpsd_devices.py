"""Several receivers on one gpsd: each stream (fixes, headings) follows one device."""

from __future__ import annotations

import datetime as dt
import json
import logging
import socket
import threading

import pytest
from driver_harness import Collected, Running

from services.sensors.drivers.gpsd import GpsdDriver
from services.sensors.drivers.gpsd_decode import GpsdDecoder
from services.sensors.settings import SensorsSettings
from usv.procs import wait_until

A, B = "/dev/ttyUSB0", "/dev/ttyUSB1"
BASE = dt.datetime(2024, 5, 1, 12, 0, 0, tzinfo=dt.UTC)


def _iso(s: float) -> str:
    return (BASE + dt.timedelta(seconds=s)).isoformat().replace("+00:00", "Z")


def two_receivers(n: int = 20) -> list[tuple[float, dict]]:
    """A on the second, B 0.2 s later but delivered first every other second (the audit's
    gpsd_two_devices.py); each with its own SKY, B with a compass (ATT) too."""
    out: list[tuple[float, dict]] = []
    for k in range(n):
        a = [{"class": "TPV", "device": A, "mode": 3, "time": _iso(k), "lat": 50.0, "lon": -4.0},
             {"class": "SKY", "device": A, "hdop": 0.9, "uSat": 9}]
        b = [{"class": "TPV", "device": B, "mode": 3, "time": _iso(k + 0.2), "lat": 50.00001,
              "lon": -4.0}, {"class": "SKY", "device": B, "hdop": 2.5, "uSat": 4},
             {"class": "ATT", "device": B, "heading": 90.0 + k}]
        out += [(float(k), r) for r in (b + a if k % 2 else a + b)]
    return out


def _feed(d: GpsdDecoder, reports: list[tuple[float, dict]]) -> list[tuple[str, dict]]:
    return [(t.name, m) for recv, r in reports for t, m in d.feed(json.dumps(r), recv)]


def test_fixes_follow_the_first_device_with_a_fix_headings_the_first_with_a_heading() -> None:
    # were: 30 of the 40 fixes of both out as one "gpsd" stream (10 refused as going back),
    # with A's and B's hdop and satellites mixed
    rejected: list[str] = []
    d = GpsdDecoder(reject=lambda what, _why: rejected.append(what))
    out = _feed(d, two_receivers())
    fixes = [m for t, m in out if t == "gps"]
    assert [f["stamp_ns"] for f in fixes] == [
        int((BASE + dt.timedelta(seconds=k)).timestamp()) * 10**9 for k in range(20)]
    assert {f["lat_deg"] for f in fixes} == {50.0}
    # A's own SKY (none before A's first fix), never B's
    assert [(f["hdop"], f["num_sats"]) for f in fixes[1:]] == [(0.9, 9)] * 19
    assert [m["heading_deg"] for t, m in out if t == "compass"] == [90.0 + k for k in range(20)]
    assert rejected == [] and d.devices == {"fix": A, "heading": B}
    assert d.ignored_devices == {B: 20 + 20}  # B's TPVs and SKYs (A reported the first fix)


def test_a_configured_device_is_the_only_one_followed() -> None:
    d = GpsdDecoder(device=B)
    out = _feed(d, two_receivers())
    fixes = [m for t, m in out if t == "gps"]
    assert len(fixes) == 20 and {f["lat_deg"] for f in fixes} == {50.00001}
    assert {(f["hdop"], f["num_sats"]) for f in fixes[1:]} == {(2.5, 4)}
    assert d.ignored_devices == {A: 40} and len([t for t, _ in out if t == "compass"]) == 20


def test_the_driver_watches_the_configured_device_and_names_the_ignored(caplog) -> None:
    srv = socket.create_server(("127.0.0.1", 0))
    watch: list[bytes] = []

    def serve() -> None:
        for _ in range(2):  # with and without gpsd_device
            try:
                conn, _ = srv.accept()
            except OSError:  # the test is over
                return
            with conn:
                watch.append(conn.recv(4096))
                conn.sendall("".join(json.dumps(r) + "\n" for _, r in two_receivers(3)).encode())
                conn.recv(1)  # until the client leaves

    threading.Thread(target=serve, daemon=True).start()
    port = srv.getsockname()[1]
    try:
        for device in (A, ""):
            col = Collected(SensorsSettings(driver="gpsd", gpsd_port=port, gpsd_device=device))
            drv = GpsdDriver(col.ctx)
            with caplog.at_level(logging.INFO, logger="services.sensors.drivers.gpsd"):
                r = Running(drv, col)
                try:
                    assert wait_until(lambda: len(col.of("gps")) == 3, 5.0)  # noqa: B023
                finally:
                    assert r.close() < 2.0
            # B's TPVs and SKYs; with A configured its headings (ATT) too
            assert drv.details()["ignored_devices"] == {B: 9 if device else 6}
    finally:
        srv.close()
    assert watch == [b'?WATCH={"enable":true,"json":true,"nmea":true,"device":"/dev/ttyUSB0"};\n',
                     b'?WATCH={"enable":true,"json":true,"nmea":true};\n']
    ignored = [r.getMessage() for r in caplog.records if "ignored" in r.getMessage()]
    assert len(ignored) == 2 and all(B in m for m in ignored)  # once per driver, naming B


@pytest.mark.parametrize("device", [" /dev/ttyUSB0", "/dev/tty\nUSB0"])
def test_a_device_path_with_spaces_or_control_characters_is_refused(device: str) -> None:
    with pytest.raises(ValueError, match="gpsd_device"):
        SensorsSettings(driver="gpsd", gpsd_device=device)


def _serve_once(lines: list[dict]) -> tuple[socket.socket, int]:
    """A gpsd stand-in: to each client, ``lines`` as JSON, then silence until it leaves."""
    srv = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:  # the test is over
                return
            with conn:
                conn.recv(4096)  # the WATCH
                conn.sendall("".join(json.dumps(r) + "\n" for r in lines).encode())
                conn.recv(1)

    threading.Thread(target=serve, daemon=True).start()
    return srv, srv.getsockname()[1]


@pytest.mark.parametrize(("device", "want"), [
    ("", [
        "WARNING gpsd says: No such device as /dev/ttyX",  # once: the same again is not news
        "INFO gpsd: fixes from /dev/ttyUSB0",
        # B's TPV: its fix ignored, its heading the first: followed (logged, as ever, first)
        "INFO gpsd: headings from /dev/ttyUSB1",
        "WARNING gpsd: reports of /dev/ttyUSB1 ignored (following /dev/ttyUSB0, /dev/ttyUSB1; "
        "gpsd_device chooses)",
        "WARNING gpsd: reports of /dev/ttyUSB0 ignored (following /dev/ttyUSB0, /dev/ttyUSB1; "
        "gpsd_device chooses)",  # A's ATT: the headings follow B
        "WARNING gpsd says: unknown command",
        "WARNING gpsd says: No such device as /dev/ttyX",  # news again after another
    ]),
    (A, [
        "INFO gpsd: fixes from /dev/ttyUSB0",  # configured: at the first line
        "INFO gpsd: headings from /dev/ttyUSB0",
        "WARNING gpsd says: No such device as /dev/ttyX",
        "WARNING gpsd: reports of /dev/ttyUSB1 ignored (following /dev/ttyUSB0; gpsd_device "
        "chooses)",
        "WARNING gpsd says: unknown command",
        "WARNING gpsd says: No such device as /dev/ttyX",
    ]),
])
def test_the_driver_logs_devices_and_gpsd_errors_once_each(caplog, device: str,
                                                           want: list[str]) -> None:
    no_dev = {"class": "ERROR", "message": "No such device as /dev/ttyX"}
    lines = [
        {"class": "VERSION", "release": "3.22"}, no_dev, no_dev,
        {"class": "TPV", "device": A, "mode": 3, "time": _iso(0), "lat": 50.0, "lon": -4.0},
        {"class": "TPV", "device": B, "mode": 3, "time": _iso(0.2), "lat": 50.0, "lon": -4.0,
         "heading": 10.0},
        {"class": "SKY", "device": B, "hdop": 2.5, "uSat": 4},
        {"class": "ATT", "device": A, "heading": 20.0},
        {"class": "TPV", "device": A, "mode": 3, "time": _iso(1), "lat": 50.0, "lon": -4.0},
        {"class": "ERROR", "message": "unknown command"}, no_dev,
    ]
    srv, port = _serve_once(lines)
    try:
        col = Collected(SensorsSettings(driver="gpsd", gpsd_port=port, gpsd_device=device))
        drv = GpsdDriver(col.ctx)
        with caplog.at_level(logging.INFO, logger="services.sensors.drivers.gpsd"):
            r = Running(drv, col)
            try:
                assert wait_until(lambda: drv.decoder.classes.total() == len(lines), 5.0)
            finally:
                assert r.close() < 2.0
    finally:
        srv.close()
    assert [f"{r.levelname} {r.getMessage()}" for r in caplog.records
            if r.name == "services.sensors.drivers.gpsd"
            and not r.getMessage().startswith("connected to")] == want
