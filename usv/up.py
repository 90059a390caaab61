"""``usv up``: a whole vessel on this machine, simulated by default (a settings file's
``[sensors]`` table can name a real receiver's driver instead: docs/sensors.md).

Starts a Zenoh router on loopback and the four services as processes connected to it, shows a
live status line (vessel position, CR, risk grade, age of the last plan, messages/s), and stops
everything on Ctrl-C or SIGTERM. Each service's output goes to ``--log-dir``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from schemas.registry import ALL_KEYS, CR, FUSED, PATH, RISK, TRUTH
from usv import procs
from usv import settings as settings_mod
from usv.bus import Bus
from usv.entry import seconds, setup_logging
from usv.session import (
    ZenohSettings,
    close_session,
    exit_process,
    namespace_error,
    open_session,
)
from usv.signals import stop_on_signals

SERVICES = settings_mod.SERVICES


class Status:
    """What the status line shows, fed from Zenoh callbacks."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.fused: dict | None = None
        self.cr: dict | None = None
        self.risk: dict | None = None
        self.path: dict | None = None
        self.truth: dict | None = None
        self.samples = 0

    def on(self, topic: Any, msg: dict) -> None:
        with self.lock:
            setattr(self, topic.name, msg)

    def count(self, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.samples += 1

    def line(self, rate: float) -> str:
        with self.lock:
            f, cr, risk, path = self.fused, self.cr, self.risk, self.path
        parts = []
        if f:
            parts.append(f"t={f['stamp_ns'] / 1e9:7.1f}s pos {f['lat_deg']:.5f},{f['lon_deg']:.5f} "
                         f"cell ({f['cell_xy'][0]:.0f},{f['cell_xy'][1]:.0f}) "
                         f"{f['speed_mps']:.1f} m/s")
        else:
            parts.append("waiting for fused position")
        parts.append(f"CR {cr['cr_pct']:5.1f}%" if cr else "CR   -  ")
        parts.append(f"RA {risk['ra']} a={risk['alpha']:.3f}" if risk else "RA -")
        if path and f:
            age_s = (f["stamp_ns"] - path["stamp_ns"]) / 1e9
            parts.append(f"plan #{path['plan_id']} age {age_s:.0f}s")
        else:
            parts.append("no plan")
        parts.append(f"{rate:6.0f} msg/s")
        return " | ".join(parts)


def _settings_classes() -> list[type]:
    """Every service's settings class (each services/<name>/settings.py holds one)."""
    out = []
    for name in SERVICES:
        mod = importlib.import_module(f"services.{name}.settings")
        out += [c for c in vars(mod).values() if isinstance(c, type) and
                c.__module__ == mod.__name__ and c.__name__.endswith("Settings")]
    return out


def _log_size(path: Path) -> int:
    return path.stat().st_size if path.exists() else 0


def _last_line(path: Path, start: int = 0) -> str:
    """The last non-empty line a service wrote to its log from byte ``start`` on (this run's
    part: logs are appended to; its error, when it exited at start)."""
    try:
        with path.open("rb") as f:
            f.seek(max(f.seek(0, 2) - 4096, start))
            lines = [ln for ln in f.read().decode(errors="replace").splitlines() if ln.strip()]
    except OSError as exc:
        return f"(no log: {exc.strerror})"
    return lines[-1].strip() if lines else "(nothing logged this run)"


def _port(text: str) -> int:
    """A TCP port for the router: 0 (any) is refused too, usv up must know where it listens."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 1 to 65535, got {port}")
    return port


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="usv up", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", type=_port, default=7447, help="router port on 127.0.0.1")
    p.add_argument("--settings", "--scenario", metavar="FILE",
                   help="TOML file with a table per service, e.g. scenarios/*.toml")
    p.add_argument("--namespace", default="", help="key prefix of this vessel")
    p.add_argument("--log-dir", default="logs", help="service output and recordings")
    p.add_argument("--duration", type=seconds(0, above=True), default=None, metavar="S",
                   help="stop by itself after S wall seconds")
    p.add_argument("--stop-at-goal", action="store_true",
                   help="stop when the simulated vessel has arrived (headless runs)")
    p.add_argument("--only", default=",".join(SERVICES), help="services to start, comma-separated")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument("--free-running", action="store_true",
                   help="do not run the simulated vessel in lockstep with the other services "
                        "(a plan is then applied when it arrives: runs are not reproducible)")
    args = p.parse_args(argv)
    # checked before anything starts: an unknown name was a KeyError traceback with the router
    # and the services before it already running (each named once: one process a service)
    only = list(dict.fromkeys(s.strip() for s in args.only.split(",") if s.strip()))
    if not only:  # a router alone, "running" with no vessel
        p.error(f"--only: name at least one service ({', '.join(SERVICES)})")
    if bad := [n for n in only if n not in SERVICES]:
        p.error(f"--only: no service {', '.join(map(repr, bad))} (services: "
                f"{', '.join(SERVICES)})")
    if why := namespace_error(args.namespace.strip("/")):  # each service would exit 2
        p.error(f"--namespace {args.namespace!r} is not a key prefix: {why}")
    setup_logging("WARNING")

    log_dir = Path(args.log_dir).resolve()
    log_dir.mkdir(parents=True, exist_ok=True)
    endpoint = procs.loopback_endpoint(args.port)
    extra: list[str] = []
    if args.settings:
        try:
            unknown = settings_mod.unknown_vessel_keys(args.settings, _settings_classes())
        except (OSError, ValueError) as exc:  # missing file, bad TOML
            print(f"usv up: {args.settings}: {exc}", file=sys.stderr)
            return 2
        if unknown:
            print(f"usv up: {args.settings}: [vessel] has {', '.join(map(repr, unknown))}, which "
                  "no service has (a typo?)", file=sys.stderr)
            return 2
        # the file the check read, wherever the services run
        extra += ["--settings", str(settings_mod.settings_path(args.settings).resolve())]
    if args.namespace:
        extra += ["--namespace", args.namespace]
    env = {"USV_MONITOR_LOG_DIR": str(log_dir)}  # where the monitor records; the children
    # stop if this process is killed (procs.spawn)
    if not args.free_running and "USV_SENSORS_LOCKSTEP_WITH" not in os.environ:
        # the simulated vessel starts when the others are alive and keeps pace with the planner
        env["USV_SENSORS_LOCKSTEP_WITH"] = ",".join(n for n in only if n != "sensors")

    if procs.port_in_use(args.port):  # else our services would join whatever listens there
        print(f"usv up: 127.0.0.1:{args.port} is in use (another vessel or router?); stop it "
              "or pick --port", file=sys.stderr)
        return 2
    stop = threading.Event()
    stop_on_signals(stop, (signal.SIGTERM, signal.SIGINT, signal.SIGHUP))  # HUP: terminal closed

    children: list[tuple[str, Any]] = []
    router_log = _log_size(log_dir / "router.log")
    router = procs.spawn_router(args.port, log=log_dir / "router.log", env=env)
    children.append(("router", router))
    rc = 0
    started = False  # the router is up and the services were started: a vessel to stop
    try:
        try:
            up = procs.wait_for_port(args.port, stop=stop, proc=router)
            why = "" if up or router.poll() is None else (  # e.g. the port taken meanwhile
                f"the router exited: {_last_line(log_dir / 'router.log', router_log)}")
        except TimeoutError as exc:  # alive but not listening: a router stuck at its start
            up, why = False, str(exc)
        if up:
            started = True
            rc = _run(args, only, endpoint, extra, env, log_dir, children, stop,
                      {"router": router_log})
        elif why:
            print(f"usv up: the router failed to start, no service was started\nusv up: {why}",
                  file=sys.stderr, flush=True)
            rc = 1
    finally:
        # services first, the router last: what they publish while stopping still reaches
        # the monitor
        procs.stop_all([pr for name, pr in children if name != "router"])
        procs.stop(router)
        if started:  # not for a router that never came up
            print("\nvessel stopped", flush=True)
        elif not rc:
            print("usv up: stopped before the router was up", flush=True)
    return exit_process(rc)


def _run(args: argparse.Namespace, only: list[str], endpoint: str, extra: list[str],
         env: dict[str, str], log_dir: Path, children: list[tuple[str, Any]],
         stop: threading.Event, log_start: dict[str, int]) -> int:
    """Start the services (into ``children``) and show the status line until stopped, the
    duration is over, the vessel arrived (--stop-at-goal) or a process exited (1)."""
    for name in only:
        log = log_dir / f"{name}.log"
        log_start[name] = _log_size(log)  # _last_line reads only what this run wrote
        children.append((name, procs.spawn_service(name, endpoint, extra=extra, env=env,
                                                   log=log)))
    session = open_session(ZenohSettings(connect=[endpoint], namespace=args.namespace))
    try:
        bus = Bus(session, args.namespace, "up")
        status = Status()
        for topic in (FUSED, CR, RISK, PATH, TRUTH):
            bus.subscribe(topic, status.on)
        counter = session.declare_subscriber(bus.key(ALL_KEYS), status.count)
        print(f"vessel up: router {endpoint}, logs in {log_dir}; Ctrl-C stops", flush=True)
        t_end = time.monotonic() + args.duration if args.duration else float("inf")
        last_n, last_t = 0, time.monotonic()
        tty = sys.stdout.isatty()
        rc = 0
        while not stop.wait(1.0) and time.monotonic() < t_end:
            if args.stop_at_goal and status.truth and status.truth["state"] == "arrived":
                print(f"\narrived at t={status.truth['stamp_ns'] / 1e9:.1f} s", flush=True)
                break
            dead = [n for n, pr in children if pr.poll() is not None]
            if dead:
                print(f"\nexited: {', '.join(dead)} (see {log_dir})", flush=True)
                for n in dead:  # most often a setting refused at start: say which
                    print(f"  {n}: {_last_line(log_dir / f'{n}.log', log_start[n])}",
                          flush=True)
                rc = 1
                break
            now = time.monotonic()
            rate = (status.samples - last_n) / (now - last_t)
            last_n, last_t = status.samples, now
            if not args.quiet:
                line = status.line(rate)
                print(("\r" + line[:160].ljust(160)) if tty else line, end="" if tty else "\n",
                      flush=True)
        counter.undeclare()
        bus.close()
        return rc
    finally:
        close_session(session)
