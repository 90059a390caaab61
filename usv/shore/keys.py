"""``usv shore-keys DIR``: the CA, the router's TLS certificate, shore users' passwords, and the
Zenoh configuration files that use them.

    usv shore-keys shore-keys --host usv1.example.org --host 10.0.0.5 --user alice --user bob

writes into DIR (files 0600, and a ``.gitignore`` of ``*`` so nothing here is ever committed):

    ca.pem, ca.key              the private CA (keep ca.key offline once the server is issued)
    server.pem, server.key      the router's certificate for every --host (first one = CN)
    shore-users.txt             Zenoh usrpwd dictionary, ``user:password`` a line (router side)
    router-shore.json5          ``usv router --shore-config`` file: TLS + usrpwd + ACL
    shore-<user>.json5          each user's client config: ``usv plan --zenoh-config ...``

``--strict-acl`` writes the issue's access list only (no usv/health/**, no usv/alive/**: then
``usv status`` sees nothing from shore); the default adds them for ``usv status``.

Paths inside the configs are where the router / the shore user will find the files
(``--router-dir``, ``--client-dir``; default DIR's absolute path), e.g. ``/keys`` when DIR is
mounted there in a container.
"""

from __future__ import annotations

import argparse
import ipaddress
import sys
from collections.abc import Sequence
from pathlib import Path

from schemas.registry import ALIVE, HEALTH, family
from usv.shore import pki, zconfig

DEFAULT_SHORE_PORT = 7448  # beside the vessel router's 7447
DEFAULT_HOSTS = ("localhost", "127.0.0.1")


def _connect_host(endpoint: str) -> str:
    """HOST of ``tls/HOST:PORT[#config]`` (an IPv6 address without its brackets)."""
    addr = endpoint.partition("/")[2].partition("#")[0]
    host = addr.rpartition(":")[0] or addr
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def _same_host(a: str, b: str) -> bool:
    try:
        return ipaddress.ip_address(a) == ipaddress.ip_address(b)
    except ValueError:
        return a.lower().rstrip(".") == b.lower().rstrip(".")


def generate(out: Path, *, hosts: Sequence[str], users: Sequence[str], listen: str,
             connect: str, namespaces: Sequence[str], router_dir: str, client_dir: str,
             force: bool = False, strict_acl: bool = False) -> list[Path]:
    """Write every file; returns their paths. Refuses to overwrite unless ``force``.
    ``strict_acl``: the gateway's ACL without health and liveliness (``zconfig.shore_rules``).
    Everything is made and checked before the first file is written: a bad argument found
    after the keys were written left them behind, and the re-run then met "ca.pem exists"."""
    if len(set(users)) != len(users):
        raise ValueError("user names must be distinct")
    if any("/" in u for u in users):  # it names a file, shore-<user>.json5
        raise ValueError(f"a user name cannot contain '/': {[u for u in users if '/' in u]}")
    host = _connect_host(connect)
    if not any(_same_host(host, h) for h in hosts):  # clients check the name in the certificate
        raise ValueError(f"--connect {connect}: {host!r} is not one of the certificate's names "
                         f"(--host {', '.join(hosts)}): shore clients would refuse the server")
    ca = pki.make_ca()
    server = pki.make_server(ca, list(hosts))
    creds = {u: pki.new_password() for u in users}
    r = router_dir.rstrip("/")
    gw = zconfig.gateway_config(listen=[listen], cert=f"{r}/server.pem", key=f"{r}/server.key",
                                dictionary=f"{r}/shore-users.txt", users=list(users),
                                namespaces=namespaces, strict=strict_acl)
    acl = ("strict: the issue's list, no health or liveliness" if strict_acl
           else "with health and liveliness for usv status")
    files: dict[str, bytes | str] = {
        "ca.pem": ca.cert_pem, "ca.key": ca.key_pem,
        "server.pem": server.cert_pem, "server.key": server.key_pem,
        "shore-users.txt": pki.dictionary_text(creds),
        "router-shore.json5": zconfig.to_json5(gw, (
            "Shore gateway of the vessel router (usv shore-keys). Run with:\n"
            f"  usv router --listen tcp/127.0.0.1:7447 --shore-config {r}/router-shore.json5\n"
            f"Shore users: TLS + user/password, read-only ACL ({acl}; docs/shore.md)."))}
    c = client_dir.rstrip("/")
    for u, pw in creds.items():
        cc = zconfig.client_config(endpoint=connect, ca=f"{c}/ca.pem", user=u, password=pw)
        files[f"shore-{u}.json5"] = zconfig.to_json5(cc, (
            f"Shore client config of user {u!r} (usv shore-keys): contains the password.\n"
            f"  usv status --zenoh-config shore-{u}.json5"))
    targets = [out / f for f in files]
    existing = [p for p in targets if p.exists()]
    if existing and not force:
        raise FileExistsError(f"{existing[0]} exists (use --force to replace every file)")
    out.mkdir(parents=True, exist_ok=True)
    (out / ".gitignore").write_text("# secrets: never commit\n*\n")
    for name, data in files.items():
        pki.write_secret(out / name, data)
    return [*targets, out / ".gitignore"]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="usv shore-keys", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", type=Path, help="output directory (created; keep it out of git)")
    p.add_argument("--host", action="append", metavar="NAME",
                   help="DNS name or IP address shore users connect to (repeatable; "
                        f"default {', '.join(DEFAULT_HOSTS)})")
    p.add_argument("--user", action="append", metavar="NAME",
                   help="shore user name (repeatable; default shore)")
    p.add_argument("--listen", metavar="ENDPOINT",
                   help=f"the router's shore endpoint (default tls/0.0.0.0:{DEFAULT_SHORE_PORT})")
    p.add_argument("--connect", metavar="ENDPOINT",
                   help="where shore clients connect (default tls/<first host>:<listen port>)")
    p.add_argument("--namespace", action="append", metavar="NS",
                   help="vessel namespace the ACL covers (repeatable; '' none, '*' any; "
                        "default none)")
    p.add_argument("--router-dir", metavar="PATH", help="DIR as the router sees it (e.g. /keys)")
    p.add_argument("--client-dir", metavar="PATH", help="DIR as shore users see it")
    p.add_argument("--strict-acl", action="store_true",
                   help=f"shore users get the issue's list only: no {family(HEALTH.key)} and "
                        f"no {family(ALIVE)} (usv status then shows nothing from shore)")
    p.add_argument("--force", action="store_true", help="replace existing files")
    a = p.parse_args(argv)
    hosts = a.host or list(DEFAULT_HOSTS)
    listen = a.listen or f"tls/0.0.0.0:{DEFAULT_SHORE_PORT}"
    port = listen.rsplit(":", 1)[-1]
    connect = a.connect or f"tls/{hosts[0]}:{port}"
    absdir = str(a.dir.resolve())
    try:
        files = generate(a.dir, hosts=hosts, users=a.user or ["shore"], listen=listen,
                         connect=connect, namespaces=a.namespace or [""],
                         router_dir=a.router_dir or absdir, client_dir=a.client_dir or absdir,
                         force=a.force, strict_acl=a.strict_acl)
    except (ValueError, FileExistsError) as exc:
        sys.stderr.write(f"usv shore-keys: {exc}\n")
        return 2
    sys.stdout.write("wrote " + ", ".join(sorted(f.name for f in files)) + f" in {a.dir}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
