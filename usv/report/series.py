"""Pure extraction of what the report shows from a run's messages (no I/O, no plotting).

Input: messages as (message name, msg dict) in recorded order, e.g. ("fused", {...}).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from schemas.registry import PUBLISHED
from services.monitor.logfiles import RunStart
from usv.geo import GeoReference

# the recorded topics a report reads (registry names) and the Run series each fills
BUCKETS = {"fused": "fused", "truth": "truth", "cr": "cr", "risk": "risk", "path": "paths",
           "map": "maps", "alerts": "alerts"}
_KEY = {t.name: t.key for t in PUBLISHED}


@dataclass
class Run:
    fused: list[dict] = field(default_factory=list)
    truth: list[dict] = field(default_factory=list)
    cr: list[dict] = field(default_factory=list)
    risk: list[dict] = field(default_factory=list)
    paths: list[dict] = field(default_factory=list)
    maps: list[dict] = field(default_factory=list)
    alerts: list[dict] = field(default_factory=list)
    # the run's start by RunStart over all the recording's messages (the reader's); None:
    # over the series' own
    start_ns: int | None = None

    @classmethod
    def from_messages(cls, messages: Iterable[tuple[str, dict]]) -> Run:
        run = cls()
        for name, msg in messages:
            if name in BUCKETS:
                getattr(run, BUCKETS[name]).append(msg)
        for bucket in (run.fused, run.truth, run.cr, run.risk, run.paths, run.maps):
            bucket.sort(key=lambda m: m["stamp_ns"])
        return run

    @property
    def t0_ns(self) -> int:
        """The run's start (RunStart, as ``usv log summary`` counts); 0 without messages."""
        if self.start_ns is not None:
            return self.start_ns
        start = RunStart()
        for name, attr in BUCKETS.items():
            for m in getattr(self, attr):
                start.see(_KEY[name], m["stamp_ns"])
        return start.ns or 0


def seconds(msgs: list[dict], t0_ns: int) -> np.ndarray:
    return np.array([(m["stamp_ns"] - t0_ns) / 1e9 for m in msgs])


def track_cells(fused: list[dict]) -> np.ndarray:
    return np.array([m["cell_xy"] for m in fused]).reshape(-1, 2)


def true_cells(truth: list[dict], geo: GeoReference) -> np.ndarray:
    return np.array([geo.en_to_cell(m["east_m"], m["north_m"]) for m in truth]).reshape(-1, 2)


def maps_at(maps: list[dict], times_s: list[float], t0_ns: int) -> list[dict]:
    """The constrained map in force at each time (the latest published at or before it)."""
    out = []
    for t in times_s:
        before = [m for m in maps if (m["stamp_ns"] - t0_ns) / 1e9 <= t]
        if before and before[-1] not in out:
            out.append(before[-1])
    return out


def position_error_m(fused: list[dict], truth: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(fused stamps in ns, |fused - true| in metres), truth interpolated to each fused stamp."""
    if not fused or not truth:
        return np.array([]), np.array([])
    tt = np.array([m["stamp_ns"] for m in truth], dtype=np.float64)
    te = np.array([m["east_m"] for m in truth])
    tn = np.array([m["north_m"] for m in truth])
    fs = np.array([m["stamp_ns"] for m in fused], dtype=np.float64)
    inside = (fs >= tt[0]) & (fs <= tt[-1])
    fs = fs[inside]
    fe = np.array([m["east_m"] for m in fused])[inside]
    fn = np.array([m["north_m"] for m in fused])[inside]
    return fs, np.hypot(fe - np.interp(fs, tt, te), fn - np.interp(fs, tt, tn))


def cr_vs_error(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (CR %, true error m): each CR message with the fused error at or next after its
    stamp (fusion publishes a fix's fused state with the same stamp as its CR)."""
    ts, err = position_error_m(run.fused, run.truth)
    if not len(ts) or not run.cr:
        return np.array([]), np.array([])
    cr_t = np.array([m["stamp_ns"] for m in run.cr], dtype=np.float64)
    cr_v = np.array([m["cr_pct"] for m in run.cr])
    keep = (cr_t >= ts[0]) & (cr_t <= ts[-1])
    idx = np.clip(np.searchsorted(ts, cr_t[keep]), 0, len(ts) - 1)
    return cr_v[keep], err[idx]


def table_iv(paths: list[dict], every: int = 1, t0_ns: int = 0) -> list[dict]:
    """One row per replan (every ``every``-th), as the paper's Table IV; ``t_s`` from
    ``t0_ns`` (the run's start, as the timelines and maps count it)."""
    rows = []
    for i, p in enumerate(paths):
        if i % every:
            continue
        r = p["risk"]
        rows.append({"step": i + 1, "t_s": (p["stamp_ns"] - t0_ns) / 1e9, "reason": p["reason"],
                     "cr_pct": r["cr_pct"], "w_cr": r["w_cr"] if r["ra"] else None,
                     "min_dobs": r["min_dobs_cells"], "d_safe": r["d_safe_cells"],
                     "w_obs": r["w_obs"] if r["ra"] else None, "ra": r["ra"],
                     "alpha": r["alpha"], "length_m": p["length_m"]})
    return rows


def points_on_land(track: np.ndarray, free: np.ndarray) -> int:
    """Track points on an obstacle cell or off the map (0: the vessel stayed on water)."""
    if not len(track):
        return 0
    xi, yi = np.floor(track[:, 0]).astype(int), np.floor(track[:, 1]).astype(int)
    h, w = free.shape
    on_map = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    bad = ~on_map
    bad[on_map] |= free[yi[on_map], xi[on_map]] == 0
    return int(bad.sum())
