"""Real processes on a real router: messages flow, namespaces isolate, SIGTERM stops fast."""

from __future__ import annotations

import os
import signal
import time

import pytest

from schemas.registry import HEALTH
from tests.conftest import wait_until
from usv import procs
from usv.bus import Bus
from usv.session import ZenohSettings, open_session


def _health_seen(endpoint: str, namespace: str = ""):
    session = open_session(ZenohSettings(connect=[endpoint], namespace=namespace))
    bus = Bus(session, namespace)
    seen: dict[str, dict] = {}
    bus.subscribe(HEALTH, lambda _t, m: seen.__setitem__(m["service"], m))
    return session, bus, seen


def test_two_services_publish_and_are_alive(router, tmp_path) -> None:
    session, bus, seen = _health_seen(router)
    services = [procs.spawn_service(n, router, log=tmp_path / f"{n}.log")
                for n in ("sensors", "fusion")]
    try:
        assert wait_until(lambda: {"sensors", "fusion"} <= set(seen), 20), (
            (tmp_path / "fusion.log").read_text())
        assert {"sensors", "fusion"} <= set(bus.alive_services())
        assert seen["fusion"]["state"] == "running"
    finally:
        for p in services:
            procs.stop(p)
        session.close()


def test_namespaces_do_not_see_each_other(router, tmp_path) -> None:
    s_a, _, seen_a = _health_seen(router, "boat_a")
    s_b, bus_b, seen_b = _health_seen(router, "boat_b")
    p = procs.spawn_service("fusion", router, extra=["--namespace", "boat_a"],
                            log=tmp_path / "f.log")
    try:
        assert wait_until(lambda: "fusion" in seen_a, 20)
        time.sleep(1.5)
        assert seen_b == {}
        assert bus_b.alive_services() == []
    finally:
        procs.stop(p)
        s_a.close()
        s_b.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.parametrize("name", ["sensors", "fusion", "planner", "monitor"])
def test_service_exits_within_2s_of_signal(router, tmp_path, name, sig) -> None:
    session, _, seen = _health_seen(router)
    p = procs.spawn_service(name, router, log=tmp_path / f"{name}.log",
                            env={"USV_MONITOR_LOG_DIR": str(tmp_path / "rec")})
    try:
        assert wait_until(lambda: name in seen, 30), (tmp_path / f"{name}.log").read_text()
        elapsed = procs.stop(p, sig, grace=5.0)
        assert p.returncode == 0, (tmp_path / f"{name}.log").read_text()
        assert elapsed < 2.0
        assert not procs.group_alive(p.pid)
    finally:
        procs.stop(p)
        session.close()


def test_a_service_exits_within_2s_when_its_router_does_not_read(tmp_path) -> None:
    # the router suspended (SIGSTOP: as a debugger, `docker pause` or a loaded machine would
    # hold it) while the simulated sensors flood it for fusion: once the link's buffers are full
    # (~4 MB here, in ~2 s), zenoh's session close waited 10 s and raised, exit 1
    port = procs.free_port()
    router = procs.spawn_router(port, log=tmp_path / "router.log")
    log = tmp_path / "sensors.log"
    ps = []
    try:
        procs.wait_for_port(port)
        ep = procs.loopback_endpoint(port)
        ps.append(procs.spawn_service("fusion", ep, log=tmp_path / "fusion.log"))
        ps.append(procs.spawn_service("sensors", ep, log=log,
                                      extra=["--speed-factor", "0", "--imu-hz", "1000"]))
        assert wait_until(lambda: "sensors: up" in log.read_text(), 30), log.read_text()
        time.sleep(1.0)
        os.kill(router.pid, signal.SIGSTOP)
        time.sleep(3.0)  # the link's buffers fill
        elapsed = procs.stop(ps[1], grace=12.0)
        assert ps[1].returncode == 0, log.read_text()[-3000:]
        assert elapsed < 2.0, log.read_text()[-3000:]
    finally:
        os.kill(router.pid, signal.SIGCONT)
        procs.stop_all(ps)
        procs.stop(router)


