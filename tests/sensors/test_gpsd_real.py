"""The gpsd driver against a real gpsd (Debian's package; `.ci/run` installs it), fed the B&G
Zeus log over TCP on loopback: every cycle gpsd reports becomes one fix with gpsd's own time and
position, every heading sentence gpsd relays one heading, and nothing in a normal stream is
counted as a rejection. Skipped where gpsd is not
installed, unless USV_REQUIRE_GPSD=1 (CI), which makes a missing gpsd a failure."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import threading
from pathlib import Path

import pytest
from driver_harness import Collected, Running

from services.sensors.drivers.gpsd import GpsdDriver
from services.sensors.drivers.gpsd_decode import parse_time_ns
from services.sensors.settings import SensorsSettings
from usv import procs
from usv.procs import wait_until

ZEUS = "data/nmea/bundg_zeus_9.log"


def _gpsd_binary() -> str:
    found = shutil.which("gpsd") or next(
        (p for p in ("/usr/sbin/gpsd", "/usr/local/sbin/gpsd") if Path(p).exists()), None)
    if found is None:
        if os.environ.get("USV_REQUIRE_GPSD") == "1":
            pytest.fail("USV_REQUIRE_GPSD=1 but no gpsd is installed (apt-get install gpsd)")
        pytest.skip("gpsd is not installed (apt-get install gpsd)")
    return found


class LogServer:
    """Serves a log's sentences to the one client that connects (gpsd), once ``go`` is set."""

    def __init__(self, log: Path) -> None:
        self.lines = [ln for ln in log.read_bytes().splitlines() if ln[:1] in (b"$", b"!")]
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.go, self.done = threading.Event(), threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.srv.accept()
        with conn:
            self.go.wait(30)
            for i in range(0, len(self.lines), 20):  # a plotter's pace is not needed: gpsd
                conn.sendall(b"".join(ln + b"\r\n" for ln in self.lines[i:i + 20]))  # goes by
            self.done.set()  # the sentences' own times
            conn.recv(1)  # until gpsd lets go


class Recorder:
    """A second gpsd client: every JSON report gpsd sends, as sent (the reference)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.sendall(b'?WATCH={"enable":true,"json":true};\n')
        self.buf = b""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except OSError:
                return
            if not data:
                return
            self.buf += data

    def reports(self) -> list[dict]:
        """The complete lines so far (the last may still be arriving)."""
        lines = self.buf.decode().split("\n")[:-1]
        return [json.loads(ln) for ln in lines if ln.startswith("{")]


def test_fixes_from_a_real_gpsd_are_its_cycles(shared, tmp_path) -> None:
    log = LogServer(shared / ZEUS)
    port = procs.free_port()
    gpsd = subprocess.Popen([_gpsd_binary(), "-N", "-b", "-S", str(port),
                             f"tcp://127.0.0.1:{log.port}"],
                            stdout=open(tmp_path / "gpsd.log", "wb"), stderr=subprocess.STDOUT)
    try:
        procs.wait_for_port(port)
        rec = Recorder(port)
        col = Collected(SensorsSettings(driver="gpsd", gpsd_host="127.0.0.1", gpsd_port=port))
        drv = GpsdDriver(col.ctx)
        r = Running(drv, col)
        try:
            # gpsd has answered the driver's WATCH: both clients see the log from its start
            assert wait_until(lambda: drv.decoder.classes["WATCH"] >= 1, 10.0)
            log.go.set()
            assert wait_until(log.done.is_set, 30.0)
            tpv_times = lambda: {t["time"] for t in rec.reports()  # noqa: E731
                                 if t.get("class") == "TPV" and "time" in t}
            assert wait_until(lambda: len(tpv_times()) >= 140 and len(col.of("gps"))
                              == len(tpv_times()), 20.0), (len(tpv_times()), len(col.of("gps")))
        finally:
            assert r.close() < 2.0
    finally:
        gpsd.terminate()
        try:
            gpsd.wait(5)
        except subprocess.TimeoutExpired:  # gpsd's own shutdown (CI saw it take > 5 s once),
            gpsd.kill()  # not the driver's, which closed above within 2 s
            gpsd.wait(5)
    reports = rec.reports()
    first: dict[str, dict] = {}  # gpsd's first TPV of each cycle: the driver's fix, at once
    for t in reports:
        if t.get("class") == "TPV" and "time" in t:
            first.setdefault(t["time"], t)
    fixes = col.of("gps")
    assert [f["stamp_ns"] for f in fixes] == sorted(parse_time_ns(k) for k in first)
    for f in fixes:
        t = next(v for k, v in first.items() if parse_time_ns(k) == f["stamp_ns"])
        assert (f["lat_deg"], f["lon_deg"]) == (t["lat"], t["lon"])
        assert f["speed_mps"] == t.get("speed") and f["course_deg"] == t.get("track")
    # gpsd sends several TPVs a cycle (one after each sentence): repeats, not rejections
    n_tpv = sum(1 for t in reports if t.get("class") == "TPV" and "time" in t)
    assert drv.decoder.repeats == n_tpv - len(fixes) > len(fixes)
    # before gpsd has a date: its first TPVs have no time, and headings cannot be stamped yet
    assert set(col.rejected) <= {"gpsd: TPV without time", "gpsd: heading before any time"}
    # headings: gpsd 3.22 makes no ATT of the plotter's HDG; the driver reads gpsd's copy of the
    # sentences: every HDG of the log, in order, magnetic with its own variation (1.3 E)
    hdg = [float(ln.split(b",")[1]) for ln in log.lines if ln[3:6] == b"HDG"]
    heads = col.of("compass")
    skipped = col.rejected["gpsd: heading before any time"]
    assert len(heads) > 1000 and [h["heading_deg"] for h in heads] == hdg[skipped:]
    assert {(h["reference"], h["variation_deg"]) for h in heads} == {("magnetic", 1.3)}
    stamps = [h["stamp_ns"] for h in heads]
    assert stamps == sorted(set(stamps))
    assert fixes[0]["stamp_ns"] <= stamps[0] and stamps[-1] < fixes[-1]["stamp_ns"] + 2 * 10**9
    # hdop and satellites used from gpsd's SKY, once it has sent one
    sky = next(s for s in reports if s.get("class") == "SKY" and "hdop" in s)
    assert fixes[-1]["hdop"] is not None and fixes[-1]["num_sats"] is not None
    assert any(f["hdop"] == sky["hdop"] for f in fixes)
    # the same cycles as gpsd's own regression output of this log (bundg_zeus_9.log.chk)
    chk = {json.loads(ln)["time"] for ln in (shared / (ZEUS + ".chk")).read_text().splitlines()
           if ln.startswith('{"class":"TPV"') and '"time"' in ln}
    assert chk <= set(first) and len(set(first) - chk) <= 1
