"""``usv watch``: a live terminal view of the vessel: position (usv/nav/fused), CR (usv/nav/cr),
risk grade (usv/plan/risk), the plan (usv/plan/path) and the monitor's alerts
(usv/monitor/alerts). Redraws in place on a terminal, prints a block per refresh otherwise.
Ctrl-C or SIGTERM (exit status 130, 143) or --duration (0) stops it.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence

import zenoh

from schemas.registry import ALERTS, CR, FUSED, PATH, RISK, Topic
from usv.bus import Bus
from usv.session import close_session
from usv.shore import connect
from usv.shore.plan import query_plan
from usv.shore.views import WatchState, render_watch
from usv.signals import SignalStop

TOPICS = (FUSED, CR, RISK, PATH, ALERTS)


def _fetch_latest_path(bus: Bus, on: Callable[[dict], None]) -> None:
    """Ask the planner once for its latest path (usv plan's query, without a request)."""
    try:
        path, _error = query_plan(bus, None, 5.0)
    except Exception:  # the session closed (Ctrl-C) or no access: the subscription remains
        return
    if path is not None:
        on(path)


def main(argv: Sequence[str] | None = None) -> int:
    return connect.run_tool("watch", __doc__, _flags, _watch, argv)


def _flags(p: argparse.ArgumentParser) -> None:
    # --period 0 made it print as fast as it could, and --duration never came
    p.add_argument("--period", type=connect.seconds(0, above=True), default=0.5, metavar="S",
                   help="refresh period")
    p.add_argument("--duration", type=connect.seconds(0, maximum=math.inf), default=None,
                   metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--alerts", type=connect.count, default=5, metavar="N",
                   help="alerts shown (0: none)")


def _watch(a: argparse.Namespace, settings: connect.ShoreSettings, session: zenoh.Session,
           stop: SignalStop) -> int:
    # arrivals in monotonic time: the screen says how old the link's news is (STALE)
    state = WatchState(max_alerts=a.alerts, started=time.monotonic())
    lock = threading.Lock()

    def on(topic: Topic, msg: dict) -> None:
        with lock:
            state.on(topic.name, msg, time.monotonic())

    def on_latest(msg: dict) -> None:  # a path that came on the subscription meanwhile wins
        with lock:
            if state.path is None or state.path["stamp_ns"] < msg["stamp_ns"]:
                state.on(PATH.name, msg, time.monotonic())

    bus = Bus(session, settings.namespace, "watch")
    tty = sys.stdout.isatty()
    try:
        for t in TOPICS:
            bus.subscribe(t, on, key=bus.key(t))
        # the plan in force now, not only the next replan's (the planner answers a bare query)
        threading.Thread(target=_fetch_latest_path, args=(bus, on_latest), name="watch-latest-path",
                         daemon=True).start()
        t_end = None if a.duration is None else time.monotonic() + a.duration
        while not stop.event.wait(a.period):
            with lock:
                lines = render_watch(state, time.monotonic())
            rejected = bus.stats.snapshot()["rejected"]
            if rejected:
                lines.append(f"rejected     {sum(rejected.values())} malformed messages")
            sys.stdout.write(("\x1b[H\x1b[J" if tty else "") + "\n".join(lines) + "\n"
                             + ("" if tty else "\n"))
            sys.stdout.flush()
            if t_end is not None and time.monotonic() >= t_end:
                break
    finally:
        bus.close()
        close_session(session)  # bounded: a router that does not read must not hold the exit
    return stop.rc  # Ctrl-C: 130, like every tool; --duration over: 0


if __name__ == "__main__":
    raise SystemExit(main())
