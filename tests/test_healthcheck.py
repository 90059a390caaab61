"""The container healthcheck (usv.healthcheck) on real processes: a router is healthy when it
listens, a service when it holds its connection to the router, anything else is not."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import wait_until

from usv import healthcheck, procs
from usv.healthcheck import check, endpoint_ports


def test_endpoint_ports() -> None:
    assert endpoint_ports("tcp/router:7447") == {7447}
    assert endpoint_ports("tcp/10.0.0.1:7447, tls/[::1]:7448#iface=eth0") == {7447, 7448}
    assert endpoint_ports("") == set()


def test_router_process_is_healthy(tmp_path) -> None:
    port = procs.free_port()
    p = procs.spawn_router(port, log=tmp_path / "router.log")
    try:
        procs.wait_for_port(port)
        ok, reason = check(p.pid, env={})
        assert ok, reason
        assert str(port) in reason
    finally:
        procs.stop(p)
    ok, reason = check(p.pid, env={})
    assert not ok and "no process" in reason


def test_service_is_healthy_only_while_linked_to_the_router(router, tmp_path) -> None:
    port = int(router.rsplit(":", 1)[1])
    p = procs.spawn_service("fusion", router, log=tmp_path / "fusion.log")
    try:
        env = {"USV_ZENOH_CONNECT": router}
        assert wait_until(lambda: check(p.pid, env)[0], 30), (tmp_path / "fusion.log").read_text()
        assert f"port {port}" in check(p.pid, env)[1]
        # connected, but not to the port the container was told about: unhealthy
        ok, reason = check(p.pid, {"USV_ZENOH_CONNECT": "tcp/router:1"})
        assert not ok and "port 1" in reason
    finally:
        procs.stop(p)


def test_process_without_sockets_is_unhealthy(router, client) -> None:
    # the sockets of the network namespace are not the process's own: this test's client is
    # connected to the router, and the router listens, while the sleeper holds no socket
    port = int(router.rsplit(":", 1)[1])
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    as_router = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)", "router"])
    try:
        ok, reason = check(p.pid, env={"USV_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}"})
        assert not ok and "no established TCP connection" in reason, reason
        ok, reason = check(p.pid, env={})
        assert not ok and "no established TCP connection" in reason, reason
        ok, reason = check(as_router.pid, env={})
        assert not ok and reason == "router holds no listening TCP socket", reason
    finally:
        for q in (p, as_router):
            q.kill()
            q.wait()


def test_main_exit_code(tmp_path) -> None:
    port = procs.free_port()
    p = procs.spawn_router(port, log=tmp_path / "router.log")
    try:
        procs.wait_for_port(port)
        out = subprocess.run([sys.executable, "-m", "usv.healthcheck", str(p.pid)],
                             capture_output=True, text=True, cwd=procs.ROOT)
        assert out.returncode == 0 and out.stdout.startswith("healthy"), out.stdout
    finally:
        procs.stop(p)
    out = subprocess.run([sys.executable, "-m", "usv.healthcheck", str(p.pid)],
                         capture_output=True, text=True, cwd=procs.ROOT)
    assert out.returncode == 1 and out.stdout.startswith("unhealthy")


@pytest.mark.parametrize("args", [["abc"], ["-5"], ["1", "2"]])
def test_a_bad_argument_is_a_usage_error(args: list[str], capsys) -> None:
    # "abc" was a ValueError traceback; "-5" was looked up as a process
    assert healthcheck.main(args) == 2
    assert capsys.readouterr().err.startswith("usage:")
