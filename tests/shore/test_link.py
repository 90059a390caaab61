"""The shore endpoint against a real router process: who gets in, what they may do, and that
the vessel's own endpoint keeps full rights."""

from __future__ import annotations

import json
import time

import pytest
import zenoh

from schemas.registry import (
    ALIVE,
    ALL_KEYS,
    CR,
    FUSED,
    GPS,
    HEALTH,
    PATH,
    PUBLISHED,
    TRUTH,
    load_schema,
)
from tests.conftest import wait_until
from usv import procs
from usv.bus import Bus
from usv.codec import decode, encode
from usv.session import ZenohSettings, open_session
from usv.shore import connect, pki
from usv.shore import status as status_tool

from .conftest import ShoreRouter, start_shore_router

ADMIN_SPACE = "@/**"  # Zenoh's own admin space (router config, links), not a key of the system


def example(schema: str) -> dict:
    return dict(load_schema(schema)["examples"][0])


def refused(s: connect.ShoreSettings) -> bool:
    try:
        connect.open_session(s).close()
    except ConnectionError:
        return True
    return False


def test_authorised_client_connects(shore_router: ShoreRouter) -> None:
    connect.open_session(shore_router.shore_settings()).close()
    # the same credentials given as flags instead of the file
    connect.open_session(connect.ShoreSettings(
        connect=shore_router.shore, ca=str(shore_router.keydir / "ca.pem"),
        user=shore_router.user, password=shore_router.password)).close()


def test_without_credentials_refused(shore_router: ShoreRouter) -> None:
    assert refused(connect.ShoreSettings(connect=shore_router.shore,
                                         ca=str(shore_router.keydir / "ca.pem")))


def test_wrong_password_refused(shore_router: ShoreRouter) -> None:
    assert refused(shore_router.shore_settings(password="not-" + shore_router.password))
    assert refused(shore_router.shore_settings(user="intruder"))


def test_plain_tcp_to_shore_endpoint_refused(shore_router: ShoreRouter) -> None:
    assert refused(shore_router.shore_settings(
        connect=f"tcp/127.0.0.1:{shore_router.shore_port}"))


def test_untrusted_server_certificate_refused(shore_router: ShoreRouter, tmp_path) -> None:
    other_ca = tmp_path / "other-ca.pem"
    other_ca.write_bytes(pki.make_ca("someone else").cert_pem)
    assert refused(shore_router.shore_settings(ca=str(other_ca)))


def test_internal_endpoint_needs_no_credentials(shore_router: ShoreRouter, vessel) -> None:
    """The vessel's services connect as before; publish, subscribe, query all work there."""
    other = open_session(ZenohSettings(connect=[shore_router.internal]))
    try:
        got: list[bytes] = []
        other.declare_subscriber(GPS.key, lambda s: got.append(s.payload.to_bytes()))
        q = other.declare_queryable(PATH.key, lambda q: q.reply(PATH.key, b"ok"))
        time.sleep(0.3)
        vessel.put(GPS.key, b"fix")
        assert wait_until(lambda: got == [b"fix"], 5)
        replies = [r.ok.payload.to_bytes() for r in vessel.get(PATH.key, timeout=3) if r.ok]
        assert replies == [b"ok"]
        q.undeclare()
    finally:
        other.close()


def test_shore_subscribes_and_queries(shore_router: ShoreRouter, vessel) -> None:
    """Vessel data reaches a shore subscriber; a shore query reaches a vessel queryable and
    its reply comes back; liveliness of vessel services is visible."""
    vbus = Bus(vessel)
    pub = vbus.publisher(FUSED)
    asked: list[dict] = []

    def answer(q) -> None:
        asked.append(decode("plan_request", q.payload.to_bytes()))
        q.reply(q.key_expr, encode("plan_path", example("plan_path")))

    vbus.declare_queryable(PATH, answer)
    vbus.liveliness_token("fusion")
    shore = connect.open_session(shore_router.shore_settings())
    try:
        sbus = Bus(shore)
        got: list[dict] = []
        sbus.subscribe(FUSED, lambda _t, m: got.append(m))
        time.sleep(0.5)
        pub.put(example("nav_fused"))
        assert wait_until(lambda: len(got) == 1, 5)
        req = example("plan_request")
        replies = [decode("plan_path", r.ok.payload.to_bytes())
                   for r in shore.get(PATH.key, payload=encode("plan_request", req), timeout=5)
                   if r.ok]
        assert [r["plan_id"] for r in replies] == [1]
        assert asked == [req]
        assert sbus.alive_services() == ["fusion"]
    finally:
        shore.close()
        vbus.close()


