"""``usv log summary`` and ``usv log replay`` on a real recording: every replayed message arrives
identical and in order; key selection; the summary counts what is in the file."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import zenoh
from conftest import wait_until
from monitor_helpers import Watcher, example, publishers, put, read_all, spawn_monitor

from schemas.registry import COMPASS, FUSED, GPS, IMU, RISK, Topic
from usv import procs
from usv.codec import decode
from usv.session import ZenohSettings, open_session

TOPICS = [IMU, GPS, COMPASS, FUSED, RISK]


def record(router: str, tmp_path, n: int = 100) -> tuple[list[tuple[str, dict]], object]:
    """A recording of ``n`` rounds of TOPICS at about 200 rounds/s; returns what was sent."""
    session = open_session(ZenohSettings(connect=[router]))
    watcher = Watcher(session)
    mon, log_dir = spawn_monitor(router, tmp_path)
    sent: list[tuple[str, dict]] = []
    try:
        assert wait_until(watcher.ready, 20)
        pubs = publishers(session, TOPICS)
        for i in range(n):
            for t in TOPICS:
                m = example(t, i)
                put(pubs[t.name], t, m)
                sent.append((t.key, m))
            time.sleep(0.005)
        assert wait_until(lambda: watcher.health["details"]["written"] >= n * len(TOPICS), 20)
    finally:
        procs.stop(mon)
        session.close()
    return sent, log_dir


class Collector:
    """One wildcard subscriber (zenoh-python runs each subscriber's callbacks on its own thread,
    so only one subscription shows the order across keys)."""

    def __init__(self, session: zenoh.Session, topics: list[Topic], ns: str) -> None:
        self.got: list[tuple[str, dict]] = []
        self._by_key = {t.key: t for t in topics}
        self._pre = f"{ns}/"
        self._sub = session.declare_subscriber(f"{ns}/usv/**", self._on)

    def _on(self, s: zenoh.Sample) -> None:
        key = str(s.key_expr)[len(self._pre):]
        self.got.append((key, decode(self._by_key[key].schema, s.payload.to_bytes())))


def usv(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "usv", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=procs.ROOT, env=procs.child_env(None))


def test_summary_and_replay_reproduce_every_message_in_order(router, tmp_path) -> None:
    sent, log_dir = record(router, tmp_path)
    in_file = [(r.topic, json.loads(r.data)) for r in read_all(log_dir)[0]
               if r.topic in {t.key for t in TOPICS}]
    assert in_file == sent  # the file keeps the order of arrival across keys
    summary = json.loads(usv("log", "summary", "--json", str(log_dir)).stdout)
    assert summary["files"][0]["complete"]
    for t in TOPICS:
        assert summary["channels"][t.key]["count"] == 100
        assert summary["channels"][t.key]["schema"] == f"usv.{t.schema}"
    assert summary["duration_sensor_s"] > 0.9
    assert [a["kind"] for a in summary["alerts"]][:1] == ["risk_grade_change"]
    text = usv("log", "summary", str(log_dir)).stdout
    assert "usv/sensors/imu" in text and "alerts:" in text

    # replay, as fast as possible, into a namespace nothing else uses
    session = open_session(ZenohSettings(connect=[router]))
    try:
        col = Collector(session, TOPICS, "replay")
        time.sleep(0.5)  # let the subscriptions reach the router
        out = usv("log", "replay", str(log_dir), "--speed", "0", "--connect", router,
                  "--namespace", "replay", "--keys", "usv/sensors/**", "--keys", "usv/nav/**",
                  "--keys", "usv/plan/**")
        assert out.returncode == 0, out.stderr
        assert wait_until(lambda: len(col.got) >= len(sent), 20), (len(col.got), len(sent),
                                                                    out.stdout)
        time.sleep(0.3)
        assert col.got == sent  # identical, in the recorded order, nothing added

        # key selection, and pacing at recorded speed x2 (the recording took >= 0.5 s)
        col.got.clear()
        t0 = time.monotonic()
        out = usv("log", "replay", str(log_dir), "--speed", "2", "--connect", router,
                  "--namespace", "replay", "--keys", "usv/sensors/imu")
        took = time.monotonic() - t0
        assert out.returncode == 0, out.stderr
        assert wait_until(lambda: len(col.got) >= 100, 10)
        time.sleep(0.3)
        assert col.got == [(k, m) for k, m in sent if k == IMU.key]
        imu = [r.log_time for r in read_all(log_dir)[0] if r.topic == IMU.key]
        imu_log_span = (imu[-1] - imu[0]) / 1e9
        assert imu_log_span > 0.3
        assert took >= 0.8 * imu_log_span / 2
    finally:
        session.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_replay_stops_on_a_signal_with_its_session_closed(router, tmp_path, sig: int) -> None:
    # a review: SIGTERM ended the replay by Python's default action (status -15), its Zenoh
    # session open; now as the shore tools: closed, 143 (Ctrl-C 130), within 2 s
    from mcap.writer import Writer

    path = tmp_path / "slow.mcap"
    with open(path, "wb") as f:  # 60 s of IMU at 5 Hz of receive time
        w = Writer(f)
        w.start()
        ch = w.register_channel(IMU.key, "json",
                                w.register_schema(f"usv.{IMU.schema}", "jsonschema", b"{}"))
        for i in range(300):
            m = example(IMU, i)
            w.add_message(ch, 10**18 + i * 200_000_000, json.dumps(m).encode(), m["stamp_ns"])
        w.finish()
    session = open_session(ZenohSettings(connect=[router]))
    try:
        col = Collector(session, [IMU], "replay")
        time.sleep(0.5)  # let the subscription reach the router
        proc = subprocess.Popen([sys.executable, "-m", "usv", "log", "replay", str(path),
                                 "--connect", router, "--namespace", "replay"],
                                cwd=procs.ROOT, env=procs.child_env(None), text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            assert wait_until(lambda: len(col.got) >= 2, 20), proc.poll()
            t0 = time.monotonic()
            proc.send_signal(sig)
            _out, err = proc.communicate(timeout=2.0)
            assert time.monotonic() - t0 < 2.0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == 128 + sig, err
        assert "Traceback" not in err
        assert f"{signal.Signals(sig).name}: stopped after" in err
        assert len(col.got) < 300
    finally:
        session.close()
