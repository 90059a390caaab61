"""Keys and Zenoh configs of the shore link: certificates chain to the CA, secrets are private
and never overwritten by accident, and every generated config is accepted by Zenoh itself."""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import logging
import os
import stat

import pytest
import zenoh
from cryptography import x509

from schemas.registry import ALERTS, ALIVE, FUSED, HEALTH, PATH, family
from usv.shore import connect, gateway, keys, pki, zconfig


def test_server_certificate_chains_to_ca_with_names() -> None:
    ca = pki.make_ca()
    srv = pki.make_server(ca, ["usv1.example.org", "10.0.0.5"])
    ca_cert = x509.load_pem_x509_certificate(ca.cert_pem)
    cert = x509.load_pem_x509_certificate(srv.cert_pem)
    cert.verify_directly_issued_by(ca_cert)  # raises if not signed by this CA
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["usv1.example.org"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("10.0.0.5")]
    cn = cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value
    assert cn == "usv1.example.org"
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    with pytest.raises(ValueError):
        pki.make_server(ca, [])


def test_other_ca_does_not_verify() -> None:
    srv = pki.make_server(pki.make_ca(), ["localhost"])
    other = x509.load_pem_x509_certificate(pki.make_ca().cert_pem)
    with pytest.raises(Exception):  # noqa: B017 - cryptography raises InvalidSignature
        x509.load_pem_x509_certificate(srv.cert_pem).verify_directly_issued_by(other)


def test_passwords_random_and_dictionary_format() -> None:
    a, b = pki.new_password(), pki.new_password()
    assert a != b and len(a) >= 32 and ":" not in a
    assert pki.dictionary_text({"alice": "x1", "bob": "y2"}) == "alice:x1\nbob:y2\n"
    with pytest.raises(ValueError):
        pki.dictionary_text({"a:b": "x"})


def _gen(tmp_path, **kw):
    args = dict(hosts=["localhost"], users=["alice", "bob"], listen="tls/127.0.0.1:7448",
                connect="tls/localhost:7448", namespaces=[""], router_dir="/keys",
                client_dir=str(tmp_path / "k"))
    args.update(kw)
    return keys.generate(tmp_path / "k", **args)


def test_generate_writes_private_files_and_refuses_overwrite(tmp_path) -> None:
    files = _gen(tmp_path)
    d = tmp_path / "k"
    assert {f.name for f in files} >= {"ca.pem", "ca.key", "server.pem", "server.key",
                                       "shore-users.txt", "router-shore.json5",
                                       "shore-alice.json5", "shore-bob.json5", ".gitignore"}
    for f in files:
        if f.name != ".gitignore":
            assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    assert (d / ".gitignore").read_text().splitlines()[-1] == "*"
    users = dict(ln.split(":", 1) for ln in (d / "shore-users.txt").read_text().splitlines())
    assert set(users) == {"alice", "bob"}
    client = zenoh.Config.from_file(str(d / "shore-alice.json5"))
    assert json.loads(client.get_json("transport/auth/usrpwd/password")) == users["alice"]
    router = zenoh.Config.from_file(str(d / "router-shore.json5"))
    assert json.loads(router.get_json("transport/link/tls/listen_certificate")) == \
        "/keys/server.pem"
    before = (d / "ca.key").read_bytes()
    with pytest.raises(FileExistsError):
        _gen(tmp_path)
    assert (d / "ca.key").read_bytes() == before
    _gen(tmp_path, force=True)
    assert (d / "ca.key").read_bytes() != before


def test_a_secret_never_goes_into_an_existing_file(tmp_path) -> None:
    """With --force, the key went into the existing file while it was still 0644 (chmod came
    after the write); a symlink at the path was written through."""
    old = tmp_path / "server.key"
    old.write_text("old")
    old.chmod(0o644)
    seen = tmp_path / "other-name"  # a second name of the old file: what a reader held open
    os.link(old, seen)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.write_text("not a key")
    (tmp_path / "ca.key").symlink_to(elsewhere)
    for name in ("server.key", "ca.key"):
        pki.write_secret(tmp_path / name, b"SECRET")
        f = tmp_path / name
        assert f.read_bytes() == b"SECRET" and not f.is_symlink()
        assert stat.S_IMODE(f.stat().st_mode) == 0o600
    assert seen.read_text() == "old" and elsewhere.read_text() == "not a key"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ca.key", "elsewhere", "other-name", "server.key"]  # no temporary file left


