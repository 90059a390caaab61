"""The driver interface of the sensors service, and the context the service hands a driver.

A driver is a class taking a ``DriverContext``; the service calls ``run()`` once on its main
thread and publishes whatever the driver passes to ``ctx.emit``. A user driver:

    from services.sensors.drivers.base import Driver
    from schemas.registry import COMPASS

    class MyCompass(Driver):
        def run(self) -> None:
            port = open_my_port(self.ctx.settings.driver_options["port"], timeout=0.2)
            while not self.ctx.stop.is_set():           # check often: SIGTERM must stop us
                raw = port.read_frame()                  # never block longer than ~0.5 s
                if raw is None:
                    continue
                try:
                    heading = decode(raw)
                except ValueError as exc:
                    self.ctx.reject("mycompass: bad frame", str(exc))   # counted, skipped
                    continue
                self.ctx.emit(COMPASS, {"stamp_ns": ..., "source": "mycompass",
                                        "heading_deg": heading, "reference": "magnetic"})

Chosen with ``driver = "mypkg.mycompass:MyCompass"`` or an entry point (docs/sensors.md).
"""

from __future__ import annotations

import logging
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

from schemas.registry import Topic
from services.sensors.settings import SensorsSettings

Emit = Callable[[Topic, dict], bool]
Subscribe = Callable[[Topic | tuple[Topic, ...], Callable[[Topic, dict], None]], None]
log = logging.getLogger(__name__)
HEALTHY_RUN_S = 30.0  # wall s: a driver run this long before a crash was working (supervise)
PUBLISHING_RUN_S = 5.0  # wall s: as long, if it published: it was working (supervise)


