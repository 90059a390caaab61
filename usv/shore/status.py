"""``usv status``: which services are alive (liveliness tokens on usv/alive/*), and from their
heartbeats on usv/health/* their state, message rates and rejection counts. Listens for
--wait seconds (two heartbeats give a rate), prints a table; exit status 0 when some service is
alive and every live one is running, 1 otherwise, 5 when it cannot connect, 130 / 143 on
Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from collections import defaultdict
from collections.abc import Sequence

import zenoh

from schemas.registry import HEALTH, Topic
from usv.bus import Bus
from usv.session import Stopped, call_until_stopped, close_session
from usv.shore import connect
from usv.shore.views import details_of, format_status, status_exit_code, status_rows
from usv.signals import SignalStop


def main(argv: Sequence[str] | None = None) -> int:
    return connect.run_tool("status", __doc__, _flags, _status, argv)


def _flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wait", type=connect.seconds(0), default=2.5, metavar="S",
                   help="seconds to listen for heartbeats (default 2.5: two of them at 1 Hz)")
    p.add_argument("--json", action="store_true", help="print rows and details as JSON")


def _status(a: argparse.Namespace, settings: connect.ShoreSettings, session: zenoh.Session,
            stop: SignalStop) -> int:
    health: dict[str, list[dict]] = defaultdict(list)
    lock = threading.Lock()

    def on_health(_topic: Topic, msg: dict) -> None:
        with lock:
            health[msg["service"]] = [*health[msg["service"]], msg][-2:]

    bus = Bus(session, settings.namespace, "status")
    alive: list[str] = []
    try:
        bus.subscribe(HEALTH, on_health)
        if not stop.event.wait(a.wait):
            alive = call_until_stopped(lambda: bus.alive_services(timeout=2.0), stop.event,
                                       "status-alive")
    except Stopped:
        pass
    finally:
        bus.close()
        close_session(session)
    if stop.signum is not None:  # interrupted: no table from half the listening
        return stop.rc
    with lock:
        rows = status_rows(alive, health)
        details = details_of(health)
    if a.json:
        out = [{**vars(r), "details": details.get(r.service, {})} for r in rows]
        sys.stdout.write(json.dumps(out, indent=2) + "\n")
    else:
        sys.stdout.write(format_status(rows) + "\n")
    return status_exit_code(rows)


if __name__ == "__main__":
    raise SystemExit(main())
