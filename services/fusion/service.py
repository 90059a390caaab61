"""Fusion service: Kalman filter of GPS, IMU and compass into usv/nav/fused, and the paper's
confidence rate on usv/nav/cr.

Reads usv/sensors/gps, usv/sensors/imu, usv/sensors/compass; writes usv/nav/fused, usv/nav/cr.
Thin adapter: every message goes through one inbox to one thread running FusionEngine
(engine.py), whose rejections are counted in the bus's stats (published in health).
"""

from __future__ import annotations

import logging
import sys

from schemas.registry import COMPASS, CR, FUSED, GPS, IMU
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv import chart
from usv.bus import Inbox
from usv.codec import MessageError
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "fusion"
log = logging.getLogger(__name__)


def main(settings: FusionSettings, zs: ZenohSettings) -> int:
    # Zenoh's thread that delivers a fix needs the GIL while this loop works through a burst of
    # IMU samples; Python's default 5 ms switch interval would be the latency tail.
    sys.setswitchinterval(settings.switch_interval_s)
    geo = chart.load(settings.chart).geo
    inbox = Inbox()
    with ServiceRuntime(NAME, zs) as rt:
        engine = FusionEngine(settings, geo, on_reject=rt.bus.stats.reject)
        pubs = {FUSED.name: rt.bus.publisher(FUSED), CR.name: rt.bus.publisher(CR)}
        rt.details = lambda: {**engine.details(), "inbox_dropped": inbox.dropped}
        for topic in (GPS, IMU, COMPASS):
            rt.bus.subscribe(topic, inbox.put)
        while not rt.stop.is_set():
            item = inbox.get(timeout=0.2)
            if item is None:
                continue
            try:
                outputs = engine.handle(*item)
            except Exception:  # a bug on one message must not stop navigation
                log.exception("fusion failed on a %s message", item[0].name)
                rt.bus.stats.reject(f"{item[0].name}: engine error", "see traceback")
                continue
            for topic, msg in outputs:
                try:
                    pubs[topic.name].put(msg)
                except MessageError as exc:  # e.g. a diverged filter far off the globe
                    rt.bus.stats.reject(f"{topic.name}: invalid output", exc.reason)
            rt.sim_time_ns = engine.time_ns
    return 0
