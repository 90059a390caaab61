"""Monitor recording throughput through a real router on loopback, with zero loss.

    python bench/monitor_throughput.py [--messages N]

Three measurements in one run, same router, same publisher, same messages (IMU samples,
msgpack, Zenoh congestion control BLOCK so the publisher never drops):
1. baseline: a bare Zenoh subscriber process that only counts samples;
2. the monitor process (default settings, lz4, 1 s flush + fsync): its rate is the slope of its
   own ``written`` counter (health, 1 Hz) while the run lasts; loss = N - IMU messages in the file;
3. context: raw JSON + MCAP writing of the same messages in this process, no Zenoh.
Prints each rate and the monitor/baseline ratio. The target is >= 20,000 messages/s, zero loss.
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402
from mcap.writer import CompressionType, Writer  # noqa: E402

from schemas.registry import HEALTH, IMU, load_schema  # noqa: E402
from services.monitor.logfiles import LogReader  # noqa: E402
from usv import procs  # noqa: E402
from usv.codec import decode, encode  # noqa: E402
from usv.session import ZenohSettings, open_session  # noqa: E402


def payloads(n: int) -> list[bytes]:
    ex = load_schema(IMU.schema)["examples"][0]
    return [encode(IMU.schema, dict(ex, stamp_ns=i * 20_000_000,
                                    gyro_radps=[0.0, 0.0, i * 1e-6])) for i in range(n)]


def bare_subscriber(endpoint: str, n: int) -> None:
    """Child process: count n samples on the IMU key, print seconds from first to last."""
    session = open_session(ZenohSettings(connect=[endpoint]))
    done = threading.Event()
    state = {"n": 0, "t0": 0.0, "t1": 0.0}

    def on(_s: zenoh.Sample) -> None:
        if state["n"] == 0:
            state["t0"] = time.monotonic()
        state["n"] += 1
        if state["n"] == n:
            state["t1"] = time.monotonic()
            done.set()

    sub = session.declare_subscriber(IMU.key, on)
    print("ready", flush=True)
    done.wait(300)
    print(json.dumps({"n": state["n"], "s": state["t1"] - state["t0"]}), flush=True)
    sub.undeclare()
    session.close()


def publish(session: zenoh.Session, data: list[bytes]) -> float:
    pub = session.declare_publisher(IMU.key, congestion_control=zenoh.CongestionControl.BLOCK)
    deadline = time.monotonic() + 20
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.05)
    t0 = time.monotonic()
    for p in data:
        pub.put(p)
    dt = time.monotonic() - t0
    pub.undeclare()
    return dt


def run_baseline(endpoint: str, session: zenoh.Session, data: list[bytes]) -> float:
    child = subprocess.Popen([sys.executable, __file__, "--bare-subscriber", endpoint,
                              str(len(data))], stdout=subprocess.PIPE, text=True,
                             env=procs.child_env(None))
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "ready"
    publish(session, data)
    res = json.loads(child.stdout.readline())
    child.wait(10)
    assert res["n"] == len(data), res
    return len(data) / res["s"]


def run_monitor(endpoint: str, session: zenoh.Session, data: list[bytes], tmp: Path
                ) -> tuple[float, int, float]:
    samples: list[tuple[float, int, int]] = []  # (wall, written, queue)

    def on_health(s: zenoh.Sample) -> None:
        h = decode(HEALTH.schema, s.payload.to_bytes())
        samples.append((time.monotonic(), h["details"].get("written", 0),
                        h["details"].get("queue", 0)))

    sub = session.declare_subscriber(HEALTH.key_for(service="monitor"), on_health)
    mon = procs.spawn_service("monitor", endpoint, extra=["--log-dir", str(tmp / "logs")],
                              log=tmp / "monitor.log")
    try:
        while not samples:
            time.sleep(0.1)
        start_written = samples[-1][1]
        pub_s = publish(session, data)
        n = len(data)
        while samples[-1][1] < start_written + n:  # written counts health messages too
            time.sleep(0.2)
        time.sleep(1.1)
    finally:
        procs.stop(mon)
        sub.undeclare()
    # slope of written over the health samples that fall inside the run
    run = [s for s in samples if start_written < s[1] < start_written + n]
    if len(run) >= 2:
        rate = (run[-1][1] - run[0][1]) / (run[-1][0] - run[0][0])
    else:  # the run was shorter than two heartbeats
        rate = n / pub_s
    in_file = sum(1 for p in sorted((tmp / "logs").glob("*.mcap"))
                  for r in LogReader(p).records() if r.topic == IMU.key)
    return rate, n - in_file, max(q for _, _, q in samples)


def run_raw_mcap(data: list[bytes]) -> float:
    import msgpack
    w = Writer(io.BytesIO(), compression=CompressionType.LZ4)
    w.start()
    sid = w.register_schema("usv.imu_sample", "jsonschema", json.dumps(load_schema("imu_sample"))
                            .encode())
    cid = w.register_channel(IMU.key, "json", sid)
    t0 = time.monotonic()
    for i, p in enumerate(data):
        m = msgpack.unpackb(p)
        w.add_message(cid, log_time=i, data=json.dumps(m).encode(), publish_time=m["stamp_ns"])
    w.finish()
    return len(data) / (time.monotonic() - t0)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--messages", type=int, default=200_000)
    ap.add_argument("--bare-subscriber", nargs=2, metavar=("ENDPOINT", "N"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.bare_subscriber:
        bare_subscriber(args.bare_subscriber[0], int(args.bare_subscriber[1]))
        return 0
    data = payloads(args.messages)
    port = procs.free_port()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        router = procs.spawn_router(port, log=tmp / "router.log")
        procs.wait_for_port(port)
        endpoint = procs.loopback_endpoint(port)
        session = open_session(ZenohSettings(connect=[endpoint]))
        try:
            base = run_baseline(endpoint, session, data)
            rate, lost, max_queue = run_monitor(endpoint, session, data, tmp)
        finally:
            session.close()
            procs.stop(router)
    raw = run_raw_mcap(data)
    print(f"messages: {args.messages} IMU samples")
    print(f"baseline bare Zenoh subscriber: {base:9.0f} msg/s")
    print(f"monitor recorded:              {rate:9.0f} msg/s  lost {lost}  "
          f"max queue {max_queue}")
    print(f"raw JSON+MCAP write (no Zenoh): {raw:8.0f} msg/s")
    print(f"monitor / bare subscriber: {rate / base:.2f}   target >= 20000 msg/s, zero loss: "
          f"{'PASS' if rate >= 20_000 and lost == 0 else 'FAIL'}")
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
