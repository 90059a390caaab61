"""Compose smoke test: the whole vessel in containers, seen from the host like a shore tool.

    python tests/compose/smoke.py [--offline] [--keep]      (from the repository root)

1. build the image (``--offline``: with docker/compose.offline.yaml, after
   docker/build-offline-base.sh and docker/download-wheels.sh; docker/ci.sh runs all three);
2. ``up`` under a project name of its own, the router published on a free 127.0.0.1 port;
3. a Zenoh client on the host, through that port only, sees every key of
   schemas/registry.PUBLISHED (health from each of the four services) within a minute,
   every payload valid against its schema, and the four liveliness tokens;
4. SIGKILL of the planner container's process (a crash; run as root): the restart policy
   brings it back (restart count up, a new process), it publishes health again and plans
   again (a new usv/plan/path); the monitor reports the loss (an alert on usv/monitor/alerts);
   then the same for the router: it comes back and every service and the host rejoin it;
5. the vessel arrives at its goal on the default map (the simulation at ``--speed-factor``,
   default 10 times real time; the sensors' health says ``vessel_state: arrived``);
6. ``stop`` (SIGTERM): every container exits 0; ``down``; the MCAP files in the logs volume
   read back with the mcap reader, finished (with a summary), with messages on every key seen
   in 3;
7. real sensors swapped in (docker/compose.nmea-udp.yaml): NMEA sentences sent from the host
   to the published UDP port come out of the router port as valid usv/sensors/gps fixes.

Prints one PASS/FAIL line per check and a closing ``N passed, M failed``; exits 1 on any failure.
Everything is removed at the end (containers, network, volume) unless ``--keep``. Traffic stays
on the project's Docker network and on loopback.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from schemas.registry import ALERTS, GPS, HEALTH, PATH, PUBLISHED, Topic  # noqa: E402
from usv.bus import Bus  # noqa: E402
from usv.procs import wait_until as wait  # noqa: E402
from usv.session import ZenohSettings, open_session  # noqa: E402

SERVICES = ("sensors", "fusion", "planner", "monitor")
FLOW_TIMEOUT_S = 60.0  # the issue: every key flowing within a minute of `up`
RESTART_TIMEOUT_S = 60.0


def compose_command() -> list[str]:
    """``docker compose`` (v2) if the plugin is there, else the standalone ``docker-compose``."""
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    raise SystemExit("smoke: no Docker Compose (neither `docker compose` nor `docker-compose`)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def expected_keys() -> list[str]:
    """Every published key, derived from the registry: health once per service."""
    keys = []
    for t in PUBLISHED:
        if t is HEALTH:
            keys += [t.key_for(service=s) for s in SERVICES]
        else:
            keys.append(t.key)
    return keys


class Checks:
    def __init__(self) -> None:
        self.passed = 0
        self.failed: list[str] = []
        self.t0 = time.monotonic()

    def check(self, ok: bool, what: str, detail: str = "") -> bool:
        stamp = f"[{time.monotonic() - self.t0:6.1f}s]"
        print(f"{stamp} {'PASS' if ok else 'FAIL'} {what}" + (f": {detail}" if detail else ""),
              flush=True)
        if ok:
            self.passed += 1
        else:
            self.failed.append(what)
        return ok

    def note(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.1f}s]      {text}", flush=True)


class Watcher:
    """Host-side client: every valid message per key, with its receive time."""

    def __init__(self, session: zenoh.Session) -> None:
        self.bus = Bus(session, "", "smoke")
        self.lock = threading.Lock()
        self.first: dict[str, float] = {}
        self.count: Counter[str] = Counter()
        self.last: dict[str, tuple[float, dict]] = {}
        self.history: dict[str, list[tuple[float, dict]]] = {ALERTS.key: [], PATH.key: []}
        for topic in PUBLISHED:
            self.bus.subscribe(topic, self._handler(topic))

    def _handler(self, topic: Topic):
        def on(_t: Topic, msg: dict) -> None:
            key = topic.key_for(service=msg["service"]) if topic is HEALTH else topic.key
            now = time.monotonic()
            with self.lock:
                self.first.setdefault(key, now)
                self.count[key] += 1
                self.last[key] = (now, msg)
                if key in self.history:
                    self.history[key].append((now, msg))
        return on

    def seen(self) -> set[str]:
        with self.lock:
            return set(self.first)

    def since(self, key: str, t: float) -> list[tuple[float, dict]]:
        """(receive time, message) of every message on ``key`` received after ``t``."""
        with self.lock:
            return [(ts, m) for (ts, m) in self.history.get(key, []) if ts > t]

    def latest(self, key: str) -> tuple[float, dict] | None:
        with self.lock:
            return self.last.get(key)




class Compose:
    def __init__(self, project: str, files: list[str], env: dict[str, str]) -> None:
        self.base = [*compose_command(), "--project-name", project,
                     *[a for f in files for a in ("-f", f)]]
        self.project = project
        self.env = {**os.environ, **env}

    def run(self, *args: str, check: bool = True, capture: bool = False,
            timeout: float = 900) -> subprocess.CompletedProcess:
        return subprocess.run([*self.base, *args], cwd=ROOT, env=self.env, check=check,
                              text=True, timeout=timeout,
                              capture_output=capture, stdin=subprocess.DEVNULL)

    def container(self, service: str) -> str:
        return self.run("ps", "-q", service, capture=True).stdout.strip()


def inspect(container: str) -> dict:
    out = subprocess.run(["docker", "inspect", container], capture_output=True, text=True,
                         check=True).stdout
    return json.loads(out)[0]


def connect(endpoint: str, timeout: float) -> zenoh.Session:
    """Open a client session once the router behind the published port answers."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return open_session(ZenohSettings(connect=[endpoint]))
        except Exception as exc:  # docker-proxy accepts before the router listens
            if time.monotonic() > deadline:
                raise TimeoutError(f"no Zenoh router at {endpoint}: {exc}") from exc
            time.sleep(1.0)


