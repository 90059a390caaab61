"""Sensors service: GPS, IMU and compass on usv/sensors/* (a simulated vessel by default; NMEA 0183
and gpsd drivers by configuration).

Writes usv/sensors/gps, usv/sensors/imu, usv/sensors/compass, and usv/sim/truth when simulated;
the simulated vessel reads usv/plan/path. The ``driver`` setting picks where data come from
(services/sensors/drivers/registry.py); this module only wires a driver to Zenoh.
"""

from __future__ import annotations

import logging
import re

from schemas.registry import Topic
from services.sensors.drivers import registry
from services.sensors.drivers.base import Driver, DriverContext, supervise
from services.sensors.settings import SensorsSettings
from usv.bus import Handler, Publisher
from usv.codec import MessageError, PackError
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "sensors"
log = logging.getLogger(__name__)


def service_name(instance: str) -> str:
    """``sensors``, or ``sensors-<instance>`` for one of several sensors services on a boat."""
    if not instance:
        return NAME
    if not re.fullmatch(r"[A-Za-z0-9_-]+", instance):  # a key chunk: no "/", "*", "$"...
        raise ValueError(f"instance {instance!r}: letters, digits, '_' and '-' only")
    return f"{NAME}-{instance}"


def main(settings: SensorsSettings, zs: ZenohSettings) -> int:
    try:
        name = service_name(settings.instance)
        driver_cls = registry.resolve(settings.driver)
    except (ValueError, ImportError) as exc:
        log.error("%s", exc)
        return 2
    with ServiceRuntime(name, zs) as rt:
        pubs: dict[str, Publisher] = {}

        def emit(topic: Topic, msg: dict) -> bool:
            pub = pubs.get(topic.name)
            if pub is None:
                pub = pubs[topic.name] = rt.bus.publisher(topic)
            try:
                pub.put(msg)
            except MessageError as exc:  # a driver bug: count it, keep going (never raise it
                # out of run(): that would restart the driver on every later message too)
                kind = "unencodable" if isinstance(exc, PackError) else "invalid"
                rt.bus.stats.reject(f"{topic.schema}: {kind} from driver", exc.reason)
                return False
            rt.sim_time_ns = max(rt.sim_time_ns, int(msg["stamp_ns"]))
            return True

        def on_state(state: str) -> None:
            rt.state = state

        def subscribe(topics: Topic | tuple[Topic, ...], handler: Handler) -> None:
            if isinstance(topics, tuple):
                rt.bus.subscribe_group(topics, handler)
            else:
                rt.bus.subscribe(topics, handler)

        ctx = DriverContext(settings, rt.stop, emit, rt.bus.stats.reject, subscribe, on_state,
                            alive=lambda: rt.bus.alive_services(timeout=0.5))
        try:
            driver: Driver = driver_cls(ctx)
        except (ValueError, OSError) as exc:  # bad chart, start cell, scenario, source...
            log.error("driver %s: %s", settings.driver, exc)
            return 2
        rt.details = lambda: {"driver": settings.driver, **ctx.status, **driver.details()}
        rt.ready()  # the driver's subscriptions (e.g. the simulation's path) are declared
        supervise(driver, ctx)
        while not rt.wait(0.5):  # input ended (file replayed, duration reached): stay up, idle
            pass
    return 0
