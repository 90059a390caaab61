"""Real processes on a real router: messages flow, namespaces isolate, SIGTERM stops fast."""

from __future__ import annotations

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


def test_router_exits_within_2s(tmp_path) -> None:
    port = procs.free_port()
    p = procs.spawn_router(port, log=tmp_path / "r.log")
    procs.wait_for_port(port)
    assert procs.stop(p, grace=5.0) < 2.0 and p.returncode == 0


def test_group_subscription_keeps_order_across_keys(router) -> None:
    from schemas.registry import COMPASS, GPS, IMU, example
    from usv.codec import encode

    pub = open_session(ZenohSettings(connect=[router]))
    sub = open_session(ZenohSettings(connect=[router]))
    got: list[tuple[str, int]] = []
    Bus(sub).subscribe_group((GPS, IMU, COMPASS), lambda t, m: got.append((t.name, m["stamp_ns"])))
    time.sleep(0.5)
    sent = []
    pubs = {t.name: pub.declare_publisher(t.key) for t in (GPS, IMU, COMPASS)}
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