def read_volume(volume: str, image: str, dest: Path) -> list[Path]:
    """Copy the logs volume's files to ``dest`` through a stopped container."""
    cid = subprocess.run(["docker", "create", "-v", f"{volume}:/logs:ro", image],
                         capture_output=True, text=True, check=True).stdout.strip()
    try:
        subprocess.run(["docker", "cp", f"{cid}:/logs/.", str(dest)], check=True,
                       capture_output=True)
    finally:
        subprocess.run(["docker", "rm", cid], capture_output=True)
    return sorted(dest.rglob("*.mcap"))


def mcap_counts(files: list[Path]) -> tuple[Counter[str], list[str], list[str]]:
    """Messages per channel topic; files that failed to read; files without a summary (not
    finished: a SIGTERM must let the monitor write the summary and footer)."""
    counts: Counter[str] = Counter()
    errors, unfinished = [], []
    for f in files:
        try:
            with open(f, "rb") as fh:
                reader = make_reader(fh)
                if reader.get_summary() is None:
                    unfinished.append(f.name)
                for _schema, channel, _msg in reader.iter_messages():
                    counts[channel.topic] += 1
        except Exception as exc:  # a truncated or corrupt file: report which
            errors.append(f"{f.name}: {exc!r}")
    return counts, errors, unfinished


def nmea(body: str) -> bytes:
    """One NMEA 0183 sentence with its checksum and CRLF."""
    check = 0
    for ch in body.encode():
        check ^= ch
    return f"${body}*{check:02X}\r\n".encode()


def nmea_fix(t: float, lat: float, lon: float) -> bytes:
    """RMC + GGA for UTC time ``t`` (epoch seconds) at ``lat``, ``lon`` (north, west)."""
    tm = time.gmtime(t)
    hms = time.strftime("%H%M%S", tm) + f".{int(t * 100) % 100:02d}"
    la = f"{int(lat):02d}{(lat % 1) * 60:07.4f}"
    lo = f"{int(-lon):03d}{(-lon % 1) * 60:07.4f}"
    return (nmea(f"GPRMC,{hms},A,{la},N,{lo},W,0.5,90.0,{time.strftime('%d%m%y', tm)},,,A")
            + nmea(f"GPGGA,{hms},{la},N,{lo},W,1,09,0.9,12.0,M,50.0,M,,"))


