"""Stopping on SIGTERM / SIGINT without a deadlock.

A Python signal handler runs in the main thread between two bytecodes, possibly while that
thread holds a lock. ``Event.set()`` in the handler, while the main thread is inside
``wait()`` on the same event (re-acquiring its condition's lock), blocks forever: the monitor
hung so after SIGTERM, rarely (twice in CI, once in 60 runs on a loaded machine; its stack dump
showed ``_on_signal`` -> ``Event.set`` inside ``Event.wait``). So the handler only writes the
signal's number to a pipe, which is async-signal-safe, and a daemon thread reads it and does the
rest: the caller's ``on_signal`` (logging, say), then ``stop.set()``.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterable

DEFAULT_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def stop_on_signals(stop: threading.Event, signals: Iterable[int] = DEFAULT_SIGNALS,
                    on_signal: Callable[[int], None] | None = None) -> None:
    """Set ``stop`` (after calling ``on_signal(signum)``) when one of ``signals`` arrives; call
    from the main thread (Python installs handlers only there)."""
    r, w = os.pipe()
    os.set_blocking(w, False)

    def handler(signum: int, _frame: object) -> None:
        try:
            os.write(w, bytes([signum]))
        except OSError:  # the pipe is full (a storm of signals): those queued are enough
            pass

    def relay() -> None:
        while True:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if not data:
                return
            for signum in data:
                if on_signal is not None:
                    on_signal(signum)
                stop.set()

    threading.Thread(target=relay, name="signal-relay", daemon=True).start()
    for sig in signals:
        signal.signal(sig, handler)


def exit_on_signals_while_starting(name: str, signals: Iterable[int] = DEFAULT_SIGNALS) -> None:
    """Until ``stop_on_signals`` replaces it: a signal ends the process at once, exit 0, with one
    line on stderr (nothing is open yet to close). A container's main process is PID 1, for
    which the kernel drops a signal that has no handler: without this, ``docker compose stop``
    during a service's imports (about a second) was ignored, and Docker killed the container
    after its grace period. ``os._exit``, not SystemExit: raised in the middle of numpy's or
    numba's imports, the exception was swallowed there (start-up went on, the stop lost) or
    turned into an ImportError or an abort, about 3 % of signals in a review's runs. Call from
    the main thread, first thing. (The ~40 ms from exec to this call stay uncovered.)"""
    lines = {sig: f"usv {name}: {signal.Signals(sig).name} while starting, exiting\n".encode()
             for sig in signals}

    def handler(signum: int, _frame: object) -> None:
        os.write(2, lines.get(signum, b"usv: signal while starting, exiting\n"))
        os._exit(0)

    for sig in lines:
        signal.signal(sig, handler)


class SignalStop:
    """A stop event set by SIGTERM or SIGINT (through ``stop_on_signals``), remembering the first
    one: a command-line tool then exits ``rc``, 128 + its number as a shell reports a death by
    that signal (Ctrl-C 130, SIGTERM 143). Create from the main thread; as a context manager,
    the previous handlers come back at its end (a tool's ``main`` called in a test's process).
    """

    def __init__(self, signals: Iterable[int] = DEFAULT_SIGNALS) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        sigs = tuple(signals)
        self._previous = {sig: signal.getsignal(sig) for sig in sigs}
        stop_on_signals(self.event, sigs, on_signal=self._got)

    def __enter__(self) -> SignalStop:
        return self

    def __exit__(self, *_exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _got(self, signum: int) -> None:
        if self.signum is None:
            self.signum = signum

    @property
    def rc(self) -> int:
        """The exit status for the signal that came (0 if none did)."""
        return 0 if self.signum is None else 128 + self.signum
