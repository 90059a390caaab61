"""Our messages -> Foxglove well-known messages (as JSON-ready dicts). Pure: no I/O.

- nav_fused, sim_truth, gps_fix -> foxglove.LocationFix (Map panel; fused with its covariance)
- plan_path -> foxglove.GeoJSON line coloured by the risk grade, with start and goal points
- nav_fused -> foxglove.GeoJSON vessel outline pointing along the heading
- constrained_map -> foxglove.Grid, frame ``map_center``: ENU metres about the map centre
- monitor_alert -> foxglove.Log

Foxglove ``timestamp`` fields carry the message's own stamp_ns (sensor/simulation time).
"""

from __future__ import annotations

import base64
import json
import math
import struct
from typing import Any

import cv2
import numpy as np

from services.monitor.foxglove_schemas import LOG_LEVELS, NUMERIC_TYPES

NS = 1_000_000_000
M_PER_DEG_LAT = 111_320.0  # metres per degree of latitude, for drawing markers only
GRID_FRAME = "map_center"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RA_COLORS = ["#2ca02c", "#e6c700", "#ff7f0e", "#d62728"]  # RA 0..3: green, yellow, orange, red
_LEVEL = {"info": LOG_LEVELS.index("INFO"), "warning": LOG_LEVELS.index("WARNING"),
          "error": LOG_LEVELS.index("ERROR")}


def timestamp(stamp_ns: int) -> dict[str, int]:
    return {"sec": int(stamp_ns // NS), "nsec": int(stamp_ns % NS)}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def location_from_fused(m: dict[str, Any]) -> dict[str, Any]:
    p = m["covariance"]  # 4x4 row-major over [east, north, v_east, v_north]
    # ENU 3x3 from the east/north block; up variance 0: the vessel is on the surface.
    cov = [p[0], p[1], 0.0, p[4], p[5], 0.0, 0.0, 0.0, 0.0]
    out = {"timestamp": timestamp(m["stamp_ns"]), "frame_id": "fused",
           "latitude": m["lat_deg"], "longitude": m["lon_deg"], "altitude": 0.0,
           "position_covariance": cov, "position_covariance_type": 3,  # KNOWN
           "velocity": {"x": m["vel_east_mps"], "y": m["vel_north_mps"], "z": 0.0},
           "color": _rgba(0.12, 0.47, 0.71)}
    if m.get("heading_deg") is not None:  # Foxglove's heading is in radians
        out["heading"] = math.radians(m["heading_deg"])
    return out


def location_from_truth(m: dict[str, Any]) -> dict[str, Any]:
    return {"timestamp": timestamp(m["stamp_ns"]), "frame_id": "truth",
            "latitude": m["lat_deg"], "longitude": m["lon_deg"], "altitude": 0.0,
            "position_covariance": [0.0] * 9, "position_covariance_type": 0,  # UNKNOWN
            "color": _rgba(0.17, 0.63, 0.17)}


def location_from_gps(m: dict[str, Any]) -> dict[str, Any]:
    sigma = m.get("accuracy_m")
    if sigma is not None:  # 1-sigma per axis as the receiver reports it
        var, kind = sigma * sigma, 2  # DIAGONAL_KNOWN
    else:
        var, kind = 0.0, 0
    return {"timestamp": timestamp(m["stamp_ns"]), "frame_id": "gps",
            "latitude": m["lat_deg"], "longitude": m["lon_deg"],
            "altitude": m.get("alt_m") or 0.0,
            "position_covariance": [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 0.0],
            "position_covariance_type": kind, "color": _rgba(0.58, 0.40, 0.74)}


def _geojson(features: list[dict[str, Any]]) -> dict[str, Any]:
    return {"geojson": json.dumps({"type": "FeatureCollection", "features": features},
                                  separators=(",", ":"))}


def _point(lat: float, lon: float, name: str, color: str) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]},
            "properties": {"name": name, "style": {"color": color}}}


