"""Service runtime: one session, one liveliness token, a health heartbeat, and one stop path.

The token is declared by ``ready()``, once the service's subscriptions are: "alive" means it
takes messages now (a client that waits for it and then publishes loses nothing). Until then
health says state "starting".

SIGTERM and SIGINT set ``stop``; the service's loop returns; leaving the ``with`` block
undeclares everything and closes the Zenoh session (zenoh-python hangs at exit if a session is
left open), waiting at most ``usv.session.CLOSE_TIMEOUT_S`` (a router that does not read its
link held zenoh's close 10 s; the entry then ends the process without it), so a service exits
well within 2 s.

    with ServiceRuntime("fusion", zenoh_settings) as rt:
        rt.bus.subscribe(GPS, inbox.put)
        rt.ready()
        while not rt.stop.is_set():
            ...
"""

from __future__ import annotations

import faulthandler
import gc
import logging
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from schemas.registry import HEALTH
from usv import procs
from usv.bus import Bus
from usv.codec import MessageError
from usv.session import ZenohSettings, close_session, open_session
from usv.signals import stop_on_signals

log = logging.getLogger(__name__)
# A service still stopping this long after the signal, at the edge of its 2 s budget (the
# monitor's drain alone may take 1.2 s), writes every thread's stack to stderr (its log): a
# rare shutdown hang then says where it was (so the deadlock usv/signals.py avoids was found).
STUCK_STACKS_S = 1.9


class ServiceRuntime:
    def __init__(self, name: str, zenoh_settings: ZenohSettings, *,
                 health_period_s: float = 1.0, handle_signals: bool = True) -> None:
        self.name = name
        self.zs = zenoh_settings
        self.stop = threading.Event()
        self.state = "starting"
        self.sim_time_ns = 0  # latest sensor/simulation time the service has handled
        self.details: Callable[[], dict[str, Any]] = dict
        self._health_period_s = health_period_s
        self._handle_signals = handle_signals
        self._t0 = time.monotonic()
        self._thread: threading.Thread | None = None
        self.session: Any = None
        self.bus: Bus = None  # type: ignore[assignment]
        self._token: Any = None
        self._signalled = False  # the stop came from a signal: the stack dump is armed

    def _on_signal(self, signum: int) -> None:  # on usv.signals' relay thread, not in the handler
        log.info("%s: %s, stopping", self.name, signal.Signals(signum).name)
        if not self.stop.is_set():
            faulthandler.dump_traceback_later(STUCK_STACKS_S, exit=False)
            self._signalled = True

    def __enter__(self) -> ServiceRuntime:
        if self._handle_signals and threading.current_thread() is threading.main_thread():
            stop_on_signals(self.stop, on_signal=self._on_signal)
        try:
            self.session = open_session(self.zs)
        except zenoh.ZError as exc:  # no router there: one line, not a traceback
            raise SystemExit(f"{self.name}: cannot open a Zenoh session (connect "
                             f"{self.zs.connect or 'from the config'}): {exc}") from None
        self.bus = Bus(self.session, self.zs.namespace, self.name)
        self._health_pub = self.bus.publisher(HEALTH, service=self.name)
        procs.exit_with_parent(self.stop)
        self._thread = threading.Thread(target=self._heartbeat, name=f"{self.name}-health",
                                        daemon=True)
        self._thread.start()
        log.info("%s: up (namespace %r)", self.name, self.zs.namespace)
        return self

    def ready(self) -> None:
        """Subscriptions and queryables are declared: settle the heap, declare the liveliness
        token, state "running" (unless the service already reported another)."""
        if self._token is None:
            self.settle()
            self._token = self.bus.liveliness_token(self.name)
        if self.state == "starting":
            self.state = "running"
        self.publish_health()  # now, not at the next beat: "alive" and "running" agree at once

    @staticmethod
    def settle() -> None:
        """Start-up is over: collect once, then hide every object alive now from the garbage
        collector (gc.freeze). A full collection scans all tracked objects holding the GIL: with
        the imports, chart and Zenoh in sight it paused fusion's message path ~16 ms (measured);
        frozen, only what the loop itself allocates is scanned. ``ready`` calls it."""
        gc.collect()
        gc.freeze()

    def health(self) -> dict[str, Any]:
        snap = self.bus.stats.snapshot()
        try:
            details = self.details()
        except Exception as exc:  # a broken status callback must not stop the heartbeat
            details = {"error": repr(exc)}
        return {"stamp_ns": int(self.sim_time_ns), "source": self.name, "service": self.name,
                "state": self.state, "uptime_s": time.monotonic() - self._t0, **snap,
                "details": details}

    def publish_health(self) -> None:
        msg = self.health()
        try:
            self._health_pub.put(msg)
        except MessageError as exc:  # details the schema refuses: say so rather than go silent
            log.error("%s: health refused (%s); published without its details", self.name, exc)
            try:
                state = "stopping" if msg["state"] == "stopping" else "degraded"
                self._health_pub.put({**msg, "state": state,
                                      "details": {"health_error": exc.reason}})
            except Exception:
                log.exception("%s: health not published", self.name)
        except Exception:
            log.exception("%s: health not published", self.name)

    def _heartbeat(self) -> None:
        while not self.stop.wait(self._health_period_s):
            self.publish_health()

    def wait(self, timeout: float | None = None) -> bool:
        """Sleep until stopped or ``timeout`` (wall seconds); True if stopped."""
        return self.stop.wait(timeout)

    def __exit__(self, *exc: Any) -> None:
        self.state = "stopping"
        self.stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        try:
            self.publish_health()
            self.bus.close()
        finally:
            close_session(self.session)  # bounded: a router not reading must not hold the stop
            if not self._signalled:
                faulthandler.cancel_dump_traceback_later()
            # else left armed: a process that still has not exited STUCK_STACKS_S after the
            # signal (a hang in the interpreter's exit: a thread, atexit) says where, too
        log.info("%s: stopped", self.name)