class DriverContext:
    """What a driver may use: its settings, a stop event, emit/reject, status, subscriptions.

    ``emit`` validates against the topic's schema and publishes; an invalid message is counted
    as a rejection (never raised), so a driver bug in one message does not stop the service.
    """

    def __init__(self, settings: SensorsSettings, stop: threading.Event, emit: Emit,
                 reject: Callable[[str, str], None], subscribe: Subscribe,
                 on_state: Callable[[str], None] | None = None,
                 alive: Callable[[], list[str]] = list) -> None:
        self.settings = settings
        # subscribe(topic or tuple of topics, handler): a tuple comes through one subscriber,
        # which keeps the publisher's order between its keys.
        self.subscribe = subscribe
        self.alive = alive  # names of the services whose liveliness token is present
        self._on_state = on_state
        self.stop = stop
        self._emit = emit
        self.published = 0  # messages emit took: supervise tells a working driver by them
        self.reject = reject
        self.state = "running"  # "running" or "degraded": goes to the health message
        self.status: dict[str, Any] = {}  # shown under details on the health message

    def emit(self, topic: Topic, msg: dict) -> bool:
        """Validate and publish; False (counted by the service) if the message was refused."""
        ok = self._emit(topic, msg)
        self.published += ok
        return ok

    def set_status(self, state: str, **status: Any) -> None:
        """Report "running" or "degraded" (e.g. device lost, retrying) with details."""
        if state not in ("running", "degraded"):
            raise ValueError(f"driver state must be running or degraded, not {state!r}")
        self.state = state
        self.status = dict(status)
        if self._on_state is not None:
            self._on_state(state)

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds`` of wall time; True if the service is stopping."""
        return self.stop.wait(seconds)

    def wait_for_services(self, names: Sequence[str], timeout_s: float | None = None) -> bool:
        """Before the first message: wait for the liveliness of every service in ``names`` (those
        that take what the driver publishes: a replayed file is not lost on a consumer still
        starting), at most ``timeout_s`` of wall time (None: until they come), then go on
        without the missing ones (warned). False if the service is stopping first."""
        want = sorted(set(names))
        if not want:
            return not self.stop.is_set()
        t0 = last_log = time.monotonic()
        while not self.stop.is_set():
            missing = sorted(set(want) - set(self.alive()))
            waited = time.monotonic() - t0
            if not missing:
                log.info("waited for %s: all alive after %.1f s", ", ".join(want), waited)
                self.set_status("running")
                return True
            if timeout_s is not None and waited >= timeout_s:
                log.warning("%s not alive after %.0f s: starting without them", ", ".join(missing),
                            timeout_s)
                self.set_status("running")
                return True
            self.set_status("running", waiting_for=missing)
            if time.monotonic() - last_log > 5.0:
                last_log = time.monotonic()
                # a planner warming up takes seconds: only a long wait is worth a warning
                level = logging.WARNING if waited > 30.0 else logging.INFO
                log.log(level, "waiting for %s before the first message", ", ".join(missing))
            self.wait(0.2)
        return False


class Spells:
    """Conditions of a live link that keep a driver degraded while any lasts (a silence, lines
    that are not sentences): each begins once, counted in ``begun`` (the driver's, kept over
    reconnections), logged with the status's error, and ends with the data back; the driver is
    running again only when none lasts."""

    def __init__(self, ctx: DriverContext, begun: Counter[str] | None = None) -> None:
        self.ctx = ctx
        self.begun: Counter[str] = Counter() if begun is None else begun
        self.active: dict[str, str] = {}  # name: the error it reports

    def begin(self, name: str, error: str) -> bool:
        """Start ``name`` (False if it lasts already: a spell is counted once)."""
        if name in self.active:
            return False
        self.active[name] = error
        self.begun[name] += 1  # before the status says so: health never shows one short
        self.ctx.set_status("degraded", error=error)
        log.warning("%s", error)
        return True

    def end(self, name: str, note: str) -> None:
        if self.active.pop(name, None) is None:
            return
        log.info("%s", note)
        if self.active:  # another one still lasts: its error stands
            self.ctx.set_status("degraded", error=next(iter(self.active.values())))
        else:
            self.ctx.set_status("running")


class Driver(ABC):
    """Base class of every driver. Subclasses implement ``run``; ``details`` is optional."""

    def __init__(self, ctx: DriverContext) -> None:
        self.ctx = ctx

    @abstractmethod
    def run(self) -> None:
        """Produce messages until ``ctx.stop`` is set or the input ends. Must not block for
        more than about half a second without checking ``ctx.stop``."""

    def details(self) -> dict[str, Any]:
        """Driver-specific counters for the health message (units in the names)."""
        return {}


def supervise(driver: Driver, ctx: DriverContext,
              clock: Callable[[], float] = time.monotonic) -> None:
    """Call ``driver.run()`` until it returns (the input ended) or the service stops. A crash
    is logged, reported "degraded" and ``run()`` called again after ``backoff``: the service
    never dies of its input. The back-off grows over crashes in a row only: a run that lasted
    HEALTHY_RUN_S, or PUBLISHING_RUN_S and published a message, was a working driver, and the
    count starts again (else, after five crashes in a voyage, each later one cost retry_max_s
    of data); one that publishes and crashes at once, every time, still backs off."""
    crashes = 0
    while not ctx.stop.is_set():
        t0, published = clock(), ctx.published
        try:
            driver.run()
            return
        except Exception as exc:
            log.exception("driver %s failed", ctx.settings.driver)
            ran_s = clock() - t0
            if ran_s >= HEALTHY_RUN_S or (ctx.published > published and ran_s >= PUBLISHING_RUN_S):
                crashes = 0
            wait = backoff(crashes, ctx.settings.retry_max_s)
            ctx.set_status("degraded", error=f"driver failed: {exc!r}", retry_in_s=wait)
            crashes += 1
            ctx.wait(wait)


def backoff(attempt: int, max_s: float) -> float:
    """Wait before reconnect attempt ``attempt`` (0-based): 0.5 s doubling up to ``max_s``."""
    return min(max_s, 0.5 * 2 ** min(attempt, 10))


class Reconnector:
    """Open a device or connection, serve it, and reopen it after a failure: ``open`` failures
    retried with ``backoff``, a lost connection after 0.5 s; the driver reports "degraded" (with
    the error) meanwhile and "running" once open. ``reconnects`` counts successful reopenings."""

    def __init__(self, ctx: DriverContext, what: str) -> None:
        self.ctx, self.what = ctx, what
        self.reconnects = 0

    def run(self, open_: Callable[[], None], serve: Callable[[], bool],
            close: Callable[[], None],
            open_errors: tuple[type[BaseException], ...] = (OSError,)) -> None:
        """``serve`` reads until it returns True (finished: stop or end of input) or raises
        OSError (lost: reopen). Returns when finished or on ``ctx.stop``."""
        ctx, attempt = self.ctx, 0
        while not ctx.stop.is_set():
            try:
                open_()
            except open_errors as exc:
                close()
                if ctx.stop.is_set():  # e.g. a name lookup given up for the stop: no failure
                    return
                wait = backoff(attempt, ctx.settings.retry_max_s)
                ctx.set_status("degraded", error=f"{self.what}: {exc}", retry_in_s=wait,
                               attempts=attempt + 1)
                log.warning("%s: cannot open (%s); retry in %.1f s", self.what, exc, wait)
                attempt += 1
                ctx.wait(wait)
                continue
            if attempt:
                self.reconnects += 1
            attempt = 0
            ctx.set_status("running")
            try:
                if serve():
                    return
            except OSError as exc:
                ctx.set_status("degraded", error=f"{self.what}: {exc}", retry_in_s=0.5,
                               attempts=1)
                log.warning("%s: lost (%s); reconnecting", self.what, exc)
                attempt = 1
                ctx.wait(0.5)
            finally:
                close()
