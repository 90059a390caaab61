"""Zenoh configuration of the shore link, as plain dicts (pure: no I/O, no Zenoh calls).

The shore endpoint is a second router, the *shore gateway*, run by ``usv router
--shore-config FILE`` in the same process as the vessel router and connected to it over the
vessel's internal plain-TCP endpoint. Only the gateway has TLS, user/password authentication and
access control, so the vessel's services keep an unauthenticated, full-rights endpoint that never
leaves the vessel (Zenoh's usrpwd applies to every link of a router, so one router cannot serve
both). Keys (Zenoh 1.x, checked against eclipse-zenoh 1.10): ``transport/link/tls/*``,
``transport/auth/usrpwd/*``, ``access_control`` {rules, subjects, policies}.

What a shore user may do (``shore_rules``; everything else is denied, and writes are denied
explicitly as well):

    subscribe, receive  {ns}usv/nav/**, usv/plan/**, usv/monitor/**, usv/health/**
    query, get replies  {ns}usv/plan/**
    liveliness query    {ns}usv/alive/**     (``usv status``)
    publish, delete, declare a queryable or a liveliness token, reply: nowhere
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

from schemas.registry import ALERTS, ALIVE, FUSED, HEALTH, PATH, family

SHORE_SUBJECT = "shore-users"
VESSEL_SUBJECT = "vessel-router"  # the gateway's own link to the vessel router; zid filled at start

# Key families (relative to the vessel namespace) a shore user may read. health is not in the
# issue's list: ``usv status`` needs it, and it carries counters only.
SUBSCRIBE_KEYS = tuple(family(t.key) for t in (FUSED, PATH, ALERTS, HEALTH))
QUERY_KEYS = (family(PATH.key),)
ALIVE_KEYS = (family(ALIVE),)
WRITE_MESSAGES = ("put", "delete", "declare_queryable", "liveliness_token", "reply")
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")


def namespaced(keys: Sequence[str], namespaces: Sequence[str]) -> list[str]:
    """Each key under each namespace (``""``: no namespace). ``*`` as a namespace: any prefix,
    i.e. ``**/key`` (also matches the un-namespaced key, since ``**`` may be empty)."""
    out: list[str] = []
    for ns in namespaces or [""]:
        ns = ns.strip("/")
        for k in keys:
            out.append(k if not ns else f"**/{k}" if ns == "*" else f"{ns}/{k}")
    return list(dict.fromkeys(out))


def shore_rules(namespaces: Sequence[str] = ("",)) -> list[dict[str, Any]]:
    """ACL rules of the shore role. Flows are seen from the gateway: ``ingress`` is what a shore
    client sends, ``egress`` what the gateway forwards to it."""
    sub = namespaced(SUBSCRIBE_KEYS, namespaces)
    query = namespaced(QUERY_KEYS, namespaces)
    alive = namespaced(ALIVE_KEYS, namespaces)
    return [
        {"id": "shore-subscribe", "permission": "allow", "flows": ["ingress"],
         "messages": ["declare_subscriber"], "key_exprs": sub},
        {"id": "shore-receive", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete"], "key_exprs": sub},
        {"id": "shore-query", "permission": "allow", "flows": ["ingress"],
         "messages": ["query"], "key_exprs": query},
        {"id": "shore-replies", "permission": "allow", "flows": ["egress"],
         "messages": ["reply"], "key_exprs": query},
        {"id": "shore-alive", "permission": "allow", "flows": ["ingress"],
         "messages": ["liveliness_query", "declare_liveliness_subscriber"], "key_exprs": alive},
        {"id": "shore-alive-replies", "permission": "allow", "flows": ["egress"],
         "messages": ["reply", "liveliness_token"], "key_exprs": alive},
        # Explicit deny wins over any allow: a later edit to the allow lists cannot open writes.
        {"id": "shore-no-writes", "permission": "deny", "flows": ["ingress"],
         "messages": list(WRITE_MESSAGES), "key_exprs": ["**"]},
    ]


def access_control(users: Sequence[str], namespaces: Sequence[str] = ("",)) -> dict[str, Any]:
    """The gateway's ``access_control``: deny by default; shore users (authenticated by
    user/password, over TLS only) get ``shore_rules``; the gateway's TCP link to the vessel
    router carries everything (its subject gets the vessel router's zid at start)."""
    if not users:
        raise ValueError("at least one shore user")
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [*shore_rules(namespaces),
                  {"id": "vessel-all", "permission": "allow", "flows": ["ingress", "egress"],
                   "messages": list(ALL_MESSAGES), "key_exprs": ["**"]}],
        "subjects": [
            {"id": SHORE_SUBJECT, "link_protocols": ["tls"], "usernames": list(users)},
            {"id": VESSEL_SUBJECT, "link_protocols": ["tcp"]},
        ],
        "policies": [
            {"id": "shore", "rules": [r["id"] for r in shore_rules(namespaces)],
             "subjects": [SHORE_SUBJECT]},
            {"id": "vessel", "rules": ["vessel-all"], "subjects": [VESSEL_SUBJECT]},
        ],
    }


def gateway_config(*, listen: Sequence[str], cert: str, key: str, dictionary: str,
                   users: Sequence[str], namespaces: Sequence[str] = ("",)) -> dict[str, Any]:
    """The shore gateway's Zenoh configuration (``--shore-config``). ``connect`` is left out:
    ``usv router`` connects the gateway to its own vessel endpoint."""
    bad = [e for e in listen if not e.startswith("tls/")]
    if bad or not listen:
        raise ValueError(f"the shore endpoint must be TLS only, got {list(listen) or 'none'}")
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": cert, "listen_private_key": key}},
            "auth": {"usrpwd": {"dictionary_file": dictionary}},
        },
        "access_control": access_control(users, namespaces),
    }


def client_config(*, endpoint: str, ca: str, user: str, password: str) -> dict[str, Any]:
    """A shore tool's Zenoh client configuration (``--zenoh-config`` / ``ZENOH_CONFIG``)."""
    if not endpoint.startswith("tls/"):
        raise ValueError(f"shore clients connect over TLS, got {endpoint!r}")
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate": ca, "verify_name_on_connect": True}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def to_json5(conf: dict[str, Any], header: str) -> str:
    """A config file: JSON (valid JSON5) after ``//`` comment lines."""
    lines = "".join(f"// {ln}\n" if ln else "//\n" for ln in header.splitlines())
    return lines + json.dumps(conf, indent=2) + "\n"
