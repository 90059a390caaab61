"""The sensors service as a real process on a real router: the simulated vessel publishes every
topic faster than real time, follows a PATH to its goal, and stops within 2 s of SIGTERM; a
serial NMEA device that disappears shows as "degraded" on the service's health."""

from __future__ import annotations

import copy
import math
import os
import pty
import threading
import time

from schemas.registry import COMPASS, GPS, HEALTH, IMU, PATH, TRUTH, load_schema
from usv import procs
from usv.bus import Bus
from usv.procs import wait_until
from usv.session import ZenohSettings, open_session


def test_simulated_vessel_live(router, tmp_path) -> None:
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    seen: dict[str, list[dict]] = {}
    for topic in (GPS, IMU, COMPASS, TRUTH, HEALTH):
        bus.subscribe(topic, lambda t, m: seen.setdefault(t.name, []).append(m))
    log = tmp_path / "sensors.log"
    p = procs.spawn_service("sensors", router, extra=["--speed-factor", "25", "--seed", "3"],
                            log=log)
    try:
        assert wait_until(lambda: len(seen.get("truth", [])) > 50, 20), log.read_text()
        first = seen["truth"][-1]
        assert first["state"] == "holding"
        # a plan: 40 m east of where the vessel is
        path = copy.deepcopy(load_schema("plan_path")["examples"][0])
        e, n = first["east_m"], first["north_m"]
        path["en_m"] = [[e, n], [e + 40.0, n]]
        pub = bus.publisher(PATH)
        pub.put(path)
        assert wait_until(lambda: seen["truth"][-1]["state"] == "following", 5)
        assert wait_until(lambda: seen["truth"][-1]["state"] == "arrived", 20), log.read_text()
        end = seen["truth"][-1]
        assert math.dist((end["east_m"], end["north_m"]), (e + 40.0, n)) <= 4.0
        # faster than real time: sim seconds per wall second, from the health heartbeat
        def health() -> list[dict]:
            return [m for m in seen.get("health", []) if m["service"] == "sensors"]

        assert wait_until(lambda: len(health()) >= 3, 10)
        h = health()
        assert h[-1]["state"] == "running" and h[-1]["details"]["driver"] == "sim"
        rate = (h[-1]["stamp_ns"] - h[0]["stamp_ns"]) / 1e9 / (h[-1]["uptime_s"] - h[0]["uptime_s"])
        assert rate > 10.0
        n_imu, n_gps = len(seen["imu"]), len(seen["gps"])
        assert 40 < n_imu / n_gps < 60 and len(seen["compass"]) > 5 * n_gps
        assert all(b["stamp_ns"] > a["stamp_ns"] for a, b in zip(seen["imu"], seen["imu"][1:],
                                                                  strict=False))
        elapsed = procs.stop(p, grace=5.0)
        assert elapsed < 2.0 and p.returncode == 0, log.read_text()
    finally:
        procs.stop(p)
        session.close()


def test_serial_loss_reported_on_health(router, tmp_path) -> None:
    master, slave = pty.openpty()
    dev = os.ttyname(slave)
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    health: list[dict] = []
    gps: list[dict] = []
    bus.subscribe(HEALTH, lambda t, m: health.append(m))
    bus.subscribe(GPS, lambda t, m: gps.append(m))
    log = tmp_path / "sensors.log"
    env = {"USV_SENSORS_DRIVER": "nmea", "USV_SENSORS_NMEA_SOURCE": f"serial:{dev}",
           "USV_SENSORS_RETRY_MAX_S": "1"}
    p = procs.spawn_service("sensors", router, env=env, log=log)
    try:
        assert wait_until(lambda: any(m["service"] == "sensors" for m in health), 20), \
            log.read_text()
        for s in range(10):
            body = f"GPRMC,0947{s:02d},A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A"
            x = 0
            for ch in body:
                x ^= ord(ch)
            os.write(master, f"${body}*{x:02X}\r\n".encode())
            time.sleep(0.02)
        assert wait_until(lambda: len(gps) >= 8, 10), log.read_text()
        os.close(slave)
        os.close(master)
        assert wait_until(lambda: health[-1]["state"] == "degraded", 10), log.read_text()
        assert "error" in health[-1]["details"]
        elapsed = procs.stop(p, grace=5.0)
        assert elapsed < 2.0 and p.returncode == 0, log.read_text()
    finally:
        procs.stop(p)
        session.close()


def _rmc(s: int) -> bytes:
    body = f"GPRMC,0948{s % 60:02d},A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A"
    x = 0
    for ch in body:
        x ^= ord(ch)
    return f"${body}*{x:02X}\r\n".encode()


