"""A gpsd connection without a line for idle_timeout_s: asked ?VERSION; answered (gpsd alive,
its receivers silent), the driver reports degraded without reconnecting; unanswered (gpsd hung,
the link dead), it reconnects."""

from __future__ import annotations

import json
import socket

from driver_harness import Collected, Running
from test_gpsd import FakeGpsd

from services.sensors.drivers.gpsd import GpsdDriver
from services.sensors.settings import SensorsSettings
from usv.procs import wait_until

VERSION = b'{"class":"VERSION","release":"3.22","proto_major":3,"proto_minor":14}\n'
TPV = json.dumps({"class": "TPV", "mode": 3, "time": "2024-05-01T10:00:01.000Z", "lat": 50.0,
                  "lon": -4.0}).encode() + b"\n"


class QuietGpsd(FakeGpsd):
    """VERSION on connect, then nothing; ``answers``: replies to ?VERSION; as gpsd does."""

    def __init__(self, answers: bool) -> None:
        self.answers = answers
        self.probes = 0
        self.conn: socket.socket | None = None
        super().__init__()

    def _talk(self, conn: socket.socket) -> None:
        self.conn = conn
        while True:
            try:
                data = conn.recv(4096)
            except OSError:
                return
            if not data:
                return
            if b"?VERSION;" in data:
                self.probes += 1
                if self.answers:
                    conn.sendall(VERSION)


def _driver(gpsd: QuietGpsd) -> tuple[Collected, GpsdDriver, Running]:
    col = Collected(SensorsSettings(driver="gpsd", gpsd_port=gpsd.port, idle_timeout_s=0.5))
    drv = GpsdDriver(col.ctx)
    return col, drv, Running(drv, col)


def test_a_hung_gpsd_is_reconnected() -> None:
    # was: "running" on a connection that sent nothing, until TCP keepalive (~25 s)
    gpsd = QuietGpsd(answers=False)
    col, drv, run = _driver(gpsd)
    try:
        assert wait_until(lambda: gpsd.connections >= 2, 5.0)
    finally:
        assert run.close() < 2.0
        gpsd.srv.close()
    assert drv.idle_timeouts >= 1 and gpsd.probes >= 1 and "degraded" in col.states


def test_a_gpsd_whose_receivers_are_silent_is_degraded_not_reconnected() -> None:
    gpsd = QuietGpsd(answers=True)
    col, drv, run = _driver(gpsd)
    try:
        assert wait_until(lambda: gpsd.probes >= 4, 5.0)  # 2 s: four idle timeouts' worth
        assert gpsd.connections == 1 and drv.idle_timeouts == 0 and drv.silences == 1
        assert col.ctx.state == "degraded" and "no reports" in col.ctx.status["error"]
        assert gpsd.conn is not None
        gpsd.conn.sendall(TPV)  # a receiver again
        assert wait_until(lambda: len(col.of("gps")) == 1 and col.ctx.state == "running", 2.0)
    finally:
        assert run.close() < 2.0
        gpsd.srv.close()
    assert drv.details()["silences"] == 1
