"""Shared by the monitor's process tests: start a real monitor on the test's router, publish
scripted messages with a real Zenoh client, read its files back."""

from __future__ import annotations

import copy
import json
import subprocess
from pathlib import Path
from typing import Any

import zenoh
from conftest import wait_until

from schemas.registry import ALERTS, HEALTH, Topic, load_schema
from services.monitor.logfiles import LogReader
from usv import procs
from usv.codec import decode, encode


def example(topic: Topic, i: int = 0) -> dict[str, Any]:
    """The schema's golden example with stamp and one number varied by ``i``."""
    m = copy.deepcopy(load_schema(topic.schema)["examples"][0])
    m["stamp_ns"] = m["stamp_ns"] + i * 10_000_000
    for k, v in m.items():
        if isinstance(v, float) and k not in ("lat_deg", "lon_deg", "center_lat", "center_lon"):
            m[k] = v + i * 1e-3 if k != "cr_pct" else max(0.0, min(100.0, v - i * 1e-3))
            break
    return m


def spawn_monitor(endpoint: str, tmp: Path, *extra: str, name: str = "monitor"
                  ) -> tuple[subprocess.Popen, Path]:
    log_dir = tmp / "logs"
    p = procs.spawn_service("monitor", endpoint, extra=["--log-dir", str(log_dir), *extra],
                            log=tmp / f"{name}.log")
    return p, log_dir


class Watcher:
    """Monitor health and alerts as seen by another client."""

    def __init__(self, session: zenoh.Session) -> None:
        self.health: dict[str, Any] | None = None
        self.heard = 0  # health messages so far
        self.alerts: list[dict[str, Any]] = []
        self._subs = [
            session.declare_subscriber(HEALTH.key_for(service="monitor"), self._on_health),
            session.declare_subscriber(ALERTS.key, self._on_alert)]

    def _on_health(self, s: zenoh.Sample) -> None:
        self.health = decode(HEALTH.schema, s.payload.to_bytes())
        self.heard += 1

    def _on_alert(self, s: zenoh.Sample) -> None:
        self.alerts.append(decode(ALERTS.schema, s.payload.to_bytes()))

    def drained_since(self, heard: int) -> bool:
        """A health message after the ``heard``-th says the monitor's queue is empty: what came
        before it has been handled in full (a stop now writes nothing raw)."""
        return self.heard > heard and self.health is not None \
            and self.health["details"]["queue"] == 0

    def ready(self) -> bool:
        return bool(self.health and self.health["details"].get("file"))


def publishers(session: zenoh.Session, topics: list[Topic]) -> dict[str, zenoh.Publisher]:
    pubs = {t.name: session.declare_publisher(
        t.key, congestion_control=zenoh.CongestionControl.BLOCK) for t in topics}
    assert wait_until(lambda: all(p.matching_status.matching for p in pubs.values()), 10)
    return pubs


def put(pub: zenoh.Publisher, topic: Topic, msg: dict[str, Any]) -> None:
    pub.put(encode(topic.schema, msg))


def read_all(log_dir: Path) -> tuple[list[Any], list[LogReader]]:
    records, readers = [], []
    for path in sorted(log_dir.glob("*.mcap")):
        r = LogReader(path)
        records += list(r.records())
        readers.append(r)
    return records, readers


def as_json(rec: Any) -> Any:
    return json.loads(rec.data)


def log_tail(path: Path, lines: int = 40) -> str:
    """The end of a service's log, for an assertion's message (a stuck exit dumps its stacks
    there)."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError as exc:
        return f"(no log: {exc})"
