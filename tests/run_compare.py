"""What the tests that compare two runs share: a client that collects a namespace's outputs and
services' health, and a comparison of two message streams."""

from __future__ import annotations

import math
import threading
from typing import Any

from schemas.registry import CR, FUSED, HEALTH, PATH, RISK, TRUTH
from usv.bus import Bus

OUTPUTS = (FUSED, CR, PATH, RISK)
WALL_FIELDS = {PATH.key: "compute_ms"}  # measured compute time: the only non-reproducible field


class Seen:
    """Health per service and the outputs of one namespace, as another client sees them."""

    def __init__(self, session: Any, namespace: str = "") -> None:
        self.bus = Bus(session, namespace)
        self.lock = threading.Lock()
        self.health: dict[str, dict] = {}
        self.out: dict[str, list[dict]] = {t.key: [] for t in (*OUTPUTS, TRUTH)}
        self.bus.subscribe(HEALTH, self._on_health)
        for t in (*OUTPUTS, TRUTH):
            self.bus.subscribe(t, self._on_out)

    def _on_health(self, _t: Any, m: dict) -> None:
        with self.lock:
            self.health[m["service"]] = m

    def _on_out(self, t: Any, m: dict) -> None:
        with self.lock:
            self.out[t.key].append(m)

    def ready(self, *services: str) -> bool:
        h = self.health
        return (all(s in h and h[s]["state"] == "running" for s in services)
                and ("planner" not in services or "plans" in h["planner"]["details"])
                and ("monitor" not in services or bool(h["monitor"]["details"].get("file"))))

    def count(self, t: Any) -> int:
        with self.lock:
            return len(self.out[t.key])


def first_difference(msgs_a: list[dict], msgs_b: list[dict]) -> str | None:
    """None if equal up to 1e-9 (relative) in every number, else the first difference."""
    if len(msgs_a) != len(msgs_b):
        return f"{len(msgs_a)} vs {len(msgs_b)} messages"

    def same(a: Any, b: Any) -> bool:
        if isinstance(a, float) or isinstance(b, float):
            return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        if isinstance(a, list):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
        return a == b

    for i, (a, b) in enumerate(zip(msgs_a, msgs_b, strict=True)):
        if not same(a, b):
            return f"message {i} differs:\n{a}\n{b}"
    return None


def without_wall(key: str, msgs: list[dict]) -> list[dict]:
    drop = WALL_FIELDS.get(key)
    return [{k: v for k, v in m.items() if k != drop} for m in msgs]
