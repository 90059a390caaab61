"""How much faster than real time the simulated vessel runs.

Offline: sim seconds generated per wall second by services/sensors/sim/offline.run (every
message built, none sent). Live: the sensors service on a loopback router at a requested
speed_factor, measured from its health heartbeats (sim time advanced / wall time), printed as
the ratio to the requested factor (1.00 = keeps up). Also the as-fast-as-possible mode.

    /work/venv/bin/python bench/sensors_sim_speed.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import time

from schemas.registry import HEALTH
from services.sensors.settings import SensorsSettings
from services.sensors.sim.offline import run
from usv import procs
from usv.bus import Bus
from usv.session import ZenohSettings, open_session


def offline_rate(sim_s: float = 600.0) -> tuple[float, int]:
    t0 = time.perf_counter()
    n = sum(1 for _ in run(SensorsSettings(scenario="scenarios/degraded_default.toml"), sim_s))
    return sim_s / (time.perf_counter() - t0), n


def live_rate(factor: float, seconds: float) -> float:
    port = procs.free_port()
    router = procs.spawn_router(port)
    try:
        procs.wait_for_port(port)
        ep = procs.loopback_endpoint(port)
        session = open_session(ZenohSettings(connect=[ep]))
        beats: list[dict] = []
        Bus(session).subscribe(HEALTH, lambda _t, m: beats.append(m))
        p = procs.spawn_service("sensors", ep, extra=["--speed-factor", str(factor)])
        try:
            deadline = time.monotonic() + 20
            while len(beats) < 2 and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(seconds)
            a, b = beats[1], beats[-1]
            return (b["stamp_ns"] - a["stamp_ns"]) / 1e9 / (b["uptime_s"] - a["uptime_s"])
        finally:
            procs.stop(p)
            session.close()
    finally:
        procs.stop(router)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=6.0, help="wall seconds per live run")
    a = ap.parse_args()
    rate, n = offline_rate()
    print(f"offline generator: {rate:.0f}x real time ({n} messages for 600 s of sim time)")
    for factor in (1.0, 10.0, 50.0):
        r = live_rate(factor, a.seconds)
        print(f"live speed_factor {factor:>4.0f}: {r:6.1f}x real time, ratio to requested "
              f"{r / factor:.2f}")
    r = live_rate(0.0, a.seconds)
    print(f"live as fast as possible: {r:.1f}x real time")


if __name__ == "__main__":
    main()