def test_the_router_exits_within_2s_when_a_client_does_not_read(tmp_path) -> None:
    # the same from the router's side: fusion suspended while the sensors flood it through
    # the router (it was 12.6 s and exit 1)
    port = procs.free_port()
    router = procs.spawn_router(port, log=tmp_path / "router.log")
    ps = []
    try:
        procs.wait_for_port(port)
        ep = procs.loopback_endpoint(port)
        ps.append(procs.spawn_service("fusion", ep, log=tmp_path / "fusion.log"))
        ps.append(procs.spawn_service("sensors", ep, log=tmp_path / "sensors.log",
                                      extra=["--speed-factor", "0", "--imu-hz", "1000"]))
        assert wait_until(lambda: "sensors: up" in (tmp_path / "sensors.log").read_text(), 30)
        time.sleep(1.0)
        os.kill(ps[0].pid, signal.SIGSTOP)
        time.sleep(3.0)
        elapsed = procs.stop(router, grace=15.0)
        text = (tmp_path / "router.log").read_text()
        assert router.returncode == 0 and elapsed < 2.0, (elapsed, text[-3000:])
    finally:
        os.kill(ps[0].pid, signal.SIGCONT)
        procs.stop_all(ps)
        procs.stop(router)


def test_router_exits_within_2s(tmp_path) -> None:
    port = procs.free_port()
    p = procs.spawn_router(port, log=tmp_path / "r.log")
    procs.wait_for_port(port)
    assert procs.stop(p, grace=5.0) < 2.0 and p.returncode == 0


@pytest.mark.parametrize("args", [["--zenoh-config", "missing.json5"],
                                  ["--zenoh-config", "bad.json5"], ["--listen", "garbage"]])
def test_a_router_with_a_bad_config_says_so_in_one_line(tmp_path, args: list[str]) -> None:
    # a missing or malformed --zenoh-config, or an endpoint that is not one, ended in a
    # zenoh.ZError traceback from router_config, before the one-line error around zenoh.open
    import subprocess
    import sys

    (tmp_path / "bad.json5").write_text("{ listen: ")
    out = subprocess.run([sys.executable, "-m", "usv", "router", *args], capture_output=True,
                         text=True, timeout=30, cwd=tmp_path, env=procs.child_env(None))
    assert out.returncode == 2, out
    assert "router not started" in out.stderr and "Traceback" not in out.stderr


def test_group_subscription_keeps_order_across_keys(router) -> None:
    from schemas.registry import COMPASS, GPS, IMU, example
    from usv.codec import encode

    pub = open_session(ZenohSettings(connect=[router]))
    sub = open_session(ZenohSettings(connect=[router]))
    got: list[tuple[str, int]] = []
    Bus(sub).subscribe_group((GPS, IMU, COMPASS), lambda t, m: got.append((t.name, m["stamp_ns"])))
    time.sleep(0.5)
    sent = []
    import zenoh

    block = zenoh.CongestionControl.BLOCK  # a loaded machine must not drop what the test counts
    pubs = {t.name: pub.declare_publisher(t.key, congestion_control=block)
            for t in (GPS, IMU, COMPASS)}
    for i in range(3000):
        topic = (GPS, IMU, COMPASS)[i % 3 if i % 7 else 0]
        pubs[topic.name].put(encode(topic.schema, {**example(topic.schema), "stamp_ns": i}))
        sent.append((topic.name, i))
    pub.put("usv/sensors/other", b"ignored")
    try:
        assert wait_until(lambda: len(got) >= len(sent), 20)
        assert got == sent
    finally:
        pub.close()
        sub.close()


