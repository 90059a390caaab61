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
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def fused_msg(chart: chart_mod.Chart, cell: tuple[float, float], stamp_ns: int) -> dict:
    """A nav_fused message of a vessel at rest at ``cell``."""
    e, n = chart.geo.cell_to_en(*cell)
    lat, lon = chart.geo.en_to_latlon(e, n)
    return {"stamp_ns": stamp_ns, "source": "bench", "east_m": e, "north_m": n, "lat_deg": lat,
            "lon_deg": lon, "cell_xy": list(cell), "vel_east_mps": 0.0, "vel_north_mps": 0.0,
            "speed_mps": 0.0, "heading_deg": None, "covariance": [0.0] * 16, "fixes_used": 1,
            "fixes_rejected": 0, "predicts": 1, "gps_age_s": 0.0}


@dataclass
class LivePlanner:
    chart: chart_mod.Chart
    start: tuple[int, int]
    goal: tuple[int, int]
    endpoint: str
    session: Any  # zenoh.Session of this process, connected to the router
    proc: Any  # the planner's subprocess.Popen


@contextmanager
def live_planner(size: int, route: str, first_plan_s: float) -> Iterator[LivePlanner]:
    """A router and the planner service (plymouth_<size>, goal of ``route``) as processes on
    loopback, after the planner's first plan for a vessel at the route's start (one fused
    message a second until it comes, at most ``first_plan_s``); everything stopped on exit."""
    from schemas.registry import FUSED, PATH
    from usv import procs
    from usv.bus import Bus
    from usv.session import ZenohSettings, open_session

    chart = load(size)
    s, g = routes(chart)[route]
    port = procs.free_port()
    logdir = Path(tempfile.mkdtemp(prefix=f"planner_{size}_"))
    router = procs.spawn_router(port, log=logdir / "router.log")
    planner = session = None
    try:
        procs.wait_for_port(port)
        ep = procs.loopback_endpoint(port)
        planner = procs.spawn_service("planner", ep, log=logdir / "planner.log",
                                      extra=["--chart", str(chart_path(size)),
                                             "--goal-cell", f"{g[0]},{g[1]}",
                                             "--replan-interval-s", "1000"])
        session = open_session(ZenohSettings(connect=[ep]))
        bus = Bus(session)
        paths: list[dict] = []
        bus.subscribe(PATH, lambda _t, m: paths.append(m))
        pub = bus.publisher(FUSED)
        deadline = time.monotonic() + first_plan_s
        while not paths and time.monotonic() < deadline:
            pub.put(fused_msg(chart, centre(s), 1_000_000_000))
            time.sleep(1.0)
        assert paths, (logdir / "planner.log").read_text()
        yield LivePlanner(chart, s, g, ep, session, planner)
    finally:
        if session is not None:
            session.close()
        if planner is not None:
            procs.stop(planner)
        procs.stop(router)
