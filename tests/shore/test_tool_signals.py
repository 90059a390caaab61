"""Ctrl-C and SIGTERM stop every shore tool within 2 s, with 130 and 143, whatever it is blocked
on: a connect to a peer that accepts TCP and never answers (zenoh.open held on ~7 s, deaf to
signals: watch went on and exited 5, status and plan died by SIGTERM with their session
open), a plan query nobody answers, status's listening, watch's loop. Real processes."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from schemas.registry import PATH
from tests.conftest import wait_until
from usv import procs
from usv.session import ZenohSettings, open_session

TOOLS = {"watch": ["watch"], "status": ["status", "--wait", "30"],
         "plan": ["plan", "--to", "50.35,-4.15", "--timeout", "30"]}
RC = {signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.fixture
def mute_peer() -> Iterator[tuple[int, list[socket.socket]]]:
    """A TCP port that accepts connections and never says a word; the accepted sockets."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    accepted: list[socket.socket] = []

    def accept() -> None:
        while True:
            try:
                accepted.append(srv.accept()[0])
            except OSError:  # closed at the end of the test
                return

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield srv.getsockname()[1], accepted
    finally:
        srv.close()
        for s in accepted:
            s.close()


def spawn(*args: str) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if not k.startswith("USV_")}
    env["PYTHONPATH"] = str(procs.ROOT)
    return subprocess.Popen([sys.executable, "-m", "usv", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def stop_within_2s(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    t0 = time.monotonic()
    os.kill(proc.pid, sig)
    try:
        _out, err = proc.communicate(timeout=2.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"still running 2 s after {signal.Signals(sig).name}")
    assert time.monotonic() - t0 < 2.0
    return proc.returncode, err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
@pytest.mark.parametrize("tool", sorted(TOOLS))
@pytest.mark.parametrize("proto", ["tcp", "tls"])
def test_a_signal_during_a_hung_connect(mute_peer, tool: str, sig: int, proto: str) -> None:
    port, accepted = mute_peer
    proc = spawn(*TOOLS[tool], "-e", f"{proto}/127.0.0.1:{port}")
    # the tool is inside zenoh.open once its link reached the peer
    assert wait_until(lambda: accepted, 15), proc.communicate(timeout=10)
    time.sleep(0.3)
    rc, err = stop_within_2s(proc, sig)
    assert rc == RC[sig], err
    assert "Traceback" not in err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_signal_while_connected(router: str, sig: int) -> None:
    """status listening, plan waiting for an answer, watch in its loop (Ctrl-C was exit 0)."""
    held: list[zenoh.Query] = []
    with open_session(ZenohSettings(connect=[router])) as vessel:
        q = vessel.declare_queryable(PATH.key, held.append)  # a planner that never answers
        try:
            running = {name: spawn(*args, "-e", router) for name, args in TOOLS.items()}
            # connected: plan's query has arrived (watch's asks without a payload); give the
            # others as long again
            planned = lambda: any(h.payload is not None for h in held)  # noqa: E731
            assert wait_until(planned, 20), running["plan"].communicate(timeout=10)
            time.sleep(1.0)
            for name, proc in running.items():
                assert proc.poll() is None, (name, proc.communicate())
                rc, err = stop_within_2s(proc, sig)
                assert rc == RC[sig], (name, err)
                assert "Traceback" not in err, (name, err)
        finally:
            for query in held:
                query.drop()
            q.undeclare()
