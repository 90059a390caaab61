"""A session's configuration from a Zenoh config file, the environment and flags."""

from __future__ import annotations

import argparse
import json

from usv.session import ZenohSettings, add_zenoh_args, zenoh_config, zenoh_settings_from_args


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
