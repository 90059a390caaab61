"""usv.signals: a signal that arrives while the main thread holds the stop event's own lock
still stops the process. Setting the event in the handler itself deadlocks there; that is how
the monitor hung after SIGTERM (its stack dump: the handler's Event.set inside Event.wait)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from usv import procs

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


# --- a signal during a service's start-up (before its runtime installs stop_on_signals) ---------

def _catches_sigterm(pid: int) -> bool:
    """Has process ``pid`` a handler for SIGTERM (the SigCgt mask of /proc/PID/status)?"""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(int(line.split()[1], 16) for line in status.splitlines()
                if line.startswith("SigCgt:"))
    return bool(mask >> (signal.SIGTERM - 1) & 1)


def _sigterm_while_starting(cmd: list[str]) -> tuple[int | None, str, float]:
    """Start ``cmd`` (``python -m usv sensors`` in it, as its last process), SIGTERM that python
    as soon as it catches SIGTERM at all; (exit code or None if alive 5 s later, stderr, s)."""
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        def target() -> int | None:  # the python itself (under unshare, its only child)
            if cmd[0] != "unshare":
                return p.pid
            kids = Path(f"/proc/{p.pid}/task/{p.pid}/children").read_text().split()
            return int(kids[0]) if kids else None

        assert procs.wait_until(lambda: (t := target()) is not None and _catches_sigterm(t),
                                10, 0.002), "python never caught SIGTERM"
        pid = target()
        assert pid is not None
        t0 = time.monotonic()
        os.kill(pid, signal.SIGTERM)
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            return None, "", time.monotonic() - t0
        return p.returncode, p.stderr.read(), time.monotonic() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _service_cmd() -> list[str]:
    # a port nobody listens on: the service would retry there; it is stopped long before
    return [sys.executable, "-m", "usv", "sensors", "--connect",
            procs.loopback_endpoint(procs.free_port())]


def test_a_sigterm_during_imports_exits_at_once_and_cleanly() -> None:
    rc, err, took = _sigterm_while_starting(_service_cmd())
    assert rc == 0 and "usv sensors: SIGTERM while starting, exiting" in err, (rc, err)
    assert took < 2.0


def _can_be_pid1() -> bool:
    if not shutil.which("unshare"):
        return False
    r = subprocess.run(["unshare", "--pid", "--fork", "--kill-child", "true"],
                       capture_output=True)
    return r.returncode == 0


@pytest.mark.skipif(not _can_be_pid1(), reason="unshare --pid needs root (CAP_SYS_ADMIN)")
def test_a_sigterm_during_imports_stops_pid1() -> None:
    """As a container's main process (PID 1 of its namespace) a signal without a handler is
    dropped: `docker compose stop` during the service's imports was ignored, and Docker killed
    the container after the grace period."""
    rc, err, took = _sigterm_while_starting(
        ["unshare", "--pid", "--fork", "--kill-child", *_service_cmd()])
    assert rc == 0 and "SIGTERM while starting" in err, (rc, err)
    assert took < 2.0


# --- SignalStop (the shore tools' stop): released at its end --------------------------------

def _relays() -> int:
    return sum(t.name == "signal-relay" for t in threading.enumerate())


def test_signal_stop_releases_its_pipe_and_thread() -> None:
    # each one left a pipe (two fds) and a relay thread behind: a tool's main called in a test's
    # process, again and again
    from usv.signals import SignalStop

    fds, relays = len(os.listdir("/proc/self/fd")), _relays()
    before = signal.getsignal(signal.SIGTERM)
    for _ in range(20):
        with SignalStop() as stop:
            assert _relays() == relays + 1
        assert stop.rc == 0
    assert procs.wait_until(lambda: _relays() == relays, 2)
    assert len(os.listdir("/proc/self/fd")) == fds
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_signal_stop_still_stops_on_a_signal_and_tells_which() -> None:
    from usv.signals import SignalStop

    relays = _relays()
    with SignalStop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.event.wait(2) and stop.rc == 143
    assert procs.wait_until(lambda: _relays() == relays, 2)
