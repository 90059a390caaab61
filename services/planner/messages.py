"""Between the planner's numbers and its messages: goal and request positions to grid cells, and
plan_path / risk_assessment / constrained_map / plan_error bodies. Pure (no I/O); frames via
usv/geo.py, so a cell means the same thing as in fusion.
"""

from __future__ import annotations

import base64
import math

import cv2
import numpy as np

from services.planner import constrained_map, descent
from services.planner.planning import Plan, PlanError
from services.planner.risk import Risk
from usv.chart import Chart
from usv.geo import FarFromChart, GeoReference

NAME = "planner"


def position_cell(geo: GeoReference, pos: dict, what: str) -> tuple[float, float]:
    """A plan_request position ({"cell": [x, y]} or {"lat_deg", "lon_deg"}) → continuous cells.
    A bare cell index (integers) means that cell's centre."""
    if "cell" in pos:
        x, y = (float(v) for v in pos["cell"])
        if float(pos["cell"][0]).is_integer() and float(pos["cell"][1]).is_integer():
            x, y = x + 0.5, y + 0.5
    else:
        lat, lon = float(pos["lat_deg"]), float(pos["lon_deg"])
        try:
            x, y = geo.latlon_to_cell(lat, lon)
        except FarFromChart as exc:  # enu_wgs84's rule, as fusion's (usv.geo)
            raise PlanError("off_map", f"{what} {exc}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PlanError("malformed_request", f"{what} is not a finite position")
    return x, y


def default_goal(chart: Chart, goal_cell: list[float], lat: float | None,
                 lon: float | None) -> tuple[float, float]:
    """The mission goal (continuous cells): settings' cell, else lat/lon, else the sidecar's."""
    if goal_cell:
        if len(goal_cell) != 2:
            raise ValueError("goal_cell needs two numbers: x, y")
        return position_cell(chart.geo, {"cell": goal_cell}, "goal")
    if (lat is None) != (lon is None):
        raise ValueError("give both goal_lat_deg and goal_lon_deg")
    if lat is not None and lon is not None:
        return position_cell(chart.geo, {"lat_deg": lat, "lon_deg": lon}, "goal")
    for key in ("default_goal_xy", "paper_goal_xy"):
        if key in chart.sidecar:
            return position_cell(chart.geo, {"cell": chart.sidecar[key]}, "goal")
    raise ValueError(f"chart {chart.name} has no default goal: set goal_cell or goal_lat/lon")


def risk_msg(risk: Risk, stamp_ns: int) -> dict:
    return {"stamp_ns": int(stamp_ns), "source": NAME, **risk.as_msg()}


def round_in_cell(v: float) -> float:
    """``v`` to 3 decimals, but never onto the next cell: 89.9996 is 89.999, not 90.0 (which
    is in the next column, maybe land; the plan's checks were made on the point unrounded)."""
    r = round(v, 3)
    cell = math.floor(v)
    return r if r < cell + 1 else round(cell + 0.999, 3)


def published_cells(waypoints: np.ndarray, free: np.ndarray) -> list[list[float]]:
    """The waypoints as published: each rounded in its cell (``round_in_cell``), unless a
    rounded segment would cross land (``descent.segment_free``, the planner's own test). A
    rounding shift of up to 0.0005 cells can tip a segment grazing a land corner onto it; the
    endpoints of such a segment are then published unrounded, i.e. exactly as checked. Not
    refused: the plan itself is free, and a user trusts a path that is free over one that is
    short to print. Only a segment already on land unrounded (never, descent.py) is an error."""
    exact = [[float(x), float(y)] for x, y in waypoints]
    cells = [[round_in_cell(x), round_in_cell(y)] for x, y in exact]
    while True:  # each pass unrounds a point or ends: at most len(cells) passes
        bad = next((i for i in range(len(cells) - 1)
                    if not descent.segment_free(free, *cells[i], *cells[i + 1])), None)
        if bad is None:
            return cells
        if cells[bad] == exact[bad] and cells[bad + 1] == exact[bad + 1]:
            raise PlanError("internal", f"waypoint segment {bad} crosses land")
        cells[bad], cells[bad + 1] = exact[bad], exact[bad + 1]


def path_msg(plan: Plan, risk: Risk, geo: GeoReference, *, free: np.ndarray, stamp_ns: int,
             plan_id: int, map_id: str, reason: str) -> dict:
    """plan_path; ``free`` is the grid the plan was made on (its segments re-checked rounded)."""
    cells = published_cells(plan.waypoints, free)
    en = [list(geo.cell_to_en(x, y)) for x, y in cells]
    ll = [list(geo.en_to_latlon(e, n)) for e, n in en]
    return {
        "stamp_ns": int(stamp_ns), "source": NAME, "plan_id": int(plan_id), "map_id": map_id,
        "reason": reason, "start_cell": list(plan.start_cell), "goal_cell": list(plan.goal_cell),
        "cells": cells, "en_m": en, "latlon_deg": ll,
        "length_m": plan.length_cells * geo.cell_m, "lambda": float(plan.lam),
        "risk": {**risk.as_msg(), "alpha": float(plan.alpha)},
        "cells_visited": int(plan.cells_visited), "compute_ms": float(plan.compute_ms),
    }


def progress_msg(stamp_ns: int, last_plan_id: int | None) -> dict:
    """plan_progress: every fused message up to ``stamp_ns`` decided on (its plan published)."""
    return {"stamp_ns": int(stamp_ns), "source": NAME, "last_plan_id": last_plan_id}


def error_msg(err: PlanError, stamp_ns: int) -> dict:
    return {"stamp_ns": int(stamp_ns), "source": NAME, "code": err.code, "message": err.message}


def map_msg(chart: Chart, distance: np.ndarray, alpha: float, d_ref: float, stamp_ns: int,
            max_side: int, pooled: tuple[np.ndarray, int] | None = None) -> dict:
    img, k = constrained_map.preview(distance, alpha, d_ref, max_side, pooled)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return {"stamp_ns": int(stamp_ns), "source": NAME, "map_id": chart.map_id,
            "alpha": float(alpha), "width": int(img.shape[1]), "height": int(img.shape[0]),
            "cell_m": chart.geo.cell_m * k, "center_lat": chart.geo.center_lat,
            "center_lon": chart.geo.center_lon, "png_b64": base64.b64encode(png).decode()}
