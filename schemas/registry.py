"""The key registry: every key expression of the system, the message it carries, its rate.

Nothing else in the code spells a key. Keys are relative to an optional vessel namespace that
``usv.bus.Bus`` prefixes, so several vessels can share one Zenoh network.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

_DIR = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Topic:
    """A key expression and the schema of what is published on it."""

    name: str  # short name used in logs and counters
    key: str  # key expression; ``{service}`` style fields are filled by ``key_for``
    schema: str  # file stem in schemas/
    rate_hz: float | None  # nominal rate in sensor time; None: on event
    logged: bool = True  # recorded by the monitor by default
    doc: str = ""

    def key_for(self, **fields: str) -> str:
        return self.key.format(**fields) if fields else self.key

    @property
    def pattern(self) -> str:
        """The key with every ``{field}`` replaced by ``*``: what a subscriber to all uses."""
        out, depth = [], 0
        for ch in self.key:
            if ch == "{":
                depth += 1
                out.append("*")
            elif ch == "}":
                depth -= 1
            elif depth == 0:
                out.append(ch)
        return "".join(out)


GPS = Topic("gps", "usv/sensors/gps", "gps_fix", 1.0, doc="GNSS position fix")
IMU = Topic("imu", "usv/sensors/imu", "imu_sample", 50.0, doc="accelerometer + gyro, body FRD")
COMPASS = Topic("compass", "usv/sensors/compass", "compass_heading", 10.0, doc="heading")
TRUTH = Topic("truth", "usv/sim/truth", "sim_truth", 10.0, doc="simulation ground truth")
FUSED = Topic("fused", "usv/nav/fused", "nav_fused", 10.0, doc="Kalman filter state")
CR = Topic("cr", "usv/nav/cr", "confidence_rate", 1.0, doc="confidence rate of the fused data")
PATH = Topic("path", "usv/plan/path", "plan_path", None, doc="planned trajectory; also queryable")
PLAN_REQUEST = Topic("plan_request", "usv/plan/path", "plan_request", None, False,
                     doc="payload of a query on usv/plan/path")
PLAN_ERROR = Topic("plan_error", "usv/plan/path", "plan_error", None, False,
                   doc="error reply to a query on usv/plan/path")
RISK = Topic("risk", "usv/plan/risk", "risk_assessment", None, doc="risk grade and alpha")
MAP = Topic("map", "usv/plan/map", "constrained_map", None, doc="constrained speed map, on change")
PROGRESS = Topic("progress", "usv/plan/progress", "plan_progress", 10.0,
                 doc="planner has decided up to this fused stamp (lockstep simulation)")
ALERTS = Topic("alerts", "usv/monitor/alerts", "monitor_alert", None, doc="monitor alerts")
HEALTH = Topic("health", "usv/health/{service}", "service_health", 1.0, doc="service heartbeat")

# Liveliness tokens, one per running service (not a message: no payload).
ALIVE = "usv/alive/{service}"

TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (GPS, IMU, COMPASS, TRUTH, FUSED, CR, PATH, PLAN_REQUEST, PLAN_ERROR, RISK, MAP,
              PROGRESS, ALERTS, HEALTH)
}
# The sensors' messages (the simulation's truth too): their stamps are the sensor time.
SENSORS: tuple[Topic, ...] = (GPS, IMU, COMPASS, TRUTH)
# What is published (as opposed to carried by queries only): the monitor records these.
PUBLISHED: tuple[Topic, ...] = (GPS, IMU, COMPASS, TRUTH, FUSED, CR, PATH, RISK, MAP, PROGRESS,
                                ALERTS, HEALTH)


def family(key: str, depth: int = 2) -> str:
    """The wildcard over the keys that share ``key``'s first ``depth`` chunks:
    ``family(FUSED.key) == "usv/nav/**"``, ``family(GPS.key, 1) == "usv/**"``."""
    return "/".join([*key.split("/")[:depth], "**"])


ALL_KEYS = family(GPS.key, 1)  # every key of the system


def schema_names() -> list[str]:
    return sorted(p.stem for p in _DIR.glob("*.json"))


@cache
def load_schema(name: str) -> dict:
    """The JSON Schema of message ``name`` (a file stem in schemas/)."""
    path = _DIR / f"{name}.json"
    if not path.is_file():
        raise KeyError(f"no schema named {name!r}")
    return json.loads(path.read_text())


def example(name: str) -> dict:
    """A fresh copy of message ``name``'s golden example (its schema's ``examples[0]``)."""
    return json.loads(json.dumps(load_schema(name)["examples"][0]))