def test_cli_writes_keys(tmp_path, capsys) -> None:
    assert keys.main([str(tmp_path / "k"), "--user", "ops"]) == 0
    assert "shore-ops.json5" in capsys.readouterr().out
    conf = zenoh.Config.from_file(str(tmp_path / "k" / "shore-ops.json5"))
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/localhost:7448"]
    assert keys.main([str(tmp_path / "k")]) == 2  # exists: refused


@pytest.mark.parametrize("bad", [
    ["--connect", "tcp/localhost:7448"], ["--user", "a:b"], ["--user", "a/b"],
    ["--listen", "tcp/0.0.0.0:7448"],
    ["--host", "usv1.example.org", "--connect", "tls/other.example.org:7448"]])
def test_cli_checks_everything_before_writing(tmp_path, bad, capsys) -> None:
    """A bad argument left ca.key, server.key... behind, and the next run then failed with
    "ca.pem exists"; a --connect host missing from the certificate was accepted (exit 0)
    though no client could then pass the name check."""
    d = tmp_path / "k"
    assert keys.main([str(d), *bad]) == 2
    assert "usv shore-keys:" in capsys.readouterr().err
    assert not d.exists() or not any(d.iterdir())
    assert keys.main([str(d)]) == 0  # the same run without the mistake


def test_connect_host_is_one_of_the_certificate_names(tmp_path) -> None:
    for hosts, endpoint in ((["usv1.example.org"], "tls/USV1.example.org:7448"),
                            (["::1"], "tls/[::1]:7448"), (["10.0.0.5"], "tls/10.0.0.5:7448")):
        _gen(tmp_path, hosts=hosts, connect=endpoint, force=True)


def test_namespaced_keys() -> None:
    nav = family(FUSED.key)
    assert zconfig.namespaced([nav], [""]) == [nav]
    assert zconfig.namespaced([nav], ["boat1", "/boat2/"]) == [f"boat1/{nav}", f"boat2/{nav}"]
    assert zconfig.namespaced([nav], ["*"]) == [f"**/{nav}"]


def test_acl_grants_only_reads() -> None:
    acl = zconfig.access_control(["alice"])
    assert acl["default_permission"] == "deny"
    shore_ids = next(p for p in acl["policies"] if p["id"] == "shore")["rules"]
    rules = {r["id"]: r for r in acl["rules"]}
    for rid in shore_ids:
        r = rules[rid]
        if r["permission"] == "allow" and "ingress" in r["flows"]:
            assert set(r["messages"]) <= {"declare_subscriber", "query", "liveliness_query",
                                          "declare_liveliness_subscriber"}, r
    deny = rules["shore-no-writes"]
    assert deny["key_exprs"] == ["**"] and "put" in deny["messages"]
    assert rules["shore-query"]["key_exprs"] == [family(PATH.key)]
    # the issue's list, plus health (for usv status): never sensors or sim truth
    assert rules["shore-subscribe"]["key_exprs"] == [family(t.key)
                                                     for t in (FUSED, PATH, ALERTS, HEALTH)]
    assert rules["shore-alive"]["key_exprs"] == [family(ALIVE)]
    subject = next(s for s in acl["subjects"] if s["id"] == zconfig.SHORE_SUBJECT)
    assert subject == {"id": zconfig.SHORE_SUBJECT, "link_protocols": ["tls"],
                       "usernames": ["alice"]}
    with pytest.raises(ValueError):
        zconfig.access_control([])


