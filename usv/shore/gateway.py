"""The shore gateway: a second Zenoh router, in the vessel router's process, that listens on the
TLS shore endpoint with user/password authentication and access control, and is linked to the
vessel router over the vessel's own plain-TCP endpoint. Loaded from a ``--shore-config`` file
(``usv shore-keys`` writes one); see ``usv.shore.zconfig`` for why it is a separate router.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path

import zenoh

from usv.shore import pki
from usv.shore.connect import check_tls_files
from usv.shore.zconfig import VESSEL_SUBJECT

log = logging.getLogger(__name__)


def local_endpoints(listen: Sequence[str]) -> list[str]:
    """Where a process on this machine reaches the vessel router: wildcard addresses replaced by
    loopback. Only TCP endpoints (the gateway's ACL trusts its TCP link to the vessel router)."""
    out = []
    for ep in listen:
        proto, _, addr = ep.partition("/")
        if proto != "tcp":
            continue
        host, _, port = addr.rpartition(":")
        if host in ("0.0.0.0", "[::]", ""):
            host = "127.0.0.1"
        out.append(f"tcp/{host}:{port}")
    return out


def gateway_config(config_file: str, vessel_zid: str, vessel_endpoints: Sequence[str]
                   ) -> zenoh.Config:
    """The file's configuration, checked and completed: router mode, scouting off, connected
    to the vessel router, whose zid (besides the TCP protocol) identifies the trusted link."""
    conf = zenoh.Config.from_file(config_file)
    listen = json.loads(conf.get_json("listen/endpoints") or "[]")
    if not listen or any(not e.startswith("tls/") for e in listen):
        raise ValueError(f"{config_file}: the shore endpoint must be TLS only, got {listen}")
    acl = json.loads(conf.get_json("access_control"))
    usrpwd = json.loads(conf.get_json("transport/auth/usrpwd"))
    if not acl.get("enabled") or acl.get("default_permission") != "deny":
        raise ValueError(f"{config_file}: access_control must be enabled, default deny")
    if not usrpwd.get("dictionary_file"):
        raise ValueError(f"{config_file}: transport/auth/usrpwd/dictionary_file is required")
    _check_certificate(json.loads(conf.get_json("transport/link/tls/listen_certificate")
                                  or "null"))
    # named (Zenoh's refusal at open said "Invalid TLS private key file" without the path)
    check_tls_files(conf, (("listen_private_key", "server private key"),))
    subjects = acl.get("subjects") or []
    vessel = [s for s in subjects if s.get("id") == VESSEL_SUBJECT]
    if len(vessel) != 1:
        raise ValueError(f"{config_file}: access_control needs one subject {VESSEL_SUBJECT!r}")
    vessel[0]["zids"] = [vessel_zid]
    conf.insert_json5("access_control/subjects", json.dumps(subjects))
    if not vessel_endpoints:
        raise ValueError("the vessel router has no TCP endpoint for the shore gateway")
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("connect/endpoints", json.dumps(list(vessel_endpoints)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def _check_certificate(path: str | None) -> None:
    """Refuse a server certificate out of its validity (the gateway listened with an expired
    one, and every shore client was refused with nothing but "listening" in the log); warn
    when it expires soon."""
    if not path:  # no file: Zenoh says what is missing
        return
    try:
        problem = pki.validity_problem(Path(path).read_bytes())
    except (OSError, ValueError) as exc:
        raise ValueError(f"server certificate {path}: {exc}") from None
    if problem:
        log.warning("server certificate %s %s: issue a new one with usv shore-keys", path,
                    problem)


def open_gateway(config_file: str, vessel: zenoh.Session, vessel_listen: Sequence[str]
                 ) -> zenoh.Session:
    eps = local_endpoints(vessel_listen)
    conf = gateway_config(config_file, str(vessel.info.zid()), eps)
    session = zenoh.open(conf)
    log.info("shore gateway listening on %s, linked to %s",
             ", ".join(json.loads(conf.get_json("listen/endpoints"))), ", ".join(eps))
    return session
