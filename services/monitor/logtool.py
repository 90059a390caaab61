"""``usv log``: look at and replay the monitor's MCAP recordings.

    usv log summary FILE|DIR ...            channels, counts, duration, alerts (--json)
    usv log replay FILE|DIR ... [--speed K] [--keys EXPR ...] [--clock log|stamp]
                                            republish the recorded bus keys onto Zenoh
    usv log recover FILE OUT                rewrite a cut-off file (SIGKILL) as a complete one

Replay publishes on the recorded keys (under ``--namespace`` if given), in file order, paced by
the recorded receive times (``--clock log``, default) or the message stamps (``--clock stamp``),
``--speed`` times faster (0: as fast as possible). Payloads are re-encoded with the codec, so a
replayed message is the recorded one, validated; Zenoh publishes with congestion control BLOCK,
so nothing is dropped on the way out. Ctrl-C or SIGTERM stops it, its session closed (exit
status 130, 143).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from schemas.registry import PUBLISHED, Topic
from services.monitor.logfiles import (
    FOXGLOVE_PREFIX,
    LogReader,
    alert_time,
    expand,
    recover,
    summarize,
)
from usv.codec import MessageError, encode
from usv.session import (
    Stopped,
    add_zenoh_args,
    call_until_stopped,
    close_session,
    exit_process,
    open_session,
    zenoh_settings_from_args,
    zerror_reason,
)
from usv.signals import SignalStop

MATCH_WAIT_S = 1.0  # wall seconds a new key's publisher waits for a subscriber to be known
_BY_SCHEMA: dict[str, Topic] = {f"usv.{t.schema}": t for t in PUBLISHED}


def _fmt_summary(s: dict) -> str:
    lines = []
    for f in s["files"]:
        state = "complete" if f["complete"] else f"cut off ({f['stopped_by'] or 'no footer'})"
        lines.append(f"{f['path']}: {f['messages']} messages, {state}")
    lines.append(f"{s['messages']} messages, {s['duration_wall_s']:.1f} s wall, "
                 f"{s['duration_sensor_s']:.1f} s sensor time")
    if s["second_run"]:  # the counts and times span both: said, as the report says it
        lines.append(f"more than one run: a second begins at {s['second_run']} (simulation "
                     "time restarted); counts and times below span them all")
    width = max([len(k) for k in s["channels"]] or [0])
    for k, c in s["channels"].items():
        lines.append(f"  {k:<{width}}  {c['count']:>9}  {c['schema']}")
    lines.append(f"alerts: {len(s['alerts'])}" + (
        f" ({s['alerts_refused']} more that the schema refuses, left out)"
        if s["alerts_refused"] else ""))
    for a in s["alerts"]:
        # from the run's start, as the report counts (raw, a receiver's clock read
        # 1534758457.697 s)
        t = alert_time(a["stamp_ns"], s["start_ns"])
        t = f"{t:>10}  " if t == "none" else f"{t:>10} s"
        lines.append(f"  t={t}  {a['level']:<7} {a['kind']:<17} {a['reason']}")
    return "\n".join(lines)


def cmd_summary(args: argparse.Namespace) -> int:
    files = expand(args.files)
    if not files:
        sys.stderr.write(f"usv log summary: no .mcap files in {' '.join(args.files)}\n")
        return 2
    s = summarize(files)
    sys.stdout.write((json.dumps(s, indent=2) if args.json else _fmt_summary(s)) + "\n")
    # a cut-off recording is read up to the cut (exit 0), one cut before its first chunk too
    # (its MCAP header read, no message yet); what is not a recording at all is not
    bad = [f["path"] for f in s["files"] if not f["mcap"]]
    for path in bad:
        sys.stderr.write(f"usv log summary: {path}: not a readable MCAP recording\n")
    return 1 if bad else 0


def cmd_recover(args: argparse.Namespace) -> int:
    out = Path(args.out)
    r = recover(Path(args.file), out)
    if not r["mcap"]:
        # as summary judges it: no MCAP header read is not a recording; no empty "recovered"
        # file (exit 0) for a text file or an empty one
        out.unlink()
        sys.stderr.write(f"usv log recover: {args.file}: not a readable MCAP recording "
                         f"({r['stopped_by']})\n")
        return 1
    sys.stdout.write(f"{args.out}: {r['messages']} messages"
                     + (f" (stopped at: {r['stopped_by']})" if r["stopped_by"] else "") + "\n")
    return 0


def replay(files: list[Path], session: zenoh.Session, *, namespace: str = "",
           keys: Sequence[str] = (), speed: float = 1.0, clock: str = "log",
           stop: threading.Event | None = None) -> int:
    """Republish the recorded bus messages, until ``stop`` is set; returns how many were
    published."""
    stop = stop or threading.Event()
    wanted = [zenoh.KeyExpr(k) for k in keys]
    pubs: dict[str, zenoh.Publisher] = {}
    prefix = f"{namespace.strip('/')}/" if namespace.strip("/") else ""
    t0_rec: int | None = None
    t0_wall = time.monotonic()
    n = 0
    for path in files:
        for rec in LogReader(path).records():
            if stop.is_set():
                break
            if rec.topic.startswith(FOXGLOVE_PREFIX) or rec.schema not in _BY_SCHEMA:
                continue
            if wanted and not any(w.includes(zenoh.KeyExpr(rec.topic)) for w in wanted):
                continue
            try:
                payload = encode(_BY_SCHEMA[rec.schema].schema, rec.json())
            except (MessageError, ValueError) as exc:
                sys.stderr.write(f"skipped a {rec.schema} on {rec.topic}: {exc}\n")
                continue
            t = rec.log_time if clock == "log" else rec.publish_time
            if t0_rec is None:
                t0_rec = t
            if speed > 0:
                due = t0_wall + (t - t0_rec) / 1e9 / speed
                delay = due - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
            pub = pubs.get(rec.topic)
            if pub is None:
                pub = session.declare_publisher(
                    prefix + rec.topic, congestion_control=zenoh.CongestionControl.BLOCK)
                pubs[rec.topic] = pub
                # a fresh session learns the network's subscriptions shortly after it opens:
                # publishing before would lose the first messages (nothing routes them yet)
                wait_until = time.monotonic() + MATCH_WAIT_S
                while (not pub.matching_status.matching and time.monotonic() < wait_until
                       and not stop.wait(0.01)):
                    pass
            pub.put(payload)
            n += 1
    for pub in pubs.values():
        pub.undeclare()
    return n


def cmd_replay(args: argparse.Namespace) -> int:
    if not args.speed >= 0:  # NaN and negatives were taken silently as 0 (as fast as possible)
        sys.stderr.write(f"usv log replay: --speed must be a number >= 0 (0: as fast as "
                         f"possible), not {args.speed}\n")
        return 2
    for k in args.keys or ():
        try:
            zenoh.KeyExpr(k)
        except zenoh.ZError:
            sys.stderr.write(f"usv log replay: --keys {k!r} is not a key expression (e.g. "
                             "'usv/sensors/**', 'usv/nav/fused')\n")
            return 2
    # SIGTERM ended the replay by Python's default action, its session open: stop as the
    # shore tools do (session closed, 143; Ctrl-C 130), a connect included
    with SignalStop() as stop:
        return exit_process(_replay_until_stopped(args, stop))


def _replay_until_stopped(args: argparse.Namespace, stop: SignalStop) -> int:
    zs = zenoh_settings_from_args(args)
    try:  # a bad mode or endpoint is a usage error, not a vessel out of reach (5)
        zs.check()
    except ValueError as exc:
        sys.stderr.write(f"usv log replay: {exc}\n")
        return 2
    try:
        session = call_until_stopped(lambda: open_session(zs), stop.event, "zenoh-open")
    except Stopped:
        return stop.rc
    except zenoh.ZError as exc:
        sys.stderr.write(f"usv log replay: cannot connect to {', '.join(zs.connect)}: "
                         f"{zerror_reason(exc)}\n")
        return 5
    t0 = time.monotonic()
    try:
        n = replay(expand(args.files), session, namespace=zs.namespace, keys=args.keys or (),
                   speed=args.speed, clock=args.clock, stop=stop.event)
    finally:
        close_session(session)  # bounded: a router that does not read must not hold the exit
    took = time.monotonic() - t0
    if stop.signum is not None:
        sys.stderr.write(f"usv log replay: {signal.Signals(stop.signum).name}: stopped after "
                         f"{n} messages in {took:.1f} s\n")
        return stop.rc
    sys.stdout.write(f"replayed {n} messages in {took:.1f} s\n")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="usv log", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("summary", help="channels, counts, duration, alerts")
    s.add_argument("files", nargs="+", metavar="FILE|DIR")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.set_defaults(func=cmd_summary)
    r = sub.add_parser("replay", help="republish recorded messages onto Zenoh")
    r.add_argument("files", nargs="+", metavar="FILE|DIR")
    r.add_argument("--speed", type=float, default=1.0,
                   help="times faster than recorded (default 1; 0: as fast as possible)")
    r.add_argument("--keys", action="append", metavar="EXPR",
                   help="only keys matching this key expression (repeatable), e.g. "
                        "'usv/sensors/**'")
    r.add_argument("--clock", choices=["log", "stamp"], default="log",
                   help="pace by receive time (log) or message stamp (stamp)")
    add_zenoh_args(r)
    r.set_defaults(func=cmd_replay)
    c = sub.add_parser("recover", help="rewrite a cut-off file as a complete MCAP file")
    c.add_argument("file")
    c.add_argument("out")
    c.set_defaults(func=cmd_recover)
    args = p.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
