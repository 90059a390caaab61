"""Baseline for bench/fusion_speed.py: a service of the same shape as fusion (ServiceRuntime,
one Inbox, the same three subscriptions decoded and validated, publish) that answers each GPS fix
with a nav_fused message of the same stamp and no computation, so the difference to fusion is
the fusion engine alone.

    python -m bench.loopback_echo --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse

from schemas.registry import COMPASS, FUSED, GPS, IMU
from usv.bus import Inbox
from usv.runtime import ServiceRuntime
from usv.session import add_zenoh_args, zenoh_settings_from_args


def reply(fix: dict) -> dict:
    return {"stamp_ns": fix["stamp_ns"], "source": "echo", "east_m": 0.0, "north_m": 0.0,
            "lat_deg": fix["lat_deg"], "lon_deg": fix["lon_deg"], "cell_xy": [0.0, 0.0],
            "vel_east_mps": 0.0, "vel_north_mps": 0.0, "speed_mps": 0.0, "heading_deg": None,
            "covariance": [0.0] * 16, "fixes_used": 0, "fixes_rejected": 0, "predicts": 0,
            "gps_age_s": 0.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_zenoh_args(p)
    zs = zenoh_settings_from_args(p.parse_args(argv))
    inbox = Inbox()
    with ServiceRuntime("echo", zs) as rt:
        pub = rt.bus.publisher(FUSED)
        for topic in (GPS, IMU, COMPASS):
            rt.bus.subscribe(topic, inbox.put)
        while not rt.stop.is_set():
            item = inbox.get(timeout=0.2)
            if item is not None and item[0] is GPS:
                pub.put(reply(item[1]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