def test_sensor_data_flows_to_fusion_and_bad_payloads_are_counted(router, tmp_path) -> None:
    """sensors -> fusion over the router; garbage on a key fusion reads is counted, not fatal."""
    import math

    import msgpack

    from schemas.registry import FUSED, GPS, example

    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    fused: list[dict] = []
    health: dict[str, dict] = {}
    bus.subscribe(FUSED, lambda _t, m: fused.append(m))
    bus.subscribe(HEALTH, lambda _t, m: health.__setitem__(m["service"], m))
    services = [procs.spawn_service(n, router, log=tmp_path / f"{n}.log",
                                    extra=["--speed-factor", "10"] if n == "sensors" else [])
                for n in ("fusion", "sensors")]
    try:
        assert wait_until(lambda: len(fused) >= 5, 30), (tmp_path / "fusion.log").read_text()
        gps_key = bus.key(GPS)
        bad = [b"\xc1not msgpack", msgpack.packb({"lat_deg": 1.0}),
               msgpack.packb({**example("gps_fix"), "lat_deg": math.nan})]
        for payload in bad:
            session.put(gps_key, payload)
        rejected = lambda: sum(v for k, v in health.get("fusion", {}).get("rejected", {}).items()  # noqa: E731
                               if k.startswith("gps_fix"))
        assert wait_until(lambda: rejected() >= len(bad), 10), health.get("fusion")
        n = len(fused)
        assert wait_until(lambda: len(fused) > n + 5, 10)  # still fusing
        # the refused payloads are fixes not fused: in nav_fused's count too (the simulated
        # receiver's own fixes are all good here)
        assert fused[-1]["fixes_rejected"] == len(bad), fused[-1]
        assert all(p.poll() is None for p in services)
    finally:
        for p in services:
            procs.stop(p)
        session.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP])  # Ctrl-C, terminal closed
def test_usv_up_stops_every_process_on_sigint(tmp_path, sig) -> None:
    import subprocess
    import sys

    port = procs.free_port()
    up = subprocess.Popen([sys.executable, "-m", "usv", "up", "--port", str(port), "--quiet",
                           "--log-dir", str(tmp_path)], cwd=procs.ROOT, start_new_session=True,
                          env=procs.child_env(None), stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT)
    session = None
    try:
        procs.wait_for_port(port, 30)
        session = open_session(ZenohSettings(connect=[procs.loopback_endpoint(port)]))
        bus = Bus(session)
        assert wait_until(lambda: set(bus.alive_services()) >= set(procs.SERVICE_MODULES), 60)
        session.close()
        session = None
        pids = [int(line.split()[0]) for line in subprocess.run(
            ["ps", "-o", "pid=,ppid=", "-A"], capture_output=True, text=True).stdout.splitlines()
            if int(line.split()[1]) == up.pid]
        assert len(pids) == 5  # router + four services, each in its own process group
        t0 = time.monotonic()
        up.send_signal(sig)
        up.wait(timeout=10)
        assert up.returncode == 0
        assert wait_until(lambda: not any(procs.group_alive(p) for p in pids), 5)
        assert time.monotonic() - t0 < 2.5
    finally:
        if session is not None:
            session.close()
        procs.stop(up)


def test_usv_up_refuses_a_port_in_use(tmp_path) -> None:
    import socket
    import subprocess
    import sys

    with socket.socket() as other:  # another vessel's router, say
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "usv", "up", "--port", str(port), "--quiet",
                              "--log-dir", str(tmp_path)], capture_output=True, text=True,
                             timeout=60, env=procs.child_env(None))
    assert out.returncode == 2, out
    assert f"127.0.0.1:{port} is in use" in out.stderr
    assert not (tmp_path / "router.log").exists()  # nothing was started


def test_usv_up_says_why_its_router_did_not_start(tmp_path) -> None:
    # bound but not listening: the port check passes, the router cannot bind; usv up used to
    # poll for it 10 s (deaf to SIGTERM meanwhile), then end in a TimeoutError traceback
    import socket
    import subprocess
    import sys

    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        port = other.getsockname()[1]
        t0 = time.monotonic()
        out = subprocess.run([sys.executable, "-m", "usv", "up", "--port", str(port), "--quiet",
                              "--log-dir", str(tmp_path)], capture_output=True, text=True,
                             timeout=60, env=procs.child_env(None))
        took = time.monotonic() - t0
    assert out.returncode == 1, out
    assert "usv up: the router exited:" in out.stderr and "router not started" in out.stderr
    assert "Traceback" not in out.stderr + (tmp_path / "router.log").read_text()
    assert took < 8.0  # the router's start and failure, not a 10 s wait


def test_usv_up_says_its_router_failed_to_start_not_vessel_stopped(tmp_path) -> None:
    # it said "vessel stopped" (and, for a router alive but not listening, ended in a
    # TimeoutError traceback after 10 s) though no vessel had been started
    import socket
    import subprocess
    import sys

    with socket.socket() as other:  # bound, not listening: the router cannot bind
        other.bind(("127.0.0.1", 0))
        port = other.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "usv", "up", "--port", str(port), "--quiet",
                              "--log-dir", str(tmp_path)], capture_output=True, text=True,
                             timeout=60, env=procs.child_env(None))
    assert out.returncode == 1, out
    assert "usv up: the router failed to start" in out.stderr
    assert "vessel stopped" not in out.stdout + out.stderr


