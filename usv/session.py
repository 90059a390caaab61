"""Opening a Zenoh session from configuration: a Zenoh config file, the environment, or flags.

Default: client mode connecting to a router at tcp/127.0.0.1:7447, multicast scouting off.
Environment: ``ZENOH_CONFIG`` (a Zenoh JSON5 config file), ``USV_ZENOH_CONNECT`` and
``USV_ZENOH_LISTEN`` (comma-separated endpoints), ``USV_ZENOH_MODE``, ``USV_NAMESPACE``.
Flags (``add_zenoh_args``): ``--zenoh-config``, ``-e/--connect``, ``-l/--listen``, ``--mode``,
``--namespace``. Explicit endpoints override the file's.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import sys
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TypeVar

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
# How long a process waits for its session to close. zenoh's own close waits up to 10 s for a
# peer that does not read its link (a router suspended or overloaded: its socket buffers full),
# then raises (eclipse-zenoh/zenoh#2675); a stop must take at most 2 s.
CLOSE_TIMEOUT_S = 0.8

MODES = ("client", "peer", "router")  # Zenoh's (its config refuses any other)
# Zenoh's link protocols that zenoh-python's wheel is built with (Zenoh's serial, unixpipe and
# vsock are not in it: "Unicast not supported"); the IP ones take HOST:PORT. Lower case only.
IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
PROTOCOLS = (*IP_PROTOCOLS, "unixsock-stream")
# Zenoh's endpoint: PROTOCOL/ADDRESS[?METADATA][#CONFIG]
_ENDPOINT = re.compile(
    r"(?P<proto>[^/?#]+)/(?P<addr>[^?#]*)(?:(?P<q>\?)(?P<meta>[^#]*))?(?:(?P<h>#)(?P<conf>.*))?")
# HOST:PORT split at the last colon, as Zenoh (Rust's ToSocketAddrs) does: [::1]:7447, and
# ::1:7447 too, which Zenoh reads as [::1]:7447
_HOST_PORT = re.compile(r"(?:\[[^\[\]/]+\]|[^\[\]/\s]+):(?P<port>\d+)")

log = logging.getLogger(__name__)
_left_open = threading.Event()  # a close or call given up on: the process must not wait at its exit
T = TypeVar("T")


@dataclass
class ZenohSettings:
    mode: str | None = None  # client | peer | router; None: the file's, else client
    connect: list[str] = field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None  # a Zenoh JSON5 config; TLS and credentials go here
    namespace: str = ""  # prefix of every key, for several vessels on one network

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> ZenohSettings:
        env = os.environ if env is None else env
        s = cls()
        if env.get("ZENOH_CONFIG"):
            s.config_file = env["ZENOH_CONFIG"]
            s.connect = []  # the file says where to connect unless told otherwise
        if env.get("USV_ZENOH_CONNECT"):
            s.connect = _split(env["USV_ZENOH_CONNECT"])
        if env.get("USV_ZENOH_LISTEN"):
            s.listen = _split(env["USV_ZENOH_LISTEN"])
        s.mode = env.get("USV_ZENOH_MODE") or s.mode
        s.namespace = env.get("USV_NAMESPACE", s.namespace).strip("/")
        return s

    def check(self) -> None:
        """ValueError, saying which, for a mode or an endpoint Zenoh would refuse, or a bad
        namespace (``namespace_error``): refused at ``zenoh.open`` a mode or endpoint reads as
        an unreachable router (a service's exit 1), a namespace is a traceback at the first
        key, while bad configuration is exit 2 (``usv.entry``)."""
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"Zenoh mode {self.mode!r} (USV_ZENOH_MODE or --mode) is not one "
                             f"of {', '.join(MODES)}")
        for what, endpoints in (("connect", self.connect), ("listen", self.listen)):
            for ep in endpoints:
                why = endpoint_error(ep, listen=what == "listen")
                if why:
                    raise ValueError(f"{what} endpoint {ep!r} is not a Zenoh endpoint: {why} "
                                     f"(PROTOCOL/ADDRESS, e.g. {DEFAULT_ROUTER})")
        if why := namespace_error(self.namespace):
            raise ValueError(f"namespace {self.namespace!r} (USV_NAMESPACE or --namespace) is "
                             f"not a key prefix: {why}")


def zerror_reason(exc: zenoh.ZError) -> str:
    """A ZError's text without the Rust source location Zenoh appends."""
    return str(exc).split(" at ")[0]


def namespace_error(ns: str) -> str | None:
    """Why ``ns`` cannot prefix one vessel's keys, or None: Zenoh's key-expression rules
    (``a#b``, ``boat//1``: a traceback at the first key otherwise) and no wildcard (``boat/*``
    would publish into every vessel's keys, a plan request reach every planner)."""
    if not ns:
        return None
    try:
        zenoh.KeyExpr(f"{ns}/usv")
    except zenoh.ZError as exc:
        return zerror_reason(exc).split(": ", 1)[-1]
    if "*" in ns:
        return "a wildcard names no one vessel"
    return None


def endpoint_error(ep: str, listen: bool = False) -> str | None:
    """Why ``ep`` is not an endpoint Zenoh can use here, or None. The address's own syntax
    beyond HOST:PORT (a name that does not resolve...) stays Zenoh's to judge."""
    m = _ENDPOINT.fullmatch(ep)
    if m is None:
        return "no PROTOCOL/ before the address"
    proto, addr = m["proto"], m["addr"]
    if proto not in PROTOCOLS:
        return f"protocol {proto!r} is not one of {', '.join(PROTOCOLS)}"
    if not addr:
        return "no address after the protocol"
    for mark, part in (("q", "meta"), ("h", "conf")):  # Zenoh's config refuses them empty
        if m[mark] and not m[part]:
            return f"nothing after its {m[mark]!r}"
    if proto in IP_PROTOCOLS:
        hp = _HOST_PORT.fullmatch(addr)
        if hp is None:
            return f"{proto} takes HOST:PORT, got {addr!r}"
        if not (0 if listen else 1) <= int(hp["port"]) <= 65535:  # listening on 0: any port
            return f"port {hp['port']} is out of range"
    return None


def _split(s: str) -> list[str]:
    return [e.strip() for e in s.split(",") if e.strip()]


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh (flags override ZENOH_CONFIG / USV_ZENOH_* environment)")
    g.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file")
    g.add_argument("-e", "--connect", action="append", metavar="ENDPOINT",
                   help=f"endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    g.add_argument("-l", "--listen", action="append", metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable)")
    g.add_argument("--mode", choices=["client", "peer", "router"], help="Zenoh mode")
    g.add_argument("--namespace", metavar="NS", help="key prefix of this vessel")


def zenoh_settings_from_args(args: argparse.Namespace,
                             env: Mapping[str, str] | None = None) -> ZenohSettings:
    s = ZenohSettings.from_env(env)
    if args.zenoh_config:
        s.config_file = args.zenoh_config
        if not args.connect:
            s.connect = []
    if args.connect:
        s.connect = list(args.connect)
    if args.listen:
        s.listen = list(args.listen)
    if args.mode:
        s.mode = args.mode
    if args.namespace is not None:
        s.namespace = args.namespace.strip("/")
    return s


def zenoh_config(s: ZenohSettings) -> zenoh.Config:
    conf = zenoh.Config.from_file(s.config_file) if s.config_file else zenoh.Config()
    if s.mode or not s.config_file:
        conf.insert_json5("mode", json.dumps(s.mode or "client"))
    if s.connect:
        conf.insert_json5("connect/endpoints", json.dumps(s.connect))
    if s.listen:
        conf.insert_json5("listen/endpoints", json.dumps(s.listen))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def open_session(s: ZenohSettings) -> zenoh.Session:
    return zenoh.open(zenoh_config(s))


def _on_thread(fn: Callable[[], T], name: str) -> tuple[threading.Event, list]:
    """Start ``fn()`` on a daemon thread: an event set once it has ended, and a list that then
    holds its result or the exception it raised."""
    done, out = threading.Event(), []

    def run() -> None:
        try:
            out.append(fn())
        except Exception as exc:  # noqa: BLE001 - handed to the caller
            out.append(exc)
        finally:
            done.set()

    threading.Thread(target=run, name=name, daemon=True).start()
    return done, out


def close_session(session: zenoh.Session, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
    """Close ``session``, waiting at most ``timeout_s``; False (logged) if that was not enough.
    Then the process should end through ``exit_process``: the interpreter's exit could wait for
    the close still going on."""
    done, out = _on_thread(session.close, "zenoh-close")
    if not done.wait(timeout_s):
        _left_open.set()
        log.warning("the Zenoh session did not close within %.1f s (a router or peer that does "
                    "not read its link: suspended, overloaded?); leaving without it", timeout_s)
        return False
    if isinstance(out[0], Exception):  # zenoh.ZError, or one raised by a bug in it
        log.warning("closing the Zenoh session: %s", out[0])
    return True


class Stopped(Exception):
    """``call_until_stopped``: the stop event came first."""


def call_until_stopped(fn: Callable[[], T], stop: threading.Event, name: str) -> T:
    """``fn()`` (its result, or its exception raised here), unless ``stop`` is set first: then
    ``Stopped`` at once, ``fn`` left running, and ``exit_process`` will not wait for it.
    For zenoh.open and a get: they block in Rust until Zenoh's own timeouts (a peer that accepts
    TCP and never answers holds zenoh.open ~7 s), and no Python signal handler runs meanwhile."""
    done, out = _on_thread(fn, name)
    while not done.wait(0.05):  # two events cannot be waited on at once: poll the stop
        if stop.is_set():
            _left_open.set()
            raise Stopped(name)
    if isinstance(out[0], Exception):
        raise out[0]
    return out[0]


def exit_process(rc: int) -> int:
    """``rc`` back, or, if a session close or a call was given up on, the process ends here
    with ``rc`` (``os._exit``, after flushing what was written: nothing else is left to do)."""
    if not _left_open.is_set():
        return rc
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)