def _subscribable(acl: dict) -> set[str]:
    """Every key a shore user may subscribe to or hear liveliness on, under ``acl``."""
    rules = {r["id"]: r for r in acl["rules"]}
    shore = next(p for p in acl["policies"] if p["id"] == "shore")["rules"]
    return {k for rid in shore for k in rules[rid]["key_exprs"]
            if rules[rid]["permission"] == "allow" and
            {"declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"}
            & set(rules[rid]["messages"])}


def test_strict_acl_is_the_issue_list(tmp_path) -> None:
    """``--strict-acl``: subscribe nav, plan, monitor; query plan; nothing else, writes denied."""
    strict = zconfig.access_control(["alice"], ["", "boat1"], strict=True)
    nav, plan, mon = (family(t.key) for t in (FUSED, PATH, ALERTS))
    assert _subscribable(strict) == {nav, plan, mon, f"boat1/{nav}", f"boat1/{plan}",
                                     f"boat1/{mon}"}
    rules = {r["id"]: r for r in strict["rules"]}
    assert rules["shore-query"]["key_exprs"] == [plan, f"boat1/{plan}"]
    assert "put" in rules["shore-no-writes"]["messages"]
    assert _subscribable(zconfig.access_control(["alice"])) == {nav, plan, mon,
                                                                 family(HEALTH.key),
                                                                 family(ALIVE)}
    assert keys.main([str(tmp_path / "k"), "--strict-acl"]) == 0
    conf = zenoh.Config.from_file(str(tmp_path / "k" / "router-shore.json5"))
    assert _subscribable(json.loads(conf.get_json("access_control"))) == {nav, plan, mon}


def test_generated_configs_are_valid_zenoh_configs() -> None:
    gw = zconfig.gateway_config(listen=["tls/0.0.0.0:7448"], cert="/k/s.pem", key="/k/s.key",
                                dictionary="/k/u.txt", users=["a"], namespaces=["", "b1"])
    conf = zenoh.Config.from_json5(json.dumps(gw))  # Zenoh rejects unknown keys and values
    assert json.loads(conf.get_json("access_control/enabled")) is True
    cc = zconfig.client_config(endpoint="tls/h:7448", ca="/k/ca.pem", user="a", password="p")
    zenoh.Config.from_json5(json.dumps(cc))
    with pytest.raises(ValueError):
        zconfig.gateway_config(listen=["tcp/0.0.0.0:7448"], cert="c", key="k", dictionary="d",
                               users=["a"])
    with pytest.raises(ValueError):
        zconfig.client_config(endpoint="tcp/h:7448", ca="c", user="a", password="p")


