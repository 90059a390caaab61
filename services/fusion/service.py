"""Fusion service: Kalman filter of GPS, IMU and compass into usv/nav/fused, and the paper's
confidence rate on usv/nav/cr.

Reads usv/sensors/gps, usv/sensors/imu, usv/sensors/compass; writes usv/nav/fused, usv/nav/cr.
Thin adapter around FusionEngine (engine.py), whose rejections are counted in the bus's stats
(published in health). Messages are handled one at a time in arrival order by an
``InlineWhenIdle`` dispatcher: by default a GPS fix on Zenoh's delivering thread, after the few
messages queued ahead of it, when the main thread is idle (no thread hand-off on the GPS -> fused
path), and everything else through the queue drained by the main thread (``dispatch``:
"gps_inline", "inbox", "callback"). Health reports
each GPS fix's wall time from arriving (before decoding) to its usv/nav/fused leaving (issue 4's
span; its usv/nav/cr is put after it): ``gps_latency``.
"""

from __future__ import annotations

import logging
import sys
import time

from schemas.registry import COMPASS, CR, FUSED, GPS, IMU, Topic
from services.fusion.engine import FusionEngine
from services.fusion.settings import FusionSettings
from usv import chart
from usv.bus import Bus, InlineWhenIdle
from usv.codec import MessageError
from usv.latency import LatencyWindow
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "fusion"
log = logging.getLogger(__name__)


class _Handler:
    """One message in, outputs published, never raising; one at a time (the dispatcher's
    guarantee, InlineWhenIdle)."""

    def __init__(self, engine: FusionEngine, bus: Bus, rt: ServiceRuntime) -> None:
        self.engine, self.bus, self.rt = engine, bus, rt
        self.pubs = {FUSED.name: bus.publisher(FUSED), CR.name: bus.publisher(CR)}
        self.last_input: float | None = None  # wall (monotonic) time of the last message
        self.gps_latency = LatencyWindow()

    def silent_s(self) -> float | None:
        """Wall seconds since the last sensor message (operational: if every sensor stops, no
        sensor time passes and nothing is published; health says so)."""
        return None if self.last_input is None else time.monotonic() - self.last_input

    def __call__(self, topic: Topic, msg: dict | None, t_in: float | None = None) -> None:
        if msg is None:  # a payload the codec refused (counted in the bus's stats), in order
            if topic is GPS:
                self.engine.count_refused_fix()
            return
        self.last_input = time.monotonic()
        try:
            outputs = self.engine.handle(topic, msg)
        except Exception:  # a bug on one message must not stop navigation
            log.exception("fusion failed on a %s message", topic.name)
            self.bus.stats.reject(f"{topic.name}: engine error", "see traceback")
            return
        for out_topic, out in outputs:
            try:
                self.pubs[out_topic.name].put(out)
            except MessageError as exc:  # e.g. a diverged filter far off the globe
                self.bus.stats.reject(f"{out_topic.name}: invalid output", exc.reason)
            else:  # the goal's span: to usv/nav/fused leaving (its CR follows)
                if t_in is not None and topic is GPS and out_topic is FUSED:
                    self.gps_latency.add(time.perf_counter() - t_in)
        self.rt.sim_time_ns = self.engine.time_ns


def main(settings: FusionSettings, zs: ZenohSettings) -> int:
    # Zenoh's thread that delivers a fix needs the GIL while another works through a burst of
    # IMU samples; Python's default 5 ms switch interval would be the latency tail.
    sys.setswitchinterval(settings.switch_interval_s)
    try:  # a missing or unreadable chart, a bad sidecar: one line, as the other services say it
        geo = chart.load(settings.chart).geo
    except (ValueError, OSError) as exc:
        log.error("fusion: cannot start: chart %s: %s", settings.chart, exc)
        return 2
    with ServiceRuntime(NAME, zs) as rt:
        engine = FusionEngine(settings, geo, on_reject=rt.bus.stats.reject)
        handle = _Handler(engine, rt.bus, rt)
        # "inbox" and "callback" are the two ends of the same dispatcher: nothing / all inline
        inline = {"gps_inline": (GPS,), "inbox": (), "callback": (GPS, IMU, COMPASS)}
        dispatch = InlineWhenIdle(handle, inline[settings.dispatch], name="fusion: inbox")
        rt.details = lambda: {**engine.details(), "inbox_dropped": dispatch.dropped,
                              "inline_handled": dispatch.inlined,
                              "handler_errors": dispatch.errors,
                              "input_silent_s": handle.silent_s(),
                              "gps_latency": handle.gps_latency.summary()}
        # one subscriber: keeps sensor order
        # a refused fix goes through the dispatcher too: fixes_rejected counts it, in order
        rt.bus.subscribe_group((GPS, IMU, COMPASS), dispatch.put, timed=True,
                               on_refused=lambda topic: dispatch.put(topic, None))
        rt.ready()
        while not rt.stop.is_set():
            dispatch.run_once(timeout=0.2)
    return 0
