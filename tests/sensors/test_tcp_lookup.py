"""A host name whose lookup hangs: getaddrinfo has no timeout, so the TCP sources resolve on a
daemon thread and the service still stops within 2 s (simulated in-process)."""

from __future__ import annotations

import socket
import threading

import pytest
from driver_harness import Collected, Running

from services.sensors.drivers import line_sources
from services.sensors.drivers.gpsd import GpsdDriver
from services.sensors.drivers.nmea import NmeaDriver
from services.sensors.settings import SensorsSettings
from usv.procs import wait_until


@pytest.fixture
def slow_resolver(monkeypatch):
    """socket.getaddrinfo blocks until the test ends, then gives a loopback port nobody has."""
    release, real, calls = threading.Event(), socket.getaddrinfo, []
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    def hanging(host, *args, **kwargs):
        calls.append(host)
        release.wait(30)
        return real("127.0.0.1", port, 0, socket.SOCK_STREAM)

    monkeypatch.setattr(socket, "getaddrinfo", hanging)
    yield calls
    release.set()


@pytest.mark.parametrize("driver", ["nmea", "gpsd"])
def test_a_hanging_name_lookup_does_not_hold_the_stop(slow_resolver, driver) -> None:
    # was: create_connection's getaddrinfo blocked the driver's run() past the 2 s budget
    s = SensorsSettings(driver=driver, nmea_source="tcp:gps.boat.invalid:10110",
                        gpsd_host="gps.boat.invalid")
    col = Collected(s)
    r = Running(NmeaDriver(col.ctx) if driver == "nmea" else GpsdDriver(col.ctx), col)
    assert not wait_until(lambda: col.msgs, 0.5)  # mid-lookup
    assert r.close() < 2.0
    assert "degraded" not in col.states  # given up for the stop: not a failure


def test_a_lookup_over_its_limit_is_degraded_and_waited_for_again(slow_resolver,
                                                                  monkeypatch) -> None:
    monkeypatch.setattr(line_sources, "LOOKUP_LIMIT_S", 0.3)
    col = Collected(SensorsSettings(driver="nmea", nmea_source="tcp:gps.boat.invalid:10110"))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    try:
        assert wait_until(lambda: col.ctx.status.get("attempts", 0) >= 2, 5.0)
        assert "name lookup took over 0.3 s" in col.ctx.status["error"]
        assert slow_resolver == ["gps.boat.invalid"]  # one lookup, not one per attempt
    finally:
        assert r.close() < 2.0
