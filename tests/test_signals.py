"""usv.signals: a signal that arrives while the main thread holds the stop event's own lock
still stops the process. Setting the event in the handler itself deadlocks there; that is how
the monitor hung after SIGTERM (its stack dump: the handler's Event.set inside Event.wait)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The main thread takes the event's condition lock (CPython's Event keeps it as ``_cond``: the
# lock Event.wait re-acquires when it wakes), then signals itself: the handler runs right away,
# in this thread, with the lock held.
SCRIPT = textwrap.dedent("""
    import os, signal, sys, threading, time
    sys.path.insert(0, sys.argv[1])
    stop = threading.Event()
    got = []
    if sys.argv[2] == "in_handler":
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    else:
        from usv.signals import stop_on_signals
        stop_on_signals(stop, on_signal=got.append)
    with stop._cond:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)
    print("stopped" if stop.wait(5) else "not stopped", got)
""")


def _run(mode: str) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT), mode],
                              capture_output=True, text=True, timeout=3)
    except subprocess.TimeoutExpired:
        return None  # hung


def test_a_signal_while_the_event_is_locked_stops_the_process() -> None:
    r = _run("relay")
    assert r is not None and r.returncode == 0, r
    assert r.stdout.strip() == "stopped [15]"  # on_signal got SIGTERM's number


def test_setting_the_event_in_the_handler_is_what_deadlocks() -> None:
    assert _run("in_handler") is None  # the case usv.signals exists for