# Every published key of the registry (sensors, sim truth, nav, plan, monitor, health).
WRITE_KEYS = [t.key_for(service="fusion") for t in PUBLISHED]


def _session_in_mode(s: connect.ShoreSettings, mode: str):
    conf = connect.zenoh_config(s)
    conf.insert_json5("mode", json.dumps(mode))
    # a peer or router listens by default, on every address (a router on 7447): loopback only
    conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    return zenoh.open(conf)


@pytest.mark.parametrize("mode", ["client", "peer", "router"])
def test_shore_puts_never_reach_the_vessel(shore_router: ShoreRouter, vessel, mode) -> None:
    """A put (or delete) from shore is dropped at the gateway, whatever Zenoh mode the shore
    side claims; the same put from inside arrives (the control that shows the subscriber would
    have seen it)."""
    got: dict[str, list[bytes]] = {k: [] for k in WRITE_KEYS}
    for k in WRITE_KEYS:
        vessel.declare_subscriber(k, lambda s, k=k: got[k].append(s.payload.to_bytes()))
    shore = _session_in_mode(shore_router.shore_settings(), mode)
    inside = open_session(ZenohSettings(connect=[shore_router.internal]))
    heard: list[bytes] = []  # proof that this shore session is connected through the gateway
    shore.declare_subscriber(CR.key, lambda s: heard.append(s.payload.to_bytes()))
    try:
        time.sleep(0.5)
        for k in WRITE_KEYS:
            for _ in range(3):
                shore.put(k, b"from shore")
                shore.delete(k)
        time.sleep(0.3)
        for k in WRITE_KEYS:
            inside.put(k, b"from inside")
        assert wait_until(lambda: all(b"from inside" in v for v in got.values()), 5), got
        time.sleep(0.3)
        assert got == {k: [b"from inside"] for k in WRITE_KEYS}
        assert b"from inside" in heard
    finally:
        inside.close()
        shore.close()


def test_shore_cannot_answer_queries_or_fake_liveliness(shore_router: ShoreRouter,
                                                        vessel) -> None:
    """A shore queryable on usv/plan/path would let shore feed paths to the vessel, a shore
    liveliness token would fake a running service: both refused."""
    shore = connect.open_session(shore_router.shore_settings())
    try:
        shore.declare_queryable(PATH.key, lambda q: q.reply(PATH.key, b"forged path"))
        shore.liveliness().declare_token(ALIVE.format(service="fusion"))
        # the control: declared last on the same link, so once it hears the vessel the router
        # has taken the declarations above too (a slow link cannot pass the test by luck)
        heard: list[bytes] = []
        shore.declare_subscriber(CR.key, lambda s: heard.append(s.payload.to_bytes()))
        assert wait_until(lambda: vessel.put(CR.key, b"cr") or bool(heard), 5, 0.1)
        assert [r.ok.payload.to_bytes() for r in vessel.get(PATH.key, timeout=1.5) if r.ok] == []
        assert Bus(vessel).alive_services() == []
    finally:
        shore.close()


def test_shore_cannot_read_sensors_or_admin_space(shore_router: ShoreRouter, vessel) -> None:
    shore = connect.open_session(shore_router.shore_settings())
    try:
        got: list[bytes] = []
        shore.declare_subscriber(GPS.key, lambda s: got.append(s.payload.to_bytes()))
        shore.declare_subscriber(ALL_KEYS, lambda s: got.append(s.payload.to_bytes()))
        heard: list[bytes] = []  # the control: a key shore may read, put after the others
        shore.declare_subscriber(CR.key, lambda s: heard.append(s.payload.to_bytes()))
        assert wait_until(lambda: vessel.put(CR.key, b"cr") or bool(heard), 5, 0.1)
        got.clear()  # the control's copies through the ** subscriber
        vessel.put(GPS.key, b"fix")
        vessel.put(TRUTH.key, b"truth")
        n = len(heard)
        vessel.put(CR.key, b"cr")  # once heard, the two before it would have been too
        assert wait_until(lambda: len(heard) > n, 5)
        # the router's admin space (its config, links, peers) is not readable from shore
        admin = [str(r.ok.key_expr) for r in shore.get(ADMIN_SPACE, timeout=1.5) if r.ok]
        own = str(shore.info.zid())
        assert [k for k in admin if not k.startswith(f"@/{own}/")] == []
        assert set(got) <= {b"cr"}, got  # the control alone: no fix, no truth
    finally:
        shore.close()


