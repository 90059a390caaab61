"""Shared by the planner benchmarks: the charts, the two routes, the scikit-fmm baseline pipeline.

Routes on every chart (both from the paper's Table III start (141, 113) and goal (212, 453) on
plymouth_500):
- ``paper``: the same places by latitude/longitude (the same passage past Drake's Island; on
  the larger charts a small part of the map).
- ``scaled``: the same fractions of the map's width and height, moved to the nearest water
  cell if on land (on plymouth_500 identical to ``paper``; on the larger charts a route across
  most of the map: the harder case).
"""

from __future__ import annotations

import math
import os
import statistics
import time
from pathlib import Path

import numpy as np
import skfmm

from services.planner import constrained_map as cm
from services.planner import descent
from usv import chart as chart_mod

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("USV_SHARED_DIR") or ROOT.parent / "shared")
PLYMOUTH = SHARED / "data" / "plymouth"
SIZES = (500, 1500, 4000)
PAPER_START, PAPER_GOAL = (141, 113), (212, 453)
OUT = ROOT / "bench" / "out"


def chart_path(size: int) -> Path:
    return PLYMOUTH / f"plymouth_{size}.png"


def load(size: int) -> chart_mod.Chart:
    return chart_mod.load(chart_path(size))


def routes(chart: chart_mod.Chart) -> dict[str, tuple[tuple[int, int], tuple[int, int]]]:
    ref = chart_mod.load(chart_path(500)).geo
    out = {}
    ll = [ref.cell_to_latlon(x + 0.5, y + 0.5) for x, y in (PAPER_START, PAPER_GOAL)]
    s, g = (chart.geo.latlon_to_cell(*p) for p in ll)
    out["paper"] = ((int(s[0]), int(s[1])), (int(g[0]), int(g[1])))
    k = chart.geo.width / 500
    out["scaled"] = (_water(chart, (int(PAPER_START[0] * k), int(PAPER_START[1] * k))),
                     _water(chart, (int(PAPER_GOAL[0] * k), int(PAPER_GOAL[1] * k))))
    for name, (a, b) in out.items():
        assert chart.free[a[1], a[0]] and chart.free[b[1], b[0]], (name, a, b)
    return out


def _water(chart: chart_mod.Chart, c: tuple[int, int]) -> tuple[int, int]:
    """``c`` if it is water, else the nearest water cell."""
    if chart.free[c[1], c[0]]:
        return c
    ys, xs = np.nonzero(chart.free)
    i = int(np.argmin((xs - c[0]) ** 2 + (ys - c[1]) ** 2))
    return int(xs[i]), int(ys[i])


def centre(c: tuple[int, int]) -> tuple[float, float]:
    return c[0] + 0.5, c[1] + 0.5


def skfmm_times(free: np.ndarray, speed: np.ndarray, goal: tuple[int, int],
                order: int = 1) -> np.ndarray:
    phi = np.ones(free.shape)
    phi[goal[1], goal[0]] = -1.0
    phi = np.ma.MaskedArray(phi, mask=free == 0)
    return np.ma.filled(skfmm.travel_time(phi, np.where(free > 0, speed, 1.0), dx=1.0,
                                          order=order), np.inf)


def skfmm_pipeline(free: np.ndarray, alpha: float, start: tuple[int, int],
                   goal: tuple[int, int], order: int = 1) -> tuple[np.ndarray, dict[str, float]]:
    """The baseline: scikit-fmm ``distance`` (the distance map), the speed map F, its
    ``travel_time`` from the goal, then our descent and simplification. Returns the waypoints
    and the stage times (ms)."""
    t = {}
    t0 = time.perf_counter()
    dist = skfmm.distance(free.astype(np.float64) - 0.5, dx=1.0)  # signed, 0.5 at the shore
    dist = np.where(free > 0, dist + 0.5, 0.0)  # cells to the nearest land centre, as D
    t["distance"] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    speed = cm.speed_map(dist, alpha, float(dist.max()))
    t["speed_map"] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    T = skfmm_times(free, speed, goal, order)
    t["travel_time"] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    state = np.where(np.isfinite(T), -2, -1).astype(np.int8).reshape(-1)  # all known: frozen
    path = descent.descend(T.reshape(-1), state, free, centre(start), centre(goal))
    assert path is not None
    wp = descent.simplify(path, free, 1.0)
    t["descent"] = (time.perf_counter() - t0) * 1e3
    t["total"] = sum(t.values())
    return wp, t


def median(xs: list[float]) -> float:
    return statistics.median(xs)


def load_line() -> str:
    la = os.getloadavg()
    return (f"load average {la[0]:.2f} / {la[1]:.2f} / {la[2]:.2f} on {os.cpu_count()} cores "
            f"(shared with other work)")


def fmt(x: float, nd: int = 1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"
