"""One plan, end to end and pure: start/goal checks → FM* on the constrained map → descent →
waypoints, in grid cells (METHOD §4–5). The service (service.py) adds risk, Zenoh and frames.

A ``Planner`` owns one marching workspace, so it is used by one thread at a time; make one per
thread over the same chart (the chart's arrays are shared read-only).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from schemas.registry import PLAN_ERROR, load_schema
from services.planner import constrained_map, descent, fmstar
from usv.chart import Chart

ERROR_CODES = tuple(load_schema(PLAN_ERROR.schema)["properties"]["code"]["enum"])


class PlanError(Exception):
    """A plan that cannot be made; ``code`` is one of plan_error's codes."""

    def __init__(self, code: str, message: str) -> None:
        assert code in ERROR_CODES, code
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


class Aborted(Exception):
    """The march was stopped by the abort flag (the service is shutting down)."""


@dataclass(frozen=True)
class Plan:
    start_cell: tuple[float, float]
    goal_cell: tuple[float, float]
    waypoints: np.ndarray  # (N, 2) continuous cells, start to goal
    smooth: np.ndarray  # (M, 2) the descent path before simplification
    length_cells: float  # of the waypoints
    lam: float
    alpha: float
    cells_visited: int  # cells the marcher touched (paper Fig. 6's memory measure)
    cells_frozen: int
    march_ms: float
    compute_ms: float  # march + descent + simplification


class Planner:
    def __init__(self, chart: Chart, normalisation: str = "max", ref_distance_m: float = 0.0,
                 simplify_tol_cells: float = 1.0, descent_step_cells: float = 0.5,
                 abort: np.ndarray | None = None) -> None:
        self.chart = chart
        self.distance = np.ascontiguousarray(chart.distance, dtype=np.float64)
        self.free = np.ascontiguousarray(chart.free, dtype=np.uint8)
        h, w = self.free.shape
        self.d_ref = constrained_map.reference_distance_cells(
            self.distance, normalisation, ref_distance_m, chart.geo.cell_m)
        self.simplify_tol = simplify_tol_cells
        self.step = descent_step_cells
        self.ws = fmstar.Workspace(h, w, abort)  # abort[0] = 1 ends a running march
        self._path_buf = np.empty((descent.path_capacity(h, w), 2))

    def cell_of(self, xy: tuple[float, float], what: str) -> tuple[int, int]:
        """The integer cell of continuous cell coordinates, or PlanError (off map / on land)."""
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)) or not self.chart.geo.contains_cell(x, y):
            raise PlanError("off_map", f"{what} ({x:.6g}, {y:.6g}) is off the "
                            f"{self.chart.geo.width}x{self.chart.geo.height} map")
        cx, cy = int(math.floor(x)), int(math.floor(y))
        if not self.free[cy, cx]:
            raise PlanError(f"{what}_on_land", f"{what} cell ({cx}, {cy}) is land")
        return cx, cy

    def nearest_free(self, xy: tuple[float, float], radius_cells: float) -> tuple[float, float]:
        """``xy`` if its cell is water, else the centre of the nearest water cell within
        ``radius_cells`` (a fix a few metres onto a quay must not stop the replanning); else
        ``xy`` unchanged (the plan then fails with start_on_land / off_map)."""
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)) or self.chart.is_free(x, y):
            return x, y
        h, w = self.free.shape
        r = int(math.ceil(radius_cells))
        x0, x1 = max(0, int(math.floor(x)) - r), min(w, int(math.floor(x)) + r + 1)
        y0, y1 = max(0, int(math.floor(y)) - r), min(h, int(math.floor(y)) + r + 1)
        if x0 >= x1 or y0 >= y1:
            return x, y
        yy, xx = np.nonzero(self.free[y0:y1, x0:x1])
        if len(xx) == 0:
            return x, y
        d2 = (xx + x0 + 0.5 - x) ** 2 + (yy + y0 + 0.5 - y) ** 2
        i = int(np.argmin(d2))
        if d2[i] > radius_cells**2:
            return x, y
        return float(xx[i] + x0 + 0.5), float(yy[i] + y0 + 0.5)

    def plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float], alpha: float,
             lam: float) -> Plan:
        """A path from ``start_xy`` to ``goal_xy`` (continuous cells) at safety factor
        ``alpha`` (0: plain grid) and heuristic weight ``lam``."""
        t0 = time.perf_counter()
        s = self.cell_of(start_xy, "start")
        g = self.cell_of(goal_xy, "goal")
        start = (float(start_xy[0]), float(start_xy[1]))
        goal = (float(goal_xy[0]), float(goal_xy[1]))
        gain = constrained_map.gain(alpha, self.d_ref)
        if s == g:
            pts = np.array([start, goal])
            return Plan(start, goal, pts, pts, descent.length(pts), lam, alpha, 1, 1, 0.0,
                        (time.perf_counter() - t0) * 1e3)
        res = fmstar.march(self.ws, self.distance, gain, g, s, lam)
        if res.status == fmstar.ABORTED:
            raise Aborted(f"march aborted after {res.frozen} cells")
        if res.status != fmstar.REACHED:
            raise PlanError("unreachable", f"no water route from start cell {s} to goal cell {g}")
        smooth = descent.descend(self.ws.T, self.ws.state, self.free, start, goal, self.step,
                                 self._path_buf)
        if smooth is None:
            raise PlanError("internal", "gradient descent did not reach the goal")
        wp = descent.simplify(smooth, self.free, self.simplify_tol)
        return Plan(start, goal, wp, smooth, descent.length(wp), lam, alpha, res.touched,
                    res.frozen, res.compute_ms, (time.perf_counter() - t0) * 1e3)


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) every kernel once per process."""
    fmstar.warm_up()
    free = np.ones((6, 6), dtype=np.uint8)
    free[0, 0] = 0
    d = free.astype(np.float64)
    ws = fmstar.Workspace(6, 6)
    fmstar.march(ws, d, 1.0, (5, 5), (1, 1), 0.5)
    p = descent.descend(ws.T, ws.state, free, (1.5, 1.5), (5.5, 5.5))
    if p is not None:
        descent.simplify(p, free, 1.0)