def test_namespaced_vessel(tmp_path) -> None:
    """Keys generated for namespace boat1 cover boat1/usv/...: readable, not writable."""
    r, proc = start_shore_router(tmp_path, namespaces=["boat1"])
    try:
        vessel = open_session(ZenohSettings(connect=[r.internal]))
        shore = connect.open_session(r.shore_settings())
        ns = Bus(vessel, "boat1")  # its key() is the namespacing every service uses
        try:
            got_shore: list[bytes] = []
            got_vessel: list[bytes] = []
            shore.declare_subscriber(ns.key(FUSED),
                                     lambda s: got_shore.append(s.payload.to_bytes()))
            vessel.declare_subscriber(ns.key(GPS),
                                      lambda s: got_vessel.append(s.payload.to_bytes()))
            time.sleep(0.5)
            shore.put(ns.key(GPS), b"forged")
            vessel.put(ns.key(FUSED), b"pos")
            vessel.put(ns.key(GPS), b"real")
            assert wait_until(lambda: got_shore == [b"pos"] and got_vessel == [b"real"], 5)
            time.sleep(0.3)
            assert got_vessel == [b"real"]
        finally:
            shore.close()
            vessel.close()
    finally:
        procs.stop(proc)


def _health(endpoint: str):
    s = open_session(ZenohSettings(connect=[endpoint]))
    bus = Bus(s)
    seen: dict[str, dict] = {}
    bus.subscribe(HEALTH, lambda _t, m: seen.__setitem__(m["service"], m))
    return s, seen


def test_shore_gps_never_reaches_fusion(shore_router: ShoreRouter, tmp_path) -> None:
    """The real fusion process, on the internal endpoint, counts the fixes it receives (one
    group subscriber on usv/sensors/**): the fixes a shore client puts never arrive, the same
    put from inside does."""
    fusion = procs.spawn_service("fusion", shore_router.internal, log=tmp_path / "fusion.log")
    session, seen = _health(shore_router.internal)
    shore = connect.open_session(shore_router.shore_settings())
    shore_seen: dict[str, dict] = {}
    Bus(shore).subscribe(HEALTH, lambda _t, m: shore_seen.__setitem__(m["service"], m))

    def fixes() -> int:
        return seen["fusion"]["received"].get("gps_fix", 0)

    try:
        # fusion's heartbeat reaches the shore client: its session is routed to the vessel
        assert wait_until(lambda: "fusion" in seen and "fusion" in shore_seen, 20), (
            (tmp_path / "fusion.log").read_text())
        fix = encode("gps_fix", {**example("gps_fix"), "stamp_ns": 10**9})
        for _ in range(5):
            shore.put(GPS.key, fix)
            time.sleep(0.05)
        time.sleep(1.5)  # at least one heartbeat after the shore fixes
        assert fixes() == 0
        assert sum(seen["fusion"]["rejected"].values()) == 0
        session.put(GPS.key, fix)  # the control: the same put from inside the vessel
        assert wait_until(lambda: fixes() >= 1, 4), seen["fusion"]
        time.sleep(1.2)  # one more heartbeat: still that one fix, no shore fix came late
        assert fixes() == 1, seen["fusion"]
    finally:
        shore.close()
        session.close()
        procs.stop(fusion)


