"""A session's configuration from a Zenoh config file, the environment and flags."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys

import pytest

from usv import procs
from usv.session import (
    ZenohSettings,
    add_zenoh_args,
    endpoint_error,
    open_session,
    zenoh_config,
    zenoh_settings_from_args,
)


def _cfg(s: ZenohSettings) -> dict:
    conf = zenoh_config(s)
    return {k: json.loads(conf.get_json(k)) for k in ("mode", "connect/endpoints",
                                                       "listen/endpoints",
                                                       "scouting/multicast/enabled")}


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    return p.parse_args(argv)


def test_default_is_a_client_of_the_local_router_with_multicast_off() -> None:
    c = _cfg(ZenohSettings())  # (a client listens on nothing whatever listen/endpoints says)
    assert c["mode"] == "client" and c["connect/endpoints"] == ["tcp/127.0.0.1:7447"]
    assert c["scouting/multicast/enabled"] is False


def test_config_file_then_flags(tmp_path) -> None:
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:9001"] },'
                 ' scouting: { multicast: { enabled: true } } }')
    c = _cfg(zenoh_settings_from_args(_args("--zenoh-config", str(f)), env={}))
    # the file decides mode and endpoints; multicast scouting stays off whatever it says
    assert c["mode"] == "peer" and c["connect/endpoints"] == ["tcp/127.0.0.1:9001"]
    assert c["scouting/multicast/enabled"] is False
    c = _cfg(zenoh_settings_from_args(_args("--zenoh-config", str(f), "-e", "tcp/127.0.0.1:9002",
                                            "--mode", "client"), env={}))
    assert c["mode"] == "client" and c["connect/endpoints"] == ["tcp/127.0.0.1:9002"]


def test_zenoh_config_env_names_the_file(tmp_path) -> None:
    f = tmp_path / "z.json5"
    f.write_text('{ connect: { endpoints: ["tcp/127.0.0.1:9003"] } }')
    s = zenoh_settings_from_args(_args(), env={"ZENOH_CONFIG": str(f), "USV_NAMESPACE": "b1"})
    assert _cfg(s)["connect/endpoints"] == ["tcp/127.0.0.1:9003"] and s.namespace == "b1"


@pytest.mark.parametrize("ep", ["tcp/127.0.0.1:7447", "tcp/router:7447", "tcp/[::1]:7447",
                                "tls/usv1.example.org:7448", "udp/127.0.0.1:7447?rel=0",
                                "tcp/127.0.0.1:7447#iface=lo", "unixsock-stream//tmp/z.sock",
                                # IPv6 without brackets: Zenoh splits at the last colon (as
                                # Rust's ToSocketAddrs does) and connects
                                "tcp/::1:7447", "tls/fe80::1%eth0:7448", "udp/[ff02::1]:7447",
                                "tcp/127.0.0.1:7447?a=1?b=2", "tcp/127.0.0.1:7447#a=1;"])
def test_what_zenoh_takes_passes_the_check(ep: str) -> None:
    ZenohSettings(mode="peer", connect=[ep], listen=[ep]).check()
    ZenohSettings(listen=["tcp/127.0.0.1:0"]).check()  # listening: any free port


@pytest.mark.parametrize(("settings", "says"), [
    (ZenohSettings(mode="clinet"), "Zenoh mode 'clinet' (USV_ZENOH_MODE or --mode) is not one"),
    (ZenohSettings(connect=["127.0.0.1:7447"]), "no PROTOCOL/ before the address"),
    (ZenohSettings(connect=["tcp/"]), "no address after the protocol"),
    (ZenohSettings(connect=["TCP/127.0.0.1:7447"]), "protocol 'TCP' is not one of tcp, udp"),
    (ZenohSettings(connect=["serial//dev/ttyUSB0"]), "protocol 'serial'"),  # not in the wheel
    (ZenohSettings(connect=["tcp/127.0.0.1"]), "tcp takes HOST:PORT, got '127.0.0.1'"),
    (ZenohSettings(connect=["tcp/[::1]"]), "tcp takes HOST:PORT, got '[::1]'"),
    (ZenohSettings(connect=["tcp/127.0.0.1:7447/"]), "tcp takes HOST:PORT"),
    # Zenoh's config refuses an empty ?METADATA or #CONFIG: a service's exit 1, "cannot open"
    (ZenohSettings(connect=["tcp/127.0.0.1:7447#"]), "nothing after its '#'"),
    (ZenohSettings(connect=["tcp/127.0.0.1:7447?"]), "nothing after its '?'"),
    (ZenohSettings(listen=["tcp/127.0.0.1:0?#iface=lo"]), "nothing after its '?'"),
    (ZenohSettings(connect=["unixsock-stream//tmp/z.sock#"]), "nothing after its '#'"),
    (ZenohSettings(connect=["tcp/127.0.0.1:0"]), "port 0 is out of range"),
    (ZenohSettings(listen=["tcp/127.0.0.1:70000"]), "listen endpoint 'tcp/127.0.0.1:70000'"),
])
def test_a_mode_or_endpoint_zenoh_refuses_is_a_value_error(settings: ZenohSettings,
                                                           says: str) -> None:
    with pytest.raises(ValueError, match=re.escape(says)):
        settings.check()


def _service(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "usv", "sensors", *args], capture_output=True,
                          text=True, timeout=60, env=procs.child_env(env))


@pytest.mark.parametrize(("args", "env", "says"), [
    ([], {"USV_ZENOH_MODE": "clinet"}, "Zenoh mode 'clinet'"),
    (["--connect", "127.0.0.1:{port}"], {}, "connect endpoint '127.0.0.1:{port}' is not a Zenoh"),
    (["--connect", "tpc/127.0.0.1:{port}"], {}, "protocol 'tpc' is not one of"),
    (["-l", "tcp/127.0.0.1"], {}, "listen endpoint 'tcp/127.0.0.1' is not a Zenoh endpoint"),
    # a traceback at the first key, exit 1; a wildcard was taken: published into every vessel's
    ([], {"USV_NAMESPACE": "boat**x"}, "namespace 'boat**x' (USV_NAMESPACE or --namespace) is "
                                       "not a key prefix"),
    (["--namespace", "boat/*"], {}, "namespace 'boat/*' (USV_NAMESPACE or --namespace) is not a "
                                    "key prefix: a wildcard names no one vessel"),
])
def test_a_service_with_a_bad_mode_or_endpoint_exits_2_saying_so(args: list[str],
                                                                  env: dict[str, str],
                                                                  says: str) -> None:
    # Zenoh refused them at zenoh.open, as it does an absent router: exit 1, its error in Rust's
    # words ("unknown variant", "Unable to connect to any of")
    port = str(procs.free_port())  # nobody there: a valid endpoint would only retry
    args = [a.format(port=port) for a in args]
    if "--connect" not in args:
        args += ["--connect", procs.loopback_endpoint(int(port))]
    out = _service(*args, env=env)
    assert out.returncode == 2, out
    [line] = [ln for ln in out.stderr.splitlines() if "error:" in ln]
    assert line.startswith("usv sensors: error: ") and says.format(port=port) in line, line
    assert "Traceback" not in out.stderr


def test_an_ipv6_endpoint_without_brackets_connects_as_zenoh_reads_it() -> None:
    # tcp/::1:PORT is [::1]:PORT to Zenoh; the check refused it (exit 2) while Zenoh connects
    zenoh = pytest.importorskip("zenoh")
    port = procs.free_port()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/[::1]:{port}"]))
    try:
        listener = zenoh.open(conf)
    except zenoh.ZError:
        pytest.skip("no IPv6 loopback here")
    try:
        s = ZenohSettings(connect=[f"tcp/::1:{port}"])
        s.check()
        open_session(s).close()
    finally:
        listener.close()


@pytest.mark.parametrize("ep", ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447#iface=lo",
                                "tcp/127.0.0.1:7447?a=1", "tcp/127.0.0.1:7447#",
                                "tcp/127.0.0.1:7447?", "tcp/127.0.0.1:7447?#iface=lo"])
def test_the_check_and_zenohs_config_agree_on_metadata_and_config(ep: str) -> None:
    import zenoh

    try:
        zenoh_config(ZenohSettings(connect=[ep]))
        zenoh_takes = True
    except zenoh.ZError:
        zenoh_takes = False
    assert (endpoint_error(ep) is None) == zenoh_takes, endpoint_error(ep)
