"""Baseline for bench/fusion_speed.py: a service of the same shape as fusion (ServiceRuntime,
one timed subscriber on the three sensor keys into one Inbox, payloads decoded and validated, the
same output traffic: a nav_fused for each GPS fix and on fusion's 10 Hz grid of IMU stamps) that
does no computation, so the difference to fusion is the fusion engine alone. Reports its own
arrival -> output latency of GPS fixes in health as fusion does.

    python -m bench.loopback_echo --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import sys
import time

from schemas.registry import COMPASS, FUSED, GPS, IMU
from services.fusion.settings import FusionSettings
from usv.bus import Inbox
from usv.latency import LatencyWindow
from usv.runtime import ServiceRuntime
from usv.session import add_zenoh_args, zenoh_settings_from_args

NS = 1_000_000_000


def reply(m: dict, gps_age_s: float | None) -> dict:
    return {"stamp_ns": m["stamp_ns"], "source": "echo", "east_m": 0.0, "north_m": 0.0,
            "lat_deg": 0.0, "lon_deg": 0.0, "cell_xy": [0.0, 0.0],
            "vel_east_mps": 0.0, "vel_north_mps": 0.0, "speed_mps": 0.0, "heading_deg": None,
            "covariance": [0.0] * 16, "fixes_used": 0, "fixes_rejected": 0, "predicts": 0,
            "gps_age_s": gps_age_s}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_zenoh_args(p)
    zs = zenoh_settings_from_args(p.parse_args(argv))
    fs = FusionSettings()
    sys.setswitchinterval(fs.switch_interval_s)  # as fusion's process
    period = int(NS / fs.fused_rate_hz)
    inbox = Inbox()
    lat = LatencyWindow()
    with ServiceRuntime("echo", zs) as rt:
        rt.details = lambda: {"gps_latency": lat.summary()}
        pub = rt.bus.publisher(FUSED)
        rt.bus.subscribe_group((GPS, IMU, COMPASS), inbox.put, timed=True)
        rt.ready()
        next_slot = 0
        while not rt.stop.is_set():
            item = inbox.get(timeout=0.2)
            if item is None:
                continue
            topic, m, t_in = item
            if topic is GPS:
                pub.put(reply(m, 0.0))
                lat.add(time.perf_counter() - t_in)
            elif topic is IMU and m["stamp_ns"] >= next_slot:
                pub.put(reply(m, None))
                next_slot = (m["stamp_ns"] // period + 1) * period
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