def test_strict_acl_hides_health_and_liveliness(tmp_path, capsys) -> None:
    """Keys made with ``--strict-acl`` give the issue's list only: navigation data still
    reaches shore (the control), health and liveliness do not, so ``usv status`` sees nothing."""
    r, proc = start_shore_router(tmp_path, strict_acl=True)
    try:
        vessel = open_session(ZenohSettings(connect=[r.internal]))
        shore = connect.open_session(r.shore_settings())
        vbus, sbus = Bus(vessel), Bus(shore)
        try:
            vbus.liveliness_token("fusion")
            got: dict[str, list[dict]] = {"health": [], "fused": []}
            sbus.subscribe(HEALTH, lambda _t, m: got["health"].append(m))
            sbus.subscribe(FUSED, lambda _t, m: got["fused"].append(m))
            time.sleep(0.5)
            vbus.publisher(HEALTH, service="fusion").put(example("service_health"))
            vbus.publisher(FUSED).put(example("nav_fused"))
            assert wait_until(lambda: len(got["fused"]) == 1, 5)
            time.sleep(0.3)
            assert got["health"] == []
            # (a set: a session querying its own token gets it twice, locally and via the router)
            assert set(vbus.alive_services()) == {"fusion"} and sbus.alive_services() == []
            assert status_tool.main(["--wait", "0.5", "--zenoh-config", str(r.client_file)]) == 1
            assert capsys.readouterr().out.startswith("no service is alive and no health")
        finally:
            sbus.close()
            vbus.close()
            shore.close()
            vessel.close()
    finally:
        procs.stop(proc)


def test_router_with_shore_endpoint_stops_within_2s(tmp_path) -> None:
    r, proc = start_shore_router(tmp_path)
    shore = connect.open_session(r.shore_settings())
    try:
        assert procs.stop(proc) < 2.0, r.log.read_text()
        assert proc.returncode == 0
    finally:
        shore.close()


def test_router_refuses_a_shore_config_without_tls_or_acl(tmp_path) -> None:
    from .conftest import make_keys

    make_keys(tmp_path / "k", procs.free_port())
    raw = (tmp_path / "k" / "router-shore.json5").read_text()
    body = json.loads(raw[raw.index("{"):])
    body["listen"]["endpoints"] = [f"tcp/127.0.0.1:{procs.free_port()}"]
    bad = tmp_path / "bad.json5"
    bad.write_text(json.dumps(body))
    port = procs.free_port()
    proc = procs.spawn_router(port, extra=["--shore-config", str(bad)], log=tmp_path / "r.log")
    try:
        assert proc.wait(timeout=20) == 2
        assert "must be TLS only" in (tmp_path / "r.log").read_text()
    finally:
        procs.stop(proc)


def test_router_refuses_an_expired_server_certificate(tmp_path) -> None:
    """It listened with it, logged only "listening", and every shore client was refused."""
    import datetime as dt

    from .conftest import make_keys

    keydir = tmp_path / "k"
    make_keys(keydir, procs.free_port())
    ca = pki.KeyPair((keydir / "ca.key").read_bytes(), (keydir / "ca.pem").read_bytes())
    old = pki.make_server(ca, ["localhost", "127.0.0.1"],
                          now=dt.datetime.now(dt.UTC) - dt.timedelta(days=900))
    pki.write_secret(keydir / "server.pem", old.cert_pem)
    pki.write_secret(keydir / "server.key", old.key_pem)
    log = tmp_path / "r.log"
    proc = procs.spawn_router(procs.free_port(),
                              extra=["--shore-config", str(keydir / "router-shore.json5")],
                              log=log)
    try:
        assert proc.wait(timeout=20) == 2, log.read_text()
        assert f"server certificate {keydir / 'server.pem'}: expired on" in log.read_text()
    finally:
        procs.stop(proc)


def test_user_missing_from_the_acl_gets_nothing(tmp_path) -> None:
    """A password in the dictionary authenticates, but only the ACL's users get any rights."""
    r, proc = start_shore_router(tmp_path, unlisted={"eve": "evepassword"})
    try:
        vessel = open_session(ZenohSettings(connect=[r.internal]))
        eve = connect.open_session(r.shore_settings(user="eve", password="evepassword"))
        try:
            vbus = Bus(vessel)
            vbus.declare_queryable(PATH, lambda q: q.reply(q.key_expr, b"path"))
            got: list[bytes] = []
            eve.declare_subscriber(FUSED.key, lambda s: got.append(s.payload.to_bytes()))
            vessel.declare_subscriber(GPS.key, lambda s: got.append(s.payload.to_bytes()))
            time.sleep(0.5)
            eve.put(GPS.key, b"forged")
            vessel.put(FUSED.key, b"pos")
            replies = [r.ok for r in eve.get(PATH.key, timeout=1.5) if r.ok]
            time.sleep(0.3)
            assert got == [] and replies == []
            vbus.close()
        finally:
            eve.close()
            vessel.close()
    finally:
        procs.stop(proc)
