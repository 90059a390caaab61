"""Starting and stopping the system's processes: each in its own process group, stopped by
SIGTERM and, after a grace period, SIGKILL. Used by ``usv up``, the tests and the benchmarks."""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from usv import paths

log = logging.getLogger(__name__)

ROOT = paths.ROOT

SERVICE_MODULES = {
    "sensors": "services.sensors",
    "fusion": "services.fusion",
    "planner": "services.planner",
    "monitor": "services.monitor",
}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def child_env(extra: dict[str, str] | None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.update(extra or {})
    return env


PARENT_ENV = "USV_EXIT_WITH_PARENT"  # spawn sets it to its pid: its children stop without it


def exit_with_parent(stop: threading.Event) -> None:
    """Started by ``spawn`` (``usv up``, a test, a benchmark: PARENT_ENV holds the spawner's
    pid)? Then set ``stop`` once that process is gone, e.g. SIGKILLed: each child has its own
    session, so nothing else would stop it and the whole vessel (or a killed test run's router)
    would run on, orphaned. Checked every second on a daemon thread."""
    pid = os.environ.get(PARENT_ENV, "")
    if not pid.isdigit():
        return

    def watch() -> None:
        while not stop.wait(1.0):
            if os.getppid() != int(pid):  # reparented: the parent has died
                log.warning("usv up (pid %s) is gone: stopping", pid)
                stop.set()
                return

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def spawn(args: Sequence[str], *, env: dict[str, str] | None = None, log: Path | None = None,
          cwd: Path | None = None) -> subprocess.Popen:
    """Start ``python args...`` in a new process group, output to ``log`` (or inherited); a
    router or service started so stops once this process is gone (``exit_with_parent``)."""
    out = open(log, "ab") if log else None  # noqa: SIM115 - closed by the child's exit
    try:
        # cwd: the caller's by default, so relative paths mean what they mean in its shell
        return subprocess.Popen([sys.executable, *args],
                                env=child_env({PARENT_ENV: str(os.getpid()), **(env or {})}),
                                cwd=cwd,
                                stdout=out, stderr=subprocess.STDOUT if out else None,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    finally:
        if out:
            out.close()


def spawn_router(port: int, *, extra: Sequence[str] = (), log: Path | None = None,
                 env: dict[str, str] | None = None) -> subprocess.Popen:
    return spawn(["-m", "usv", "router", "--listen", loopback_endpoint(port), *extra], log=log,
                 env=env)


def spawn_service(name: str, endpoint: str, *, extra: Sequence[str] = (),
                  log: Path | None = None, env: dict[str, str] | None = None) -> subprocess.Popen:
    return spawn(["-m", SERVICE_MODULES[name], "--connect", endpoint, *extra], log=log, env=env)


def wait_until(pred: Callable[[], object], timeout: float = 10.0, step: float = 0.05) -> bool:
    """Poll ``pred`` every ``step`` s until it is true or ``timeout`` s pass; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


def port_in_use(port: int) -> bool:
    """Does something accept connections on 127.0.0.1:``port``?"""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_for_port(port: int, timeout: float = 10.0, *, stop: threading.Event | None = None,
                  proc: subprocess.Popen | None = None) -> bool:
    """Until something listens on 127.0.0.1:``port``: True. False as soon as ``stop`` is set or
    ``proc`` (the process that should listen there) has exited; TimeoutError after ``timeout``."""
    deadline = time.monotonic() + timeout
    pause = stop.wait if stop is not None else time.sleep  # True: stopped
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        if (proc is not None and proc.poll() is not None) or pause(0.05):
            return False
    raise TimeoutError(f"nothing listening on 127.0.0.1:{port} after {timeout} s")


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, grace: float = 3.0,
         signalled: bool = False) -> float:
    """Signal the process's group (unless ``signalled`` already); SIGKILL after ``grace`` s.
    Returns seconds until it exited."""
    t0 = time.monotonic()
    if proc.poll() is None:
        if not signalled:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    return time.monotonic() - t0


def stop_all(procs: Sequence[subprocess.Popen], sig: int = signal.SIGTERM,
             grace: float = 3.0) -> float:
    """Signal every process group at once, then wait for each (SIGKILL after ``grace``)."""
    t0 = time.monotonic()
    for proc in procs:
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
    for proc in procs:
        stop(proc, sig, max(0.1, grace - (time.monotonic() - t0)), signalled=True)
    return time.monotonic() - t0


def group_alive(pgid: int) -> bool:
    """True if any process of group ``pgid`` is left (an orphan)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