def test_a_line_of_garbage_is_degraded_not_running(router, tmp_path) -> None:
    # a wrong baud rate: lines keep coming, every one refused; the service said "running"
    master, slave = pty.openpty()
    dev = os.ttyname(slave)
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    health: list[dict] = []
    bus.subscribe(HEALTH, lambda t, m: health.append(m) if m["service"] == "sensors" else None)
    log = tmp_path / "sensors.log"
    env = {"USV_SENSORS_DRIVER": "nmea", "USV_SENSORS_NMEA_SOURCE": f"serial:{dev}",
           "USV_SENSORS_IDLE_TIMEOUT_S": "1"}
    p = procs.spawn_service("sensors", router, env=env, log=log)
    garbage = b"\xf0\x0f\xa5Z\x81~\x13\xc0\r\n"
    line = [_rmc]  # what the device sends, 20 lines a second until stopped
    stop = threading.Event()

    def device() -> None:
        k = 0
        while not stop.wait(0.05):
            os.write(master, line[0](k))
            k += 1

    feeder = threading.Thread(target=device, daemon=True)
    try:
        assert wait_until(lambda: bool(health), 20), log.read_text()
        feeder.start()
        assert wait_until(lambda: health[-1]["state"] == "running", 10)
        line[0] = lambda k: garbage
        assert wait_until(lambda: health[-1]["state"] == "degraded", 10), log.read_text()
        assert "no valid NMEA sentence" in health[-1]["details"]["error"]
        assert health[-1]["details"]["garbled"] == 1
        line[0] = _rmc  # the right baud rate again
        assert wait_until(lambda: health[-1]["state"] == "running", 10), log.read_text()
        assert "Traceback" not in log.read_text()
        elapsed = procs.stop(p, grace=5.0)
        assert elapsed < 2.0 and p.returncode == 0, log.read_text()
    finally:
        stop.set()
        if feeder.is_alive():
            feeder.join(2)
        procs.stop(p)
        session.close()
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass


def test_unencodable_driver_messages_are_counted_not_a_crash_loop(router, tmp_path) -> None:
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    health: list[dict] = []
    compass: list[dict] = []
    bus.subscribe(HEALTH, lambda t, m: health.append(m) if m["service"] == "sensors" else None)
    bus.subscribe(COMPASS, lambda t, m: compass.append(m))
    log = tmp_path / "sensors.log"
    here = os.path.dirname(__file__)
    env = {"USV_SENSORS_DRIVER": "far_future_driver:FarFutureCompass",
           "PYTHONPATH": os.pathsep.join([str(procs.ROOT), here])}
    p = procs.spawn_service("sensors", router, env=env, log=log)
    try:
        # the driver goes on to good headings (an uncaught error would restart it forever)
        assert wait_until(lambda: len(compass) >= 3, 20), log.read_text()
        assert wait_until(lambda: health and health[-1]["published"].get("compass_heading"), 10)
        h = health[-1]
        assert h["rejected"] == {"compass_heading: invalid from driver": 1,
                                 "compass_heading: unencodable from driver": 1}
        assert h["state"] == "running" and "error" not in h["details"]
        assert all(b["stamp_ns"] > a["stamp_ns"] >= 2 for a, b in zip(compass, compass[1:],
                                                                       strict=False))
        assert "driver failed" not in log.read_text()
    finally:
        procs.stop(p)
        session.close()


def test_several_sensors_services_by_instance(router, tmp_path) -> None:
    """A GPS and a compass on two devices: two sensors processes, told apart by `instance` on
    the health and liveliness keys (usv status, the monitor's service_lost alerts)."""
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    health: dict[str, dict] = {}
    bus.subscribe(HEALTH, lambda _t, m: health.__setitem__(m["service"], m))
    running = [procs.spawn_service("sensors", router, extra=["--instance", name],
                                   log=tmp_path / f"{name}.log") for name in ("gps", "compass")]
    bad = procs.spawn_service("sensors", router, extra=["--instance", "a/b"],
                              log=tmp_path / "bad.log")
    try:
        names = {"sensors-gps", "sensors-compass"}
        assert wait_until(lambda: names <= set(bus.alive_services(0.5)), 30), (
            (tmp_path / "gps.log").read_text())
        assert wait_until(lambda: names <= set(health), 10), health.keys()
        assert "sensors" not in bus.alive_services(0.5)
        assert bad.wait(30) == 2  # not a key chunk: a clear error, no service
        assert "letters, digits" in (tmp_path / "bad.log").read_text()
    finally:
        procs.stop_all([*running, bad])
        bus.close()
        session.close()
