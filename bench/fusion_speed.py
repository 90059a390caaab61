"""Fusion speed (issue 4): predict steps per second in the service's real per-message work, and
the latency from a GPS message arriving to usv/nav/fused leaving, through a real router.

(a) throughput per CPU second of this process (process_time: "per core", and robust to other
    processes sharing the machine), sensor mix of the simulated vessel (IMU 50 Hz, compass
    10 Hz, GPS 1 Hz):
    - baseline: bare filterpy KalmanFilter.predict with METHOD §1's matrices (precomputed)
    - handler: FusionEngine.handle per message, the service loop's handler
    - loop: what the service does per message besides the network: decode + validate the
      payload (usv.codec), handle, encode + validate every output
    Goal: >= 20,000 predict steps/s per core in the service's loop. --repeats rounds, each the
    three in turn, so a slow spell of a shared VM falls on all three alike; the goal is absolute
    and judged on the loop's median (so it still depends on the machine: the ratios to the
    baseline, printed beside, are what compares machines and versions).
(b) latency on loopback: router + the fusion service as processes; this process publishes a
    GPS 10 Hz / IMU 100 Hz / compass 10 Hz stream (a fast boat's receiver and IMU) at --speed x
    real time (1: as on a boat) and times each GPS put until the nav_fused of that stamp comes
    back (two router hops each way: an upper bound of arrival -> leaving); the service itself
    reports, in its health, each fix's time from arriving (before decoding) to its nav_fused
    leaving (put; its CR is put after it): the goal's own definition. Baseline: the same
    against bench/loopback_echo.py, a service of the same shape and output traffic without
    the engine; and fusion with dispatch = "inbox" (every message handed to the main thread)
    and "callback" (every message on Zenoh's thread) beside the default "gps_inline".
    Goal: p99 <= 2 ms.

    python bench/fusion_speed.py [--steps 20000] [--repeats 5] [--fixes 300] [--speed 1]
                                 [--gps-hz 10]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from schemas.registry import COMPASS, FUSED, GPS, HEALTH, IMU  # noqa: E402
from services.fusion.engine import FusionEngine  # noqa: E402
from services.fusion.filter import control, process_noise, transition  # noqa: E402
from services.fusion.settings import FusionSettings  # noqa: E402
from usv import chart, procs  # noqa: E402
from usv.bus import Bus  # noqa: E402
from usv.codec import decode, encode  # noqa: E402
from usv.session import ZenohSettings, open_session  # noqa: E402

NS = 1_000_000_000


def sensor_stream(seconds: float, geo, imu_hz: int = 50, gps_hz: int = 1,
                  compass_hz: int = 10) -> list[tuple]:
    """A vessel circling at 2 m/s: (topic, message) in time order; rates must divide imu_hz."""
    out = []
    n = int(seconds * imu_hz)
    for k in range(n):
        t = k / imu_hz
        stamp = k * NS // imu_hz
        psi = (10.0 * t) % 360.0  # 10 deg/s turn
        if k % (imu_hz // compass_hz) == 0:
            out.append((COMPASS, {"stamp_ns": stamp, "source": "b.compass",
                                  "heading_deg": psi, "reference": "true", "variation_deg": None,
                                  "accuracy_deg": 1.0}))
        out.append((IMU, {"stamp_ns": stamp, "source": "b.imu",
                          "accel_mps2": [0.0, 2.0 * math.radians(10.0), 9.81],
                          "gyro_radps": [0.0, 0.0, math.radians(10.0)]}))
        if k % (imu_hz // gps_hz) == 0:
            r = 2.0 / math.radians(10.0)
            th = math.radians(psi)
            lat, lon = geo.en_to_latlon(r * (1 - math.cos(th)), r * math.sin(th))
            out.append((GPS, {"stamp_ns": stamp, "source": "b.gps", "lat_deg": lat,
                              "lon_deg": lon, "alt_m": None, "fix_quality": 1, "num_sats": 9,
                              "hdop": 1.0, "accuracy_m": 2.0, "speed_mps": None,
                              "course_deg": None}))
    return out


def bare_filterpy(steps: int) -> float:
    kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
    f, b, q = transition(0.02), control(0.02), process_noise(0.02, 0.3)
    u = np.array([[0.1], [0.0]])
    t0 = time.process_time()
    for _ in range(steps):
        kf.predict(u=u, B=b, F=f, Q=q)
    return steps / (time.process_time() - t0)


def throughput(msgs: list, geo, with_codec: bool) -> tuple[float, int]:
    eng = FusionEngine(FusionSettings(), geo)
    payloads = [(t, encode(t.schema, m)) for t, m in msgs]
    t0 = time.process_time()
    if with_codec:
        for topic, payload in payloads:
            for out_topic, out in eng.handle(topic, decode(topic.schema, payload)):
                encode(out_topic.schema, out)
    else:
        for topic, m in msgs:
            eng.handle(topic, m)
    dt = time.process_time() - t0
    return eng.st.predicts / dt, eng.st.predicts


def gps_handling(msgs: list, geo) -> list[float]:
    """In-process seconds per GPS fix for decode + handle + encode of its outputs: the service's
    own share of the arrival -> leaving latency (the rest is Zenoh and the inbox hand-off)."""
    eng = FusionEngine(FusionSettings(), geo)
    times = []
    for topic, m in msgs:
        payload = encode(topic.schema, m)
        t0 = time.perf_counter()
        for out_topic, out in eng.handle(topic, decode(topic.schema, payload)):
            encode(out_topic.schema, out)
        if topic is GPS:
            times.append(time.perf_counter() - t0)
    return times[5:]


def latency(endpoint: str, service: str, msgs: list, n_fixes: int, speed: float,
            warmup_fixes: int = 5) -> tuple[list[float], dict | None]:
    """Seconds from each GPS put to the nav_fused of its stamp arriving back; the stream is
    played once, in order, at ``speed`` x real time; the first fixes warm up and are not kept.
    Also returns the service's own gps_latency summary from its last health message (None when
    it reports none), with how many of its fixes it handled on Zenoh's thread (``dispatch``)."""
    session = open_session(ZenohSettings(connect=[endpoint]))
    bus = Bus(session)
    sent: dict[int, float] = {}
    lat: list[float] = []
    done = threading.Event()
    health: dict = {}

    def on_health(_t, m: dict) -> None:
        if m["service"] == service and m["details"].get("gps_latency"):
            health["last"] = {**m["details"]["gps_latency"],
                              "inline": m["details"].get("inline_handled"),
                              "fixes": m["received"].get("gps_fix", 0)}

    def on_fused(_t, m: dict) -> None:
        # the fix a fused state last took in: its own stamp (gps_age 0), or an earlier one when
        # the fix came after a later IMU sample and was fused by replay; a fused of an IMU
        # sample at the fix's stamp points to the previous fix, already answered
        if m["gps_age_s"] is None:
            return
        t_sent = sent.pop(m["stamp_ns"] - round(m["gps_age_s"] * NS), None)
        if t_sent is not None:
            lat.append(time.perf_counter() - t_sent)
            if len(lat) >= n_fixes + warmup_fixes:
                done.set()

    bus.subscribe(FUSED, on_fused)
    bus.subscribe(HEALTH, on_health)
    pubs = {t.name: bus.publisher(t) for t in (GPS, IMU, COMPASS)}
    try:
        deadline = time.monotonic() + 20
        while service not in bus.alive_services(0.5):
            if time.monotonic() > deadline:
                raise RuntimeError(f"{service} did not come up")
        time.sleep(0.5)  # its subscriptions reach the router
        t_wall0 = time.perf_counter()
        for topic, m in msgs:
            pause = t_wall0 + m["stamp_ns"] / NS / speed - time.perf_counter()
            if pause > 0:
                time.sleep(pause)
            if topic is GPS:
                sent[m["stamp_ns"]] = time.perf_counter()
            pubs[topic.name].put(m)
            if done.is_set():
                break
        done.wait(2.0)
        time.sleep(1.2)  # one more health message, after the last fix
    finally:
        bus.close()
        session.close()
    return lat[warmup_fixes:], health.get("last")


