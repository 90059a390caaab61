"""What the shore endpoint costs: query round trip and publish-to-subscriber latency through
the shore gateway (TLS + user/password + ACL, one extra router hop) against the same through the
vessel's internal endpoint, measured in the same run on one router process on loopback.

    /work/venv/bin/python bench/shore_link.py [--n 300]

Prints medians and 95th percentiles in milliseconds and the shore/internal ratio. Wall clock is
what is measured here (an operational number, not a computation).
"""

from __future__ import annotations

import argparse
import statistics
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from schemas.registry import FUSED, PATH, load_schema  # noqa: E402
from usv import procs  # noqa: E402
from usv.codec import encode  # noqa: E402
from usv.session import ZenohSettings, open_session  # noqa: E402
from usv.shore import connect, keys  # noqa: E402


def pct(xs: list[float], q: float) -> float:
    return sorted(xs)[min(len(xs) - 1, int(q * len(xs)))]


def query_rtt(session, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        replies = [r for r in session.get(PATH.key, timeout=5) if r.ok]
        out.append((time.perf_counter() - t0) * 1e3)
        assert len(replies) == 1
    return out


def pub_latency(pub_session, sub_session, n: int) -> list[float]:
    got: list[float] = []
    done = threading.Event()

    def on(sample) -> None:
        got.append((time.perf_counter() - struct.unpack("d", sample.payload.to_bytes()[:8])[0])
                   * 1e3)
        if len(got) >= n:
            done.set()

    sub = sub_session.declare_subscriber(FUSED.key, on)
    time.sleep(0.5)
    pad = encode("nav_fused", dict(load_schema("nav_fused")["examples"][0]))  # a real size
    pub = pub_session.declare_publisher(FUSED.key)
    for _ in range(n):
        pub.put(struct.pack("d", time.perf_counter()) + pad)
        time.sleep(0.005)
    done.wait(10)
    sub.undeclare()
    pub.undeclare()
    return got


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--n", type=int, default=300)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        port, sport = procs.free_port(), procs.free_port()
        kd = Path(tmp) / "k"
        keys.generate(kd, hosts=["localhost"], users=["bench"], listen=f"tls/127.0.0.1:{sport}",
                      connect=f"tls/localhost:{sport}", namespaces=[""], router_dir=str(kd),
                      client_dir=str(kd))
        router = procs.spawn_router(port, extra=["--shore-config",
                                                 str(kd / "router-shore.json5")],
                                    log=Path(tmp) / "router.log")
        try:
            procs.wait_for_port(port)
            procs.wait_for_port(sport)
            vessel = open_session(ZenohSettings(connect=[procs.loopback_endpoint(port)]))
            inside = open_session(ZenohSettings(connect=[procs.loopback_endpoint(port)]))
            shore = connect.open_session(connect.ShoreSettings(
                config_file=str(kd / "shore-bench.json5")))
            reply = encode("plan_path", dict(load_schema("plan_path")["examples"][0]))
            q = vessel.declare_queryable(PATH.key, lambda qq: qq.reply(PATH.key, reply))
            time.sleep(0.5)
            query_rtt(inside, 20)  # warm-up
            query_rtt(shore, 20)
            res = {"query round trip": (query_rtt(inside, a.n), query_rtt(shore, a.n)),
                   "publish -> subscriber": (pub_latency(vessel, inside, a.n),
                                             pub_latency(vessel, shore, a.n))}
            q.undeclare()
            for s in (shore, inside, vessel):
                s.close()
        finally:
            procs.stop(router)
    print(f"n = {a.n} each; milliseconds; one router process with the shore gateway, loopback")
    print(f"{'':24}{'internal med':>13}{'p95':>8}{'shore med':>11}{'p95':>8}{'ratio med':>11}")
    for name, (i, s) in res.items():
        mi, ms = statistics.median(i), statistics.median(s)
        print(f"{name:24}{mi:13.3f}{pct(i, 0.95):8.3f}{ms:11.3f}{pct(s, 0.95):8.3f}"
              f"{ms / mi:11.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
