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

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterable

DEFAULT_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class Relay:
    """The pipe and thread of one ``stop_on_signals``; ``close`` releases them."""

    def __init__(self, w: int, thread: threading.Thread) -> None:
        self._w, self._thread = w, thread

    def close(self, timeout: float = 0.5) -> None:
        """Close the pipe's write end: the thread relays what is in the pipe, then ends and
        closes the read end. Only once the handlers writing to it are gone (replaced): the fd's
        number could otherwise be reused by another file, which a signal would then write to."""
        if self._w < 0:
            return
        os.close(self._w)
        self._w = -1
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)  # a few ms: it only calls on_signal and stop.set()


def stop_on_signals(stop: threading.Event, signals: Iterable[int] = DEFAULT_SIGNALS,
                    on_signal: Callable[[int], None] | None = None) -> Relay:
    """Set ``stop`` (after calling ``on_signal(signum)``) when one of ``signals`` arrives; call
    from the main thread (Python installs handlers only there). A process's own stop lasts as
    long as it does; whatever ends sooner (``SignalStop``) closes the returned ``Relay`` once it
    has put the previous handlers back."""
    r, w = os.pipe()
    os.set_blocking(w, False)

    def handler(signum: int, _frame: object) -> None:
        try:
            os.write(w, bytes([signum]))
        except OSError:  # the pipe is full (a storm of signals): those queued are enough
            pass

    def relay() -> None:
        try:
            while True:
                try:
                    data = os.read(r, 64)
                except OSError:
                    return
                if not data:  # Relay.close
                    return
                for signum in data:
                    if on_signal is not None:
                        on_signal(signum)
                    stop.set()
        finally:
            with contextlib.suppress(OSError):
                os.close(r)

    thread = threading.Thread(target=relay, name="signal-relay", daemon=True)
    thread.start()
    for sig in signals:
        signal.signal(sig, handler)
    return Relay(w, thread)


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
    that signal (Ctrl-C 130, SIGTERM 143). Create from the main thread, as a context manager:
    at its end (``close``) the previous handlers come back and the relay's pipe and thread are
    released (a tool's ``main`` called again and again in a test's process left one of each
    per call).
    """

    def __init__(self, signals: Iterable[int] = DEFAULT_SIGNALS) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        sigs = tuple(signals)
        self._previous = {sig: signal.getsignal(sig) for sig in sigs}
        self._relay = stop_on_signals(self.event, sigs, on_signal=self._got)

    def __enter__(self) -> SignalStop:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        """The previous handlers back, then the relay released (in this order: see
        ``Relay.close``). A signal already in the pipe is still relayed to ``event``."""
        # once: a second close must not undo handlers installed since the first
        previous, self._previous = self._previous, {}
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        self._relay.close()

    def _got(self, signum: int) -> None:
        if self.signum is None:
            self.signum = signum

    @property
    def rc(self) -> int:
        """The exit status for the signal that came (0 if none did)."""
        return 0 if self.signum is None else 128 + self.signum