def machine_jitter(seconds: float) -> list[float]:
    """Oversleep of 1 ms sleeps: the machine's own scheduling stalls (a VM's stolen time shows
    here), the floor under any wall-clock tail measured in the same run."""
    out = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        t = time.perf_counter()
        time.sleep(0.001)
        out.append(time.perf_counter() - t - 0.001)
    return out


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.array(xs), q))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=20_000, help="IMU samples per round of (a)")
    p.add_argument("--repeats", type=int, default=5, help="rounds of (a)")
    p.add_argument("--fixes", type=int, default=300, help="GPS fixes timed for (b)")
    p.add_argument("--speed", type=float, default=1.0, help="sensor time / wall time in (b)")
    p.add_argument("--gps-hz", type=int, default=10, help="GPS rate in (b)")
    p.add_argument("--imu-hz", type=int, default=100, help="IMU rate in (b)")
    p.add_argument("--skip-latency", action="store_true")
    a = p.parse_args(argv)
    if a.repeats < 1 or a.steps < 50:
        p.error("--repeats must be >= 1 and --steps >= 50")
    geo = chart.load("default").geo

    msgs = sensor_stream(a.steps / 50, geo)
    rounds = []  # (baseline, handler, loop) per round, interleaved: a slow spell of this VM
    for _ in range(a.repeats):  # (steal time: a 2x swing between runs) hits all three alike
        base = bare_filterpy(a.steps)
        handler, n = throughput(msgs, geo, with_codec=False)
        loop, _ = throughput(msgs, geo, with_codec=True)
        rounds.append((base, handler, loop))
    print(f"(a) predict steps per CPU second, {a.repeats} rounds of {n} predicts "
          f"({len(msgs)} messages); median of the rounds [slowest, fastest], and the median of "
          "each round's ratio to its own baseline:")
    for i, name in enumerate(("bare filterpy predict", "engine handler",
                              "decode + handler + encode")):
        xs = [r[i] for r in rounds]
        ratio = statistics.median(r[i] / r[0] for r in rounds)
        line = (f"    {name:26} {statistics.median(xs):>9,.0f}  [{min(xs):>7,.0f}, "
                f"{max(xs):>7,.0f}]  {ratio:.2f}x")
        if i == 2:
            line += f"   goal >= 20,000: {'met' if statistics.median(xs) >= 20_000 else 'NOT met'}"
        print(line)
    g = gps_handling(msgs, geo)
    print(f"    GPS fix, decode + handle + encode in process: median "
          f"{statistics.median(g) * 1e3:.3f} ms, p99 {pct(g, 99) * 1e3:.3f} ms ({len(g)} fixes)")
    if a.skip_latency:
        return 0

    j = machine_jitter(10.0)
    q50, q99, q999 = (pct(j, q) * 1e3 for q in (50, 99, 99.9))
    print(f"    machine: 1 ms sleeps overslept p50 {q50:.3f} ms, p99 {q99:.3f} ms, "
          f"p99.9 {q999:.3f} ms, max {max(j) * 1e3:.1f} ms")
    port = procs.free_port()
    router = procs.spawn_router(port)
    results = {}
    try:
        procs.wait_for_port(port)
        ep = procs.loopback_endpoint(port)
        stream = sensor_stream((a.fixes + 10) / a.gps_hz, geo, a.imu_hz, a.gps_hz)
        fusion = ["-m", "services.fusion", "--connect", ep, "--log-level", "WARNING"]
        for name, service, args in (
                ("echo", "echo", ["-m", "bench.loopback_echo", "--connect", ep]),
                ("fusion", "fusion", fusion),
                ("f.inbox", "fusion", [*fusion, "--dispatch", "inbox"]),
                ("f.callbk", "fusion", [*fusion, "--dispatch", "callback"])):
            proc = procs.spawn(args)
            try:
                results[name] = latency(ep, service, stream, a.fixes, a.speed)
            finally:
                procs.stop(proc)
    finally:
        procs.stop(router)
    print(f"(b) latency, GPS {a.gps_hz} Hz + IMU {a.imu_hz} Hz + compass 10 Hz at {a.speed:g}x "
          "real time, loopback through a router:")
    print("    round trip = GPS put -> nav_fused of that fix back here (2 hops each way)")
    print("    in service = its own health: fix arriving (before decoding) -> nav_fused put")
    print(f"    {'':8}{'':12}{'n':>6}{'median ms':>11}{'p90 ms':>9}{'p99 ms':>9}{'max ms':>9}"
          f"{'fixes on':>10}")
    print(f"    {'':8}{'':12}{'':>6}{'':>11}{'':>9}{'':>9}{'':>9}{'Zenoh thr.':>11}")
    for name, (xs, own) in results.items():
        print(f"    {name:8}{'round trip':12}{len(xs):>6}{statistics.median(xs) * 1e3:>11.3f}"
              f"{pct(xs, 90) * 1e3:>9.3f}{pct(xs, 99) * 1e3:>9.3f}{max(xs) * 1e3:>9.3f}")
        if own and own["window"]:
            inline = ""
            if own.get("inline") is not None and own["fixes"]:  # callback: every message
                share = own["inline"] / own["fixes"]
                inline = f"{share:>10.0%}" if share <= 1 else f"{'all':>10}"
            print(f"    {'':8}{'in service':12}{own['window']:>6}{own['p50_ms']:>11.3f}"
                  f"{own['p90_ms']:>9.3f}{own['p99_ms']:>9.3f}{own['max_ms']:>9.3f}{inline}")
    f99, e99 = pct(results["fusion"][0], 99), pct(results["echo"][0], 99)
    own = results["fusion"][1]
    print(f"    round trip p99, fusion / echo: {f99 / e99:.2f}x "
          f"(+{(f99 - e99) * 1e3:.3f} ms)")
    if own and own["window"]:
        print(f"    fusion in service p99 {own['p99_ms']:.3f} ms, goal <= 2 ms: "
              f"{'met' if own['p99_ms'] <= 2.0 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