def test_gateway_config_completes_and_checks_file(tmp_path) -> None:
    _gen(tmp_path, router_dir=str(tmp_path / "k"))  # the gateway reads its certificate
    f = str(tmp_path / "k" / "router-shore.json5")
    conf = gateway.gateway_config(f, "abcdef0123456789", ["tcp/127.0.0.1:7447"])
    subjects = json.loads(conf.get_json("access_control/subjects"))
    vessel = next(s for s in subjects if s["id"] == zconfig.VESSEL_SUBJECT)
    assert vessel["zids"] == ["abcdef0123456789"] and vessel["link_protocols"] == ["tcp"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    raw = (tmp_path / "k" / "router-shore.json5").read_text()
    body = json.loads(raw[raw.index("{"):])
    for broken in ({**body, "listen": {"endpoints": ["tcp/0.0.0.0:7448"]}},
                   {**body, "access_control": {**body["access_control"], "enabled": False}},
                   {**body, "transport": {"link": body["transport"]["link"]}}):
        bad = tmp_path / "bad.json5"
        bad.write_text(json.dumps(broken))
        with pytest.raises(ValueError):
            gateway.gateway_config(str(bad), "abcdef0123456789", ["tcp/127.0.0.1:7447"])


def _server_cert(age_days: float) -> bytes:
    """A server certificate issued ``age_days`` ago (negative: in the future)."""
    now = dt.datetime.now(dt.UTC) - dt.timedelta(days=age_days)
    return pki.make_server(pki.make_ca(now=now), ["localhost"], now=now).cert_pem


def test_server_certificate_validity() -> None:
    assert pki.validity_problem(_server_cert(0)) is None
    soon = pki.validity_problem(_server_cert(pki.SERVER_DAYS - 10))
    assert soon is not None and soon.endswith("in 9 days")
    with pytest.raises(ValueError, match="expired on"):
        pki.validity_problem(_server_cert(pki.SERVER_DAYS + 1))
    with pytest.raises(ValueError, match="not valid before"):
        pki.validity_problem(_server_cert(-1))
    with pytest.raises(ValueError, match="not a PEM certificate"):
        pki.validity_problem(b"junk")


def test_gateway_refuses_an_expired_certificate_and_warns_of_one_expiring(tmp_path,
                                                                          caplog) -> None:
    _gen(tmp_path, router_dir=str(tmp_path / "k"))
    f = str(tmp_path / "k" / "router-shore.json5")
    pem = tmp_path / "k" / "server.pem"
    pem.write_bytes(_server_cert(pki.SERVER_DAYS - 10))
    with caplog.at_level(logging.WARNING, "usv.shore.gateway"):
        gateway.gateway_config(f, "abcdef0123456789", ["tcp/127.0.0.1:7447"])
    assert f"server certificate {pem} expires on" in caplog.text
    for cert, why in ((_server_cert(pki.SERVER_DAYS + 1), "expired on"),
                      (_server_cert(-1), "not valid before"), (None, "No such file")):
        if cert is None:
            pem.unlink()
        else:
            pem.write_bytes(cert)
        with pytest.raises(ValueError, match=why):
            gateway.gateway_config(f, "abcdef0123456789", ["tcp/127.0.0.1:7447"])


def test_local_endpoints() -> None:
    assert gateway.local_endpoints(["tcp/0.0.0.0:7447", "tcp/[::]:7449", "tcp/10.0.0.2:7450",
                                    "udp/0.0.0.0:7451"]) == [
        "tcp/127.0.0.1:7447", "tcp/127.0.0.1:7449", "tcp/10.0.0.2:7450"]


def test_connection_settings_precedence(tmp_path) -> None:
    import argparse

    p = argparse.ArgumentParser()
    connect.add_args(p)
    pw = tmp_path / "pw"
    pw.write_text("s3cret\n")
    env = {"USV_SHORE_CONNECT": "tls/env:1", "USV_SHORE_USER": "envuser",
           "USV_SHORE_PASSWORD": "envpw", "USV_NAMESPACE": "/boat/"}
    s = connect.from_args(p.parse_args([]), env)
    assert (s.connect, s.user, s.password, s.namespace) == ("tls/env:1", "envuser", "envpw",
                                                             "boat")
    s = connect.from_args(p.parse_args(["-e", "tls/flag:2", "--user", "u", "--password-file",
                                        str(pw)]), env)
    assert (s.connect, s.user, s.password) == ("tls/flag:2", "u", "s3cret")
    d = connect.config_dict(s)
    assert d["connect/endpoints"] == ["tls/flag:2"]
    assert d["transport/auth/usrpwd/password"] == "s3cret"
    assert connect.config_dict(connect.ShoreSettings())["connect/endpoints"] == [
        "tcp/127.0.0.1:7447"]
    with pytest.raises(ValueError):
        connect.config_dict(connect.ShoreSettings(user="u"))
    # on top of a file, overriding the password alone is fine and the file's endpoint is kept
    d = connect.config_dict(connect.ShoreSettings(config_file="f.json5", password="p"))
    assert "connect/endpoints" not in d and d["transport/auth/usrpwd/password"] == "p"


@pytest.mark.parametrize("ep", ["tls/[::1]:7448", "tls/::1:7448", "tcp/fe80::1%eth0:7447"])
def test_shore_takes_the_ipv6_endpoints_zenoh_takes(ep: str) -> None:
    # the services' check (usv.session.endpoint_error) refused ::1:7448, which Zenoh connects to
    import argparse

    p = argparse.ArgumentParser()
    connect.add_args(p)
    assert connect.from_args(p.parse_args(["-e", ep]), {}).connect == ep
