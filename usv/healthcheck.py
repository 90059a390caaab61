"""Container healthcheck: is the process alive and holding its link to the Zenoh network?

    python -m usv.healthcheck [PID]        (default PID 1: the container's main process)

Exit 0 (healthy) when the process exists, is not a zombie, and holds the TCP socket its role
needs: the router a listening socket; a service an established connection to the router (to
a port of ``USV_ZENOH_CONNECT`` when that is set, e.g. ``tcp/router:7447``). It reads /proc
only and opens no Zenoh session, so it costs a few milliseconds every interval. Reads and
writes no keys.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from pathlib import Path

TCP_ESTABLISHED = "01"
TCP_LISTEN = "0A"


def socket_inodes(pid: int) -> set[str]:
    """Inodes of the sockets that process ``pid`` has open (needs the same user or root)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed while we looked
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def tcp_sockets(pid: int) -> list[tuple[int, int, str, str]]:
    """(local port, remote port, state, inode) of every TCP socket in ``pid``'s network
    namespace (/proc/PID/net/tcp and tcp6)."""
    out = []
    for name in ("tcp", "tcp6"):
        path = Path(f"/proc/{pid}/net/{name}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            f = line.split()
            local, remote, state, inode = f[1], f[2], f[3], f[9]
            out.append((int(local.rsplit(":", 1)[1], 16), int(remote.rsplit(":", 1)[1], 16),
                        state, inode))
    return out


def endpoint_ports(endpoints: str) -> set[int]:
    """Ports of Zenoh endpoints like ``tcp/router:7447,tls/host:7448#iface=eth0``."""
    ports = set()
    for e in endpoints.split(","):
        addr = e.strip().split("#", 1)[0].split("?", 1)[0]
        port = addr.rsplit(":", 1)[-1]
        if port.isdigit():
            ports.add(int(port))
    return ports


def is_router(cmdline: Iterable[str]) -> bool:
    args = list(cmdline)
    return "router" in args[:4]  # python -m usv router ... / usv router ...


def check(pid: int = 1, env: dict[str, str] | None = None) -> tuple[bool, str]:
    """(healthy, reason) of process ``pid``."""
    env = dict(os.environ) if env is None else env
    proc = Path(f"/proc/{pid}")
    try:
        stat = (proc / "stat").read_text()
        cmdline = (proc / "cmdline").read_bytes().decode(errors="replace").split("\0")
        mine = socket_inodes(pid)
    except (FileNotFoundError, ProcessLookupError):
        return False, f"no process {pid}"
    except PermissionError:
        return False, f"cannot read /proc/{pid} (run as the process's user)"
    if stat.rsplit(")", 1)[1].split()[0] in ("Z", "X"):
        return False, f"process {pid} is a zombie"
    socks = [s for s in tcp_sockets(pid) if s[3] in mine]
    if is_router(cmdline):
        listening = sorted({lp for lp, _rp, st, _i in socks if st == TCP_LISTEN})
        if listening:
            return True, f"router listening on port {', '.join(map(str, listening))}"
        return False, "router holds no listening TCP socket"
    wanted = endpoint_ports(env.get("USV_ZENOH_CONNECT", ""))
    linked = sorted({rp for _lp, rp, st, _i in socks
                     if st == TCP_ESTABLISHED and (not wanted or rp in wanted)})
    if linked:
        return True, f"connected to port {', '.join(map(str, linked))}"
    return False, "no established TCP connection to the router" + (
        f" (port {', '.join(map(str, sorted(wanted)))})" if wanted else "")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and not args[0].isdigit()):  # was a ValueError traceback
        print("usage: python -m usv.healthcheck [PID]", file=sys.stderr)
        return 2
    ok, reason = check(int(args[0]) if args else 1)
    print(("healthy: " if ok else "unhealthy: ") + reason)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
