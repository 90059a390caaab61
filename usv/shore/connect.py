"""How a shore tool reaches a vessel: a Zenoh client config file, or endpoint and credentials
as flags or environment. Flags override the environment, which overrides the file.

    --zenoh-config FILE   USV_SHORE_CONFIG     a client config from ``usv shore-keys``
    -e/--connect EP       USV_SHORE_CONNECT    e.g. tls/usv1.example.org:7448
    --ca FILE             USV_SHORE_CA         the vessel's CA certificate (ca.pem)
    --user NAME           USV_SHORE_USER
    --password-file FILE  USV_SHORE_PASSWORD   (the variable holds the password itself)
    --namespace NS        USV_NAMESPACE        the vessel's key prefix

Without a file or credentials the tool connects plainly (on the vessel itself:
``-e tcp/127.0.0.1:7447``). The password is never taken as a flag: it would show in ``ps``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import zenoh

from usv import entry
from usv.session import (
    DEFAULT_ROUTER,
    Stopped,
    call_until_stopped,
    endpoint_error,
    exit_process,
    namespace_error,
    zerror_reason,
)
from usv.signals import SignalStop

EXIT_USAGE, EXIT_NO_CONNECTION = 2, 5  # the shore tools' exit statuses for these two
# The longest wait a shore tool takes (--period, --wait, --timeout): an hour. Beyond what a
# person waits for, and inf or 1e12 overflow Event.wait and Zenoh's timeouts (tracebacks).
MAX_WAIT_S = 3600.0


def seconds(minimum: float = 0.0, *, above: bool = False, maximum: float = MAX_WAIT_S
            ) -> Callable[[str], float]:
    """``entry.seconds``, at most an hour unless told otherwise (MAX_WAIT_S)."""
    return entry.seconds(minimum, above=above, maximum=maximum)


count = entry.count


@dataclass
class ShoreSettings:
    config_file: str | None = None  # Zenoh client config (TLS, credentials, endpoint)
    connect: str | None = None  # endpoint; None: the file's, else DEFAULT_ROUTER
    ca: str | None = None  # CA certificate that signed the vessel's server certificate
    user: str | None = None
    password: str | None = None
    namespace: str = ""  # vessel key prefix


def add_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("connection (flags override USV_SHORE_* environment)")
    g.add_argument("--zenoh-config", metavar="FILE", help="Zenoh client config (usv shore-keys)")
    g.add_argument("-e", "--connect", metavar="ENDPOINT",
                   help=f"vessel endpoint, e.g. tls/HOST:7448 (default {DEFAULT_ROUTER})")
    g.add_argument("--ca", metavar="FILE", help="CA certificate of the vessel (ca.pem)")
    g.add_argument("--user", metavar="NAME", help="shore user name")
    g.add_argument("--password-file", metavar="FILE", help="file holding the password")
    g.add_argument("--namespace", metavar="NS", help="the vessel's key prefix")


def from_args(args: argparse.Namespace, env: Mapping[str, str] | None = None) -> ShoreSettings:
    env = os.environ if env is None else env
    s = ShoreSettings(config_file=env.get("USV_SHORE_CONFIG") or None,
                      connect=env.get("USV_SHORE_CONNECT") or None,
                      ca=env.get("USV_SHORE_CA") or None, user=env.get("USV_SHORE_USER") or None,
                      password=env.get("USV_SHORE_PASSWORD") or None,
                      namespace=env.get("USV_NAMESPACE", ""))
    for name in ("zenoh_config", "connect", "ca", "user", "namespace"):
        val = getattr(args, name, None)
        if val is not None:
            setattr(s, "config_file" if name == "zenoh_config" else name, val)
    if getattr(args, "password_file", None):
        s.password = Path(args.password_file).read_text().strip()
    s.namespace = s.namespace.strip("/")
    if why := namespace_error(s.namespace):  # the services' rule, not a traceback at a key
        raise ValueError(f"namespace {s.namespace!r} is not a key prefix: {why}")
    # the services' rule (usv.session): a protocol Zenoh lacks was "cannot connect", exit 5
    if s.connect and (why := endpoint_error(s.connect)):
        raise ValueError(f"endpoint {s.connect!r} is not a Zenoh endpoint: {why} "
                         f"(PROTOCOL/ADDRESS, e.g. {DEFAULT_ROUTER} or tls/HOST:7448)")
    return s


def open_from_args(prog: str, args: argparse.Namespace, stop: SignalStop
                   ) -> tuple[ShoreSettings, zenoh.Session] | int:
    """A shore tool's settings and session, or its exit status after saying why not: 2 for
    what cannot be right (not an endpoint, a missing password or TLS file), 5 when the vessel cannot
    be reached, ``stop.rc`` on SIGINT/SIGTERM meanwhile (the tool returns it through
    ``exit_process``: the opening is left behind)."""
    try:
        settings = from_args(args)
        return settings, call_until_stopped(lambda: open_session(settings), stop.event,
                                            "zenoh-open")
    except Stopped:
        return stop.rc
    except ConnectionError as exc:  # an OSError too: first
        sys.stderr.write(f"{prog}: {exc}\n")
        return EXIT_NO_CONNECTION
    except (ValueError, OSError) as exc:
        sys.stderr.write(f"{prog}: {exc}\n")
        return EXIT_USAGE


# a shore tool's own part: its parsed flags, settings, an open session and the stop; the exit
# status (it closes the session: when, before or after printing, is the tool's to say)
ToolBody = Callable[[argparse.Namespace, ShoreSettings, zenoh.Session, SignalStop], int]


def run_tool(name: str, doc: str, add_flags: Callable[[argparse.ArgumentParser], None],
             body: ToolBody, argv: Sequence[str] | None) -> int:
    """A shore tool's ``main``: the signal handlers first (a connect can hang for seconds,
    deaf to Ctrl-C without them), its flags (``add_flags``) and the connection's, the session
    (or ``open_from_args``'s exit status), then ``body``; through ``exit_process``, as a close
    or a call (a hung connect, a query) may have been given up on. A usage error exits 2."""
    with SignalStop() as stop:
        return exit_process(_run_tool(name, doc, add_flags, body, argv, stop))


def _run_tool(name: str, doc: str, add_flags: Callable[[argparse.ArgumentParser], None],
              body: ToolBody, argv: Sequence[str] | None, stop: SignalStop) -> int:
    p = argparse.ArgumentParser(prog=f"usv {name}", description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_flags(p)
    add_args(p)
    args = p.parse_args(argv)
    opened = open_from_args(f"usv {name}", args, stop)
    if isinstance(opened, int):
        return opened
    return body(args, *opened, stop)


def config_dict(s: ShoreSettings) -> dict:
    """The overrides applied on top of the file (or of Zenoh's defaults): pure, for tests."""
    out: dict = {"mode": "client", "scouting/multicast/enabled": False,
                 "scouting/gossip/enabled": False}
    if s.connect or not s.config_file:
        out["connect/endpoints"] = [s.connect or DEFAULT_ROUTER]
    if s.ca:
        out["transport/link/tls/root_ca_certificate"] = s.ca
    if not s.config_file and bool(s.user) != bool(s.password):
        raise ValueError("a user needs a password and a password a user")
    if s.user:
        out["transport/auth/usrpwd/user"] = s.user
    if s.password:  # on top of a file: replaces the file's
        out["transport/auth/usrpwd/password"] = s.password
    return out


def zenoh_config(s: ShoreSettings) -> zenoh.Config:
    conf = zenoh.Config.from_file(s.config_file) if s.config_file else zenoh.Config()
    for key, val in config_dict(s).items():
        conf.insert_json5(key, json.dumps(val))
    return conf


def open_session(s: ShoreSettings) -> zenoh.Session:
    """A client session, or ``ConnectionError`` with the reason a person can act on;
    ``ValueError`` for a config file that is missing or that Zenoh cannot parse, or a TLS file
    that cannot be read (a bad argument, not an unreachable vessel)."""
    try:
        conf = zenoh_config(s)
    except zenoh.ZError as exc:
        raise ValueError(f"Zenoh config {s.config_file or '(from flags)'} not usable: "
                         f"{_config_error(exc)}") from None
    check_tls_files(conf)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        where = s.connect or (f"the endpoint in {s.config_file}" if s.config_file
                              else DEFAULT_ROUTER)
        raise ConnectionError(
            f"cannot connect to {where}: refused or unreachable (wrong endpoint, credentials, "
            f"CA or protocol?) [{zerror_reason(exc)}]") from None


# the TLS files a client config names (--ca, USV_SHORE_CA or the --zenoh-config file's)
TLS_FILES = (("root_ca_certificate", "CA certificate"),
             ("connect_certificate", "client certificate"),
             ("connect_private_key", "client private key"))


def check_tls_files(conf: zenoh.Config,
                    files: Sequence[tuple[str, str]] = TLS_FILES) -> None:
    """``ValueError`` naming a TLS file of ``conf`` (``files``: key under transport/link/tls,
    what it is) that cannot be read. Zenoh reads them only when it connects, so a mistyped --ca
    was "cannot connect ... refused or unreachable", exit 5, as if the vessel were down: a
    wrong argument, exit 2, like the other ones."""
    for key, what in files:
        path = json.loads(conf.get_json(f"transport/link/tls/{key}") or "null")
        if not path:
            continue
        try:
            Path(path).open("rb").close()
        except OSError as exc:
            raise ValueError(f"{what} {path}: {exc.strerror or exc}") from None


def _config_error(exc: zenoh.ZError) -> str:
    """Why Zenoh refused a config file, without the source line its JSON5 parser quotes: that
    line can be the one holding the password."""
    text = zerror_reason(exc)
    syntax = re.search(r"-->\s*(\d+):(\d+).*?=\s*(.+)", text, re.S)
    if syntax:
        return f"line {syntax[1]}, column {syntax[2]}: {syntax[3].strip()}"
    # serde's: Message { msg: "unknown field ...", location: Some(Location { line: 4, ... }) }
    field = re.search(r'msg: "(.*)", location: Some\(Location \{ line: (\d+), column: (\d+)',
                      text)
    if field:
        return f"line {field[2]}, column {field[3]}: {field[1]}"
    return text.strip().splitlines()[0] if text.strip() else text
