"""What ``usv plan`` sends and shows, as pure functions: the plan_request built from the
command line, the plan_path printed, written as GeoJSON (RFC 7946) or GPX 1.1, and the
planner's plan_error explained. No Zenoh here."""

from __future__ import annotations

import math
from typing import Any

import gpxpy.gpx

from usv.codec import validate

# Risk grades as the paper names them (METHOD section 3): 0 is "no collision risk".
RA_TEXT = {0: "no collision risk", 1: "grade I", 2: "grade II", 3: "grade III"}


def parse_latlon(text: str) -> tuple[float, float]:
    """``"50.35,-4.15"`` -> (50.35, -4.15); ValueError with the reason otherwise."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2:
        raise ValueError(f"{text!r}: expected LAT,LON in degrees, e.g. 50.3488,-4.1498")
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"{text!r}: LAT and LON must be numbers") from None
    if not (math.isfinite(lat) and -90 <= lat <= 90):
        raise ValueError(f"{text!r}: latitude must be within -90..90 degrees")
    if not (math.isfinite(lon) and -180 <= lon <= 180):
        raise ValueError(f"{text!r}: longitude must be within -180..180 degrees")
    return lat, lon


def plan_request(goal: tuple[float, float], start: tuple[float, float] | None = None,
                 lam: float | None = None, source: str = "shore") -> dict[str, Any]:
    """A schema-valid plan_request. ``stamp_ns`` is 0: the shore has no sensor time; the
    planner plans at its own latest time."""
    req: dict[str, Any] = {"stamp_ns": 0, "source": source,
                           "goal": {"lat_deg": goal[0], "lon_deg": goal[1]}}
    if start is not None:
        req["start"] = {"lat_deg": start[0], "lon_deg": start[1]}
    if lam is not None:
        req["lambda"] = lam
    return validate("plan_request", req)


def format_path(path: dict[str, Any], waypoints: bool = True) -> str:
    r = path["risk"]
    ll = path["latlon_deg"]
    lines = [
        f"plan #{path['plan_id']} ({path['reason']}) on map {path['map_id']}, "
        f"from {path['source']} at t={path['stamp_ns'] / 1e9:.1f} s",
        f"  length      {path['length_m']:.0f} m, {len(ll)} waypoints",
        f"  start       {_ll(ll[0]) if ll else '-'}  cell {_cell(path['start_cell'])}",
        f"  goal        {_ll(ll[-1]) if ll else '-'}  cell {_cell(path['goal_cell'])}",
        f"  risk        RA {r['ra']} ({RA_TEXT.get(r['ra'], '?')}), alpha {r['alpha']:.3f}, "
        f"CR {r['cr_pct']:.1f}% (A {r['a_pct']:.0f}%), "
        f"min d_obs {r['min_dobs_cells']:.1f} / d_safe {r['d_safe_cells']:.1f} cells"
        + (", near goal" if r["near_goal"] else "")
        + (f", held (assessed RA {r['ra_assessed']})"
           if r.get("ra_assessed", r["ra"]) != r["ra"] else ""),
        f"  lambda      {path['lambda']:g}",
        f"  computed    {path['compute_ms']:.1f} ms, {path['cells_visited']} cells visited",
    ]
    if waypoints:
        lines.append("  waypoints   lat_deg     lon_deg      east_m    north_m")
        for i, ((lat, lon), (e, n)) in enumerate(zip(ll, path["en_m"], strict=False)):
            lines.append(f"  {i:>8}  {lat:10.6f} {lon:11.6f} {e:10.1f} {n:10.1f}")
    return "\n".join(lines)


def _ll(p: list[float]) -> str:
    return f"{p[0]:.6f},{p[1]:.6f}"


def _cell(c: list[float]) -> str:
    return f"({c[0]:g}, {c[1]:g})"


def format_plan_error(err: dict[str, Any]) -> str:
    return f"planner refused the request: {err['message']} [{err['code']}]"


def path_geojson(path: dict[str, Any]) -> dict[str, Any]:
    """A FeatureCollection: the path as a LineString (RFC 7946: [lon, lat] order) with its
    metadata as properties, and the start and goal as Points."""
    coords = [[lon, lat] for lat, lon in path["latlon_deg"]]
    props = {k: path[k] for k in ("plan_id", "map_id", "reason", "stamp_ns", "source",
                                  "length_m", "lambda", "cells_visited", "compute_ms")}
    props["risk"] = dict(path["risk"])
    feats: list[dict[str, Any]] = [
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
         "properties": {"name": f"plan {path['plan_id']}", **props}}]
    if coords:
        for name, c in (("start", coords[0]), ("goal", coords[-1])):
            feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": c},
                          "properties": {"name": name, "plan_id": path["plan_id"]}})
    return {"type": "FeatureCollection", "features": feats}


def path_gpx(path: dict[str, Any]) -> str:
    """GPX 1.1 with the path as a route (a plan, not a recorded track)."""
    gpx = gpxpy.gpx.GPX()
    gpx.creator = "usv-ng usv plan"
    r = path["risk"]
    route = gpxpy.gpx.GPXRoute(
        name=f"plan {path['plan_id']}",
        description=(f"{path['reason']} plan on {path['map_id']}: {path['length_m']:.0f} m, "
                     f"RA {r['ra']}, alpha {r['alpha']:.3f}, CR {r['cr_pct']:.1f}%, "
                     f"lambda {path['lambda']:g}"))
    for i, (lat, lon) in enumerate(path["latlon_deg"]):
        route.points.append(gpxpy.gpx.GPXRoutePoint(lat, lon, name=f"WP{i:03d}"))
    gpx.routes.append(route)
    return gpx.to_xml(version="1.1")