def geojson_from_path(m: dict[str, Any]) -> dict[str, Any]:
    ra = int(m["risk"]["ra"])
    color = RA_COLORS[max(0, min(3, ra))]
    coords = [[lon, lat] for lat, lon in m["latlon_deg"]]
    name = f"plan {m['plan_id']} ({m['reason']}), RA {ra}, {m['length_m']:.0f} m"
    features = [{"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                 "properties": {"name": name, "style": {"color": color, "weight": 3}}}]
    if coords:
        features.append(_point(coords[0][1], coords[0][0], "start", color))
        features.append(_point(coords[-1][1], coords[-1][0], "goal", "#000000"))
    return _geojson(features)


def geojson_vessel(m: dict[str, Any], length_m: float = 12.0) -> dict[str, Any]:
    """A triangle at the fused position along the heading (course over ground without one)."""
    lat, lon = m["lat_deg"], m["lon_deg"]
    hdg = m.get("heading_deg")
    if hdg is None:
        hdg = math.degrees(math.atan2(m["vel_east_mps"], m["vel_north_mps"])) % 360.0
    h = math.radians(hdg)
    m_per_deg_lon = M_PER_DEG_LAT * max(math.cos(math.radians(lat)), 1e-6)

    def at(fwd: float, right: float) -> list[float]:
        east = fwd * math.sin(h) + right * math.cos(h)
        north = fwd * math.cos(h) - right * math.sin(h)
        return [lon + east / m_per_deg_lon, lat + north / M_PER_DEG_LAT]

    ring = [at(length_m * 0.6, 0), at(-length_m * 0.4, length_m * 0.3),
            at(-length_m * 0.4, -length_m * 0.3)]
    ring.append(ring[0])
    name = f"vessel {m['speed_mps']:.1f} m/s, heading {hdg:.0f} deg"
    return _geojson([{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
                      "properties": {"name": name, "style": {"color": "#1f77b4",
                                                             "fillOpacity": 0.6}}}])


def decode_map_png(m: dict[str, Any]) -> np.ndarray:
    """A constrained_map's image (rows from the north edge), ValueError if its PNG is not one of
    the message's width × height (checked from the header before decoding)."""
    png = base64.b64decode(m["png_b64"])
    if not png:  # cv2.imdecode raises cv2.error on an empty buffer, a reason few would read
        raise ValueError("png_b64 is empty")
    if png[:8] != PNG_SIGNATURE or png[12:16] != b"IHDR" or len(png) < 24:
        raise ValueError("png_b64 is not a PNG image")
    # the size from the header, before decoding: a few kB of PNG can inflate to gigabytes
    w, h = struct.unpack(">II", png[16:24])
    if (w, h) != (m["width"], m["height"]):
        raise ValueError(f"PNG is {w}x{h}, message says {m['width']}x{m['height']}")
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None or img.shape != (h, w):
        raise ValueError("png_b64 is not a PNG image")
    return img


def grid_from_map(m: dict[str, Any]) -> dict[str, Any]:
    """The constrained speed map as a Grid: row 0 at the south edge (Grid rows grow along +y)."""
    img = decode_map_png(m)
    h, w = img.shape
    cell = float(m["cell_m"])
    data = np.ascontiguousarray(img[::-1]).tobytes()  # PNG row 0 is the north edge
    return {"timestamp": timestamp(m["stamp_ns"]), "frame_id": GRID_FRAME,
            "pose": {"position": {"x": -w * cell / 2, "y": -h * cell / 2, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "column_count": w, "cell_size": {"x": cell, "y": cell},
            "row_stride": w, "cell_stride": 1,
            "fields": [{"name": "speed", "offset": 0, "type": NUMERIC_TYPES.index("UINT8")}],
            "data": base64.b64encode(data).decode("ascii")}


def log_from_alert(m: dict[str, Any]) -> dict[str, Any]:
    values = json.dumps(m["values"], separators=(",", ":"), sort_keys=True)
    return {"timestamp": timestamp(m["stamp_ns"]), "level": _LEVEL.get(m["level"], 0),
            "message": f"{m['kind']}: {m['reason']} {values}", "name": m["source"],
            "file": "", "line": 0}