def test_usv_up_gives_up_on_a_router_that_never_listens(tmp_path, monkeypatch, capsys) -> None:
    from usv import up

    def deaf_router(port: int, **kw):  # alive, never listening
        return procs.spawn(["-c", "import time; time.sleep(30)"], log=kw.get("log"))

    real_wait = procs.wait_for_port
    monkeypatch.setattr(procs, "spawn_router", deaf_router)
    monkeypatch.setattr(procs, "wait_for_port",
                        lambda port, timeout=10.0, **kw: real_wait(port, 0.5, **kw))
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
    try:
        rc = up.main(["--port", str(procs.free_port()), "--quiet", "--log-dir", str(tmp_path)])
    finally:
        for s, h in before.items():
            signal.signal(s, h)
    out = capsys.readouterr()
    assert rc == 1, out
    assert "usv up: the router failed to start" in out.err and "nothing listening" in out.err
    assert "vessel stopped" not in out.out + out.err


@pytest.mark.parametrize(("only", "says"), [("bogus", "--only: no service"),
                                            ("fusion,,sensor", "--only: no service"),
                                            (" , ", "--only: name at least one service")])
def test_usv_up_refuses_an_unknown_service(tmp_path, only: str, says: str, capsys) -> None:
    # a KeyError traceback, with the router and the services named before it already started;
    # none at all started a router alone
    from usv import up

    with pytest.raises(SystemExit) as exc:
        up.main(["--only", only, "--port", str(procs.free_port()), "--quiet",
                 "--log-dir", str(tmp_path)])
    assert exc.value.code == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "router.log").exists()


@pytest.mark.parametrize("ns", ["boat/*", "a#b"])
def test_usv_up_refuses_a_namespace_that_is_no_key_prefix(tmp_path, ns: str, capsys) -> None:
    # the router and every service started, and each service then exited 2 on its own
    from usv import up

    with pytest.raises(SystemExit) as exc:
        up.main(["--namespace", ns, "--port", str(procs.free_port()), "--quiet",
                 "--log-dir", str(tmp_path)])
    assert exc.value.code == 2
    assert f"--namespace {ns!r} is not a key prefix" in capsys.readouterr().err
    assert not (tmp_path / "router.log").exists()


@pytest.mark.parametrize("duration", ["nan", "-5", "0", "x"])
def test_usv_up_refuses_a_duration_that_is_not_one(tmp_path, duration: str, capsys) -> None:
    # NaN or a negative duration started the vessel and stopped it at once, exit 0
    from usv import up

    with pytest.raises(SystemExit) as exc:
        up.main(["--duration", duration, "--port", str(procs.free_port()), "--quiet",
                 "--log-dir", str(tmp_path)])
    assert exc.value.code == 2
    assert "--duration" in capsys.readouterr().err
    assert not (tmp_path / "router.log").exists()