def nmea_phase(checks: Checks, project: str, image: str) -> None:
    """Real sensors over UDP (docker/compose.nmea-udp.yaml): sentences sent from the host to
    the published UDP port come out as usv/sensors/gps at the published router port."""
    port, udp_port = free_port(), free_port()
    compose = Compose(project, ["compose.yaml", "docker/compose.nmea-udp.yaml"],
                      {"USV_ROUTER_PUBLISH": f"127.0.0.1:{port}", "USV_IMAGE": image,
                       "USV_NMEA_UDP_PUBLISH": f"127.0.0.1:{udp_port}"})
    compose.run("up", "--detach", "router", "sensors", capture=True)
    session = connect(f"tcp/127.0.0.1:{port}", FLOW_TIMEOUT_S)
    try:
        fixes: list[dict] = []
        bus = Bus(session, "", "smoke")
        bus.subscribe(GPS, lambda _t, m: fixes.append(m))
        lat, lon = 50.3601, -4.1425  # Plymouth Sound
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
            t_end = time.monotonic() + FLOW_TIMEOUT_S
            while time.monotonic() < t_end and len(fixes) < 3:
                udp.sendto(nmea_fix(time.time(), lat, lon), ("127.0.0.1", udp_port))
                time.sleep(0.5)
        ok = bool(fixes) and all(abs(f["lat_deg"] - lat) < 1e-5 and abs(f["lon_deg"] - lon) < 1e-5
                                 for f in fixes)
        checks.check(ok, "NMEA over UDP (compose.nmea-udp.yaml) reaches usv/sensors/gps",
                     f"{len(fixes)} fixes" + (f", first at {fixes[0]['lat_deg']:.5f}, "
                                              f"{fixes[0]['lon_deg']:.5f}" if fixes else ""))
        rejected = bus.stats.snapshot().get("rejected", {})
        checks.check(not rejected, "NMEA fixes valid against the gps_fix schema", str(rejected))
        bus.close()
    finally:
        session.close()
        compose.run("down", capture=True, check=False)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--offline", action="store_true",
                   help="build with docker/compose.offline.yaml (local base image and wheels)")
    p.add_argument("--no-build", action="store_true", help="use the image as it is")
    p.add_argument("--keep", action="store_true", help="leave containers and volume behind")
    p.add_argument("--no-nmea", action="store_true", help="skip the NMEA-over-UDP check")
    # 10: at 20 on this 2-core machine fusion falls behind (hundreds of `stale` alerts).
    p.add_argument("--speed-factor", type=float, default=10.0,
                   help="simulation speed (USV_SENSORS_SPEED_FACTOR); default 10")
    p.add_argument("--goal-timeout", type=float, default=400.0, metavar="S",
                   help="wall seconds to wait for the vessel to arrive; 0 skips that check")
    args = p.parse_args(argv)

    port = free_port()
    project = f"usvsmoke{os.getpid()}"
    image = os.environ.get("USV_IMAGE", "usv-ng:latest")
    files = ["compose.yaml"] + (["docker/compose.offline.yaml"] if args.offline else [])
    compose = Compose(project, files, {"USV_ROUTER_PUBLISH": f"127.0.0.1:{port}",
                                       "USV_IMAGE": image,
                                       "USV_SENSORS_SPEED_FACTOR": f"{args.speed_factor:g}"})
    checks = Checks()
    endpoint = f"tcp/127.0.0.1:{port}"
    print(f"smoke: {' '.join(compose.base)}; router published on {endpoint}", flush=True)
    session = None
    logs = ""
    try:
        if not args.no_build:
            t = time.monotonic()
            compose.run("build", capture=True)
            checks.note(f"image built in {time.monotonic() - t:.0f} s")

        # --- up: every key flows to a client on the host within a minute
        t_up = time.monotonic()
        compose.run("up", "--detach", capture=True)
        session = connect(endpoint, FLOW_TIMEOUT_S)
        watcher = Watcher(session)
        want = expected_keys()
        wait(lambda: set(want) <= watcher.seen(), FLOW_TIMEOUT_S - (time.monotonic() - t_up))
        seen = watcher.seen()
        for key in want:
            if key in seen:
                checks.check(True, f"flowing {key}",
                             f"first after {watcher.first[key] - t_up:.1f} s of up")
            elif key != ALERTS.key:  # alerts are events: checked again after the kill
                checks.check(False, f"flowing {key}", f"nothing within {FLOW_TIMEOUT_S:.0f} s")
        alive = watcher.bus.alive_services(timeout=2.0)
        checks.check(set(SERVICES) <= set(alive), "liveliness tokens of the four services",
                     ", ".join(alive) or "none")
        for name in ("router", *SERVICES):
            state = inspect(compose.container(name))["State"]
            health = state.get("Health", {}).get("Status", "none")
            if health == "starting":
                wait(lambda n=name: inspect(compose.container(n))["State"]["Health"]["Status"]
                     != "starting", 40, 1.0)
                health = inspect(compose.container(name))["State"]["Health"]["Status"]
            checks.check(state["Running"] and health == "healthy", f"{name} container healthy",
                         health)
        rejected = watcher.bus.stats.snapshot().get("rejected", {})
        checks.check(not rejected, "every payload valid against its schema", str(rejected or ""))

        # --- the planner is killed and comes back by the restart policy, and plans again
        # SIGKILL of the container's main process from the host, as the OOM killer or a crash
        # would end it. (`docker kill` would not do: Docker takes it as a manual stop and
        # suppresses the restart policy.)
        cid = compose.container("planner")
        before = inspect(cid)
        t_kill = time.monotonic()
        try:
            os.kill(before["State"]["Pid"], signal.SIGKILL)
        except PermissionError as exc:
            raise SystemExit("smoke: killing the planner's process needs root (sudo)") from exc
        checks.note(f"SIGKILL to the planner's process (pid {before['State']['Pid']} on the "
                    f"host, container {cid[:12]})")

        def restarted() -> bool:
            st = inspect(cid)
            return st["RestartCount"] > before["RestartCount"] and st["State"]["Running"]

        checks.check(wait(restarted, RESTART_TIMEOUT_S), "planner restarted by its policy",
                     f"restart count {inspect(cid)['RestartCount']}, "
                     f"pid {before['State']['Pid']} -> {inspect(cid)['State']['Pid']}")
        health_key = HEALTH.key_for(service="planner")

        def fresh_health() -> bool:
            last = watcher.latest(health_key)
            return bool(last and last[0] > t_kill
                        and last[1]["uptime_s"] < time.monotonic() - t_kill)

        checks.check(wait(fresh_health, RESTART_TIMEOUT_S), "restarted planner publishes health",
                     "a new process (uptime shorter than the time since the kill)")
        # A killed process sends nothing: a path received after the kill (plus what was in
        # flight) comes from the new planner.
        def new_plans() -> list[tuple[float, dict]]:
            return watcher.since(PATH.key, t_kill + 0.5)

        ok = wait(lambda: bool(new_plans()), RESTART_TIMEOUT_S)
        checks.check(ok, "restarted planner plans again (a new usv/plan/path)",
                     f"plan_id {new_plans()[0][1].get('plan_id')}, "
                     f"{new_plans()[0][0] - t_kill:.1f} s after the kill" if ok else
                     f"no path within {RESTART_TIMEOUT_S:.0f} s of the kill")

        def alerts() -> list[dict]:
            return [m for _ts, m in watcher.since(ALERTS.key, t_kill)]

        wait(lambda: any(a["kind"] == "service_lost" for a in alerts()), 15)
        kinds = sorted({a["kind"] for a in alerts()})
        checks.check(any(a["kind"] == "service_lost" for a in alerts()),
                     "monitor alerts the planner's loss (service_lost)",
                     ", ".join(kinds) or "no alert after the kill")
        checks.check(ALERTS.key in watcher.seen(), f"flowing {ALERTS.key}",
                     f"{watcher.count[ALERTS.key]} alerts")
        # --- the router crashes too: it comes back, and every service and the host rejoin it
        rid = compose.container("router")
        r_before = inspect(rid)
        t_rkill = time.monotonic()
        os.kill(r_before["State"]["Pid"], signal.SIGKILL)
        checks.note(f"SIGKILL to the router's process (pid {r_before['State']['Pid']})")

        def rejoined() -> list[str]:
            out = []
            for name in SERVICES:
                last = watcher.latest(HEALTH.key_for(service=name))
                if last and last[0] > t_rkill + 0.5:
                    out.append(name)
            return out

        ok = wait(lambda: len(rejoined()) == len(SERVICES), RESTART_TIMEOUT_S)
        checks.check(ok and inspect(rid)["RestartCount"] > r_before["RestartCount"],
                     "router restarted; every service and the host client rejoin it",
                     f"health again from {', '.join(rejoined()) or 'none'} "
                     f"{time.monotonic() - t_rkill:.1f} s after the kill")

        # --- the vessel reaches its goal on the default map (sensors' health: vessel_state)
        if args.goal_timeout > 0:
            sensors_key = HEALTH.key_for(service="sensors")

            def sim_details() -> dict:
                last = watcher.latest(sensors_key)
                return (last[1].get("details") or {}) if last else {}

            t_goal = time.monotonic()
            arrived = wait(lambda: sim_details().get("vessel_state") == "arrived",
                           args.goal_timeout, 1.0)
            d = sim_details()
            checks.check(arrived, "vessel arrives at the goal on the default map",
                         f"vessel_state {d.get('vessel_state')}, "
                         f"{d.get('goal_distance_m') or 0:.1f} m from the goal at sim time "
                         f"{d.get('sim_time_s') or 0:.0f} s, after {d.get('plans')} plans; "
                         f"{time.monotonic() - t_goal:.0f} s waited")

        kinds_all = Counter(m["kind"] for _ts, m in watcher.since(ALERTS.key, 0.0))
        checks.note("alerts by kind: "
                    + ", ".join(f"{k} {n}" for k, n in sorted(kinds_all.items())))
        seen = watcher.seen()
        counts = ", ".join(f"{k.split('/', 1)[1]} {watcher.count[k]}" for k in sorted(seen))
        checks.note(f"messages seen on the host: {counts}")
        watcher.bus.close()
        session.close()
        session = None

        # --- down; the recordings in the volume read back
        logs = compose.run("logs", "--no-color", "--tail", "40", capture=True, check=False).stdout
        ids = {name: compose.container(name) for name in ("router", *SERVICES)}
        t = time.monotonic()
        compose.run("stop", capture=True)  # SIGTERM to every container, as `down` sends
        stop_s = time.monotonic() - t
        codes = {name: inspect(c)["State"]["ExitCode"] for name, c in ids.items()}
        checks.check(all(v == 0 for v in codes.values()),
                     "every container exits 0 on SIGTERM (compose stop)",
                     f"{', '.join(f'{n} {c}' for n, c in codes.items())}; {stop_s:.1f} s")
        stuck = [n for n, c in codes.items() if c != 0]
        if stuck:  # their stacks (usv/runtime.py dumps them 1.9 s into a hung stop) say where
            logs += "\n---- after the stop ----\n" + compose.run(
                "logs", "--no-color", "--tail", "120", *stuck, capture=True, check=False).stdout
        compose.run("down", capture=True)
        volumes = subprocess.run(
            ["docker", "volume", "ls", "-q", "--filter",
             f"label=com.docker.compose.project={project}"],
            capture_output=True, text=True, check=True).stdout.split()
        checks.check(len(volumes) == 1, "logs volume kept by down", " ".join(volumes))
        if volumes:
            with tempfile.TemporaryDirectory() as tmp:
                files_ = read_volume(volumes[0], image, Path(tmp))
                checks.check(bool(files_), "MCAP file in the logs volume",
                             ", ".join(f.name for f in files_) or "none")
                counts_, errors, unfinished = mcap_counts(files_)
                checks.check(not errors and sum(counts_.values()) > 0,
                             "MCAP reads back with the mcap reader",
                             "; ".join(errors) or f"{sum(counts_.values())} messages")
                checks.check(bool(files_) and not unfinished,
                             "MCAP files finished (summary written on SIGTERM)",
                             ", ".join(unfinished) or f"{len(files_)} file(s)")
                missing = sorted(k for k in seen if counts_[k] == 0)
                checks.check(not missing, "MCAP holds every key seen on the host",
                             "missing " + ", ".join(missing) if missing else
                             f"{len(seen)} keys")

        # --- real sensors swapped in: the NMEA driver on a published UDP port
        if not args.no_nmea:
            nmea_phase(checks, project, image)
    except subprocess.CalledProcessError as exc:
        checks.check(False, "compose step", f"{exc}\n{(exc.stdout or '')[-3000:]}"
                     f"{(exc.stderr or '')[-3000:]}")
    except (subprocess.TimeoutExpired, TimeoutError) as exc:
        checks.check(False, "compose step", str(exc))
    finally:
        if session is not None:
            session.close()
        if checks.failed:
            if not logs:
                logs = compose.run("logs", "--no-color", "--tail", "40", capture=True,
                                   check=False).stdout
            print("---- last lines of the containers' logs ----\n" + logs, flush=True)
        if not args.keep:
            compose.run("down", "--volumes", "--remove-orphans", check=False, capture=True)
    print(f"smoke: {checks.passed} passed, {len(checks.failed)} failed", flush=True)
    return 1 if checks.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
