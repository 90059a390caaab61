"""``usv plan --to LAT,LON [--from LAT,LON] [--lambda L]``: ask the vessel's planner for a path.

Sends a plan_request as the payload of a query on usv/plan/path (namespaced), prints the
plan_path it replies with, and optionally writes it as GeoJSON or GPX. A plan_error reply is
printed plainly and the exit status is 3; no answer within --timeout (or an error reply that
is not a plan_error, e.g. Zenoh's own "Timeout"): 4; cannot connect: 5; Ctrl-C / SIGTERM:
130 / 143.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

from schemas.registry import PATH
from usv.bus import Bus
from usv.codec import MessageError, decode, encode
from usv.session import Stopped, call_until_stopped, close_session
from usv.shore import connect, planfmt
from usv.signals import SignalStop

EXIT_PLAN_ERROR, EXIT_NO_ANSWER = 3, 4  # 2 and 5: connect.EXIT_USAGE, EXIT_NO_CONNECTION


def _latlon(text: str) -> tuple[float, float]:
    try:
        return planfmt.parse_latlon(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _lambda(text: str) -> float:
    try:
        val = float(text)
    except ValueError:
        val = math.nan
    if not 0.0 <= val <= 1.0:  # nan too
        raise argparse.ArgumentTypeError(f"must be within [0, 1], got {text!r}")
    return val


def query_plan(bus: Bus, request: dict | None, timeout_s: float
               ) -> tuple[dict | None, str | None]:
    """(plan_path, None), (None, why it failed), or (None, None) when nobody answered (an
    error reply that is not a plan_error counts as no answer). ``request`` None: the planner's
    latest path (a query without payload)."""
    payload = None if request is None else encode("plan_request", request)
    replies = bus.session.get(bus.key(PATH), payload=payload, timeout=timeout_s)
    for reply in replies:
        if reply.ok is not None:
            try:
                return decode("plan_path", reply.ok.payload.to_bytes()), None
            except MessageError as exc:
                return None, f"the planner's reply is not a valid plan_path: {exc.reason}"
        raw = reply.err.payload.to_bytes()
        try:
            return None, planfmt.format_plan_error(decode("plan_error", raw))
        except MessageError:
            # not the planner's refusal but Zenoh's own error (b"Timeout" when a matching
            # queryable did not answer in time): that is no answer
            continue
    return None, None


def main(argv: Sequence[str] | None = None) -> int:
    return connect.run_tool("plan", __doc__, _flags, _plan, argv)


def _flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--to", required=True, type=_latlon, metavar="LAT,LON", help="goal, degrees")
    p.add_argument("--from", dest="start", type=_latlon, metavar="LAT,LON",
                   help="start, degrees (default: the vessel's fused position)")
    p.add_argument("--lambda", dest="lam", type=_lambda, metavar="L",
                   help="FM* heuristic weight in [0, 1] (default: the planner's)")
    p.add_argument("--geojson", type=Path, metavar="FILE", help="also write the path as GeoJSON")
    p.add_argument("--gpx", type=Path, metavar="FILE", help="also write the path as a GPX route")
    p.add_argument("--json", action="store_true", help="print the plan_path message as JSON")
    p.add_argument("--no-waypoints", action="store_true", help="print the summary only")
    p.add_argument("--timeout", type=connect.seconds(0, above=True), default=10.0, metavar="S",
                   help="seconds to wait for the planner (default 10)")


def _plan(a: argparse.Namespace, settings: connect.ShoreSettings, session: zenoh.Session,
          stop: SignalStop) -> int:
    request = planfmt.plan_request(a.to, a.start, a.lam)
    t0 = time.monotonic()
    bus = Bus(session, settings.namespace)
    try:  # on a thread: the get blocks in Zenoh up to --timeout, deaf to signals
        path, error = call_until_stopped(lambda: query_plan(bus, request, a.timeout),
                                         stop.event, "plan-query")
    except Stopped:
        path = error = None
    finally:
        close_session(session)
    if stop.signum is not None:
        return stop.rc
    if path is None:
        if error is None:  # the timeout, or sooner: Zenoh ends a query nothing can answer
            sys.stderr.write(f"usv plan: no planner answered on {bus.key(PATH)} (after "
                             f"{time.monotonic() - t0:.1f} s of --timeout {a.timeout:g} s; is "
                             f"the planner running? namespace {settings.namespace or 'none'})\n")
            return EXIT_NO_ANSWER
        sys.stderr.write(f"usv plan: {error}\n")
        return EXIT_PLAN_ERROR
    sys.stdout.write((json.dumps(path, indent=2) if a.json
                      else planfmt.format_path(path, waypoints=not a.no_waypoints)) + "\n")
    if a.geojson:
        a.geojson.write_text(json.dumps(planfmt.path_geojson(path), indent=2) + "\n")
    if a.gpx:
        a.gpx.write_text(planfmt.path_gpx(path))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