@pytest.mark.parametrize("port", ["70000", "-1", "0", "x"])
def test_usv_up_refuses_a_port_that_is_not_one(tmp_path, port: str, capsys) -> None:
    # 70000 and -1 ended in an OverflowError traceback from the port check; 0 (any port) in a
    # TimeoutError 10 s later: usv up waits on the port it asked for
    from usv import up

    with pytest.raises(SystemExit) as exc:
        up.main(["--port", port, "--quiet", "--log-dir", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--port" in err and "Traceback" not in err
    assert not (tmp_path / "router.log").exists()


def test_waiting_for_a_port_ends_with_a_stop_or_with_its_process() -> None:
    import subprocess
    import sys
    import threading

    port = procs.free_port()  # nothing will listen there
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    t0 = time.monotonic()
    assert procs.wait_for_port(port, 10.0, stop=stop) is False
    assert time.monotonic() - t0 < 1.0
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    assert procs.wait_for_port(port, 10.0, proc=dead) is False


def _up_with_settings(tmp_path, toml: str):
    """``usv up`` with a settings file holding ``toml``, run until it exits by itself."""
    import subprocess
    import sys

    f = tmp_path / "settings.toml"
    f.write_text(toml)
    return subprocess.run([sys.executable, "-m", "usv", "up", "--port", str(procs.free_port()),
                           "--quiet", "--settings", str(f), "--log-dir", str(tmp_path)],
                          capture_output=True, text=True, timeout=90, env=procs.child_env(None))


def test_usv_up_exits_nonzero_when_a_service_dies(tmp_path) -> None:
    out = _up_with_settings(tmp_path, '[fusion]\nno_such_setting = 1\n')
    assert out.returncode == 1, out
    assert "exited: " in out.stdout and "fusion" in out.stdout
    assert "no setting 'no_such_setting'" in out.stdout  # the service's own error, shown


def test_usv_up_shows_which_setting_a_service_refused(tmp_path) -> None:
    (tmp_path / "planner.log").write_text("an earlier run's last words\n")  # appended to
    out = _up_with_settings(tmp_path, '[planner]\na_pct = 150\n')
    assert out.returncode == 1, out
    assert "planner: usv planner: error: a_pct must be in (0, 100], got 150.0" in out.stdout
    assert "earlier run" not in out.stdout


def test_a_service_without_a_router_says_so_in_one_line() -> None:
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "services.fusion", "--connect",
                          procs.loopback_endpoint(procs.free_port())],
                         capture_output=True, text=True, timeout=60, env=procs.child_env(None))
    assert out.returncode == 1
    assert "fusion: cannot open a Zenoh session" in out.stderr
    assert "Traceback" not in out.stderr


def test_usv_up_killed_takes_its_vessel_with_it(tmp_path) -> None:
    import subprocess
    import sys

    port = procs.free_port()
    up = subprocess.Popen([sys.executable, "-m", "usv", "up", "--port", str(port), "--quiet",
                           "--log-dir", str(tmp_path)], start_new_session=True,
                          env=procs.child_env(None), stdout=subprocess.DEVNULL,
                          stderr=subprocess.STDOUT)
    pids: list[int] = []
    try:
        procs.wait_for_port(port, 30)
        session = open_session(ZenohSettings(connect=[procs.loopback_endpoint(port)]))
        try:
            bus = Bus(session)
            assert wait_until(lambda: set(bus.alive_services()) >= set(procs.SERVICE_MODULES),
                              60)
        finally:
            session.close()
        pids = [int(line.split()[0]) for line in subprocess.run(
            ["ps", "-o", "pid=,ppid=", "-A"], capture_output=True, text=True).stdout.splitlines()
            if int(line.split()[1]) == up.pid]
        assert len(pids) == 5
        up.kill()  # no chance to stop its children itself
        up.wait(timeout=10)
        assert wait_until(lambda: not any(procs.group_alive(p) for p in pids), 10), [
            p for p in pids if procs.group_alive(p)]
    finally:
        procs.stop(up)
        for p in pids:
            if procs.group_alive(p):
                os.killpg(p, signal.SIGKILL)


def test_usv_up_refuses_a_vessel_table_typo(tmp_path) -> None:
    out = _up_with_settings(tmp_path, '[vessel]\nchrat = "default"\n')
    assert out.returncode == 2, out
    assert "[vessel] has 'chrat', which no service has" in out.stderr
    assert not (tmp_path / "router.log").exists()


def test_a_router_spawned_by_a_killed_process_stops(tmp_path) -> None:
    """A test run or benchmark killed mid-way (SIGKILL: no teardown) does not leave its router
    running: procs.spawn tells each child its spawner's pid, and the child stops once that is
    gone."""
    import subprocess
    import sys

    port = procs.free_port()
    script = ("import sys, time\nfrom usv import procs\n"
              f"p = procs.spawn_router({port})\nprint(p.pid, flush=True)\ntime.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], cwd=procs.ROOT,
                              env=procs.child_env(None), stdout=subprocess.PIPE, text=True)
    try:
        router_pid = int(parent.stdout.readline())
        procs.wait_for_port(port, 30)
        parent.kill()
        parent.wait(10)
        assert procs.group_alive(router_pid)  # orphaned, for now
        assert wait_until(lambda: not procs.group_alive(router_pid), 10)
    finally:
        procs.stop(parent)
