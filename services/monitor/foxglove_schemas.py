"""JSON Schemas of the Foxglove well-known messages the monitor writes, so Foxglove's Map, 3D and
Log panels show a recording without configuration. Written from Foxglove's public schema
documentation (docs.foxglove.dev, "Message schemas"); Foxglove recognises them by schema name
(``foxglove.LocationFix`` ...), with message encoding ``json``. Enums are integers in JSON, times
``{sec, nsec}``, bytes base64 strings. Every field of Foxglove's definition is described (the
test compares field names, types and enum values with Foxglove's own protobuf definitions,
the ``foxglove-schemas-protobuf`` package).
"""

from __future__ import annotations

from typing import Any

_TIME = {"type": "object", "title": "time", "description": "Timestamp",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
         "required": ["sec", "nsec"]}
_COLOR = {"type": "object", "title": "foxglove.Color", "description": "RGBA, each in [0, 1]",
          "properties": {c: {"type": "number"} for c in ("r", "g", "b", "a")},
          "required": ["r", "g", "b", "a"]}
_VEC3 = {"type": "object", "title": "foxglove.Vector3",
         "properties": {c: {"type": "number"} for c in ("x", "y", "z")},
         "required": ["x", "y", "z"]}
_QUAT = {"type": "object", "title": "foxglove.Quaternion",
         "properties": {c: {"type": "number"} for c in ("x", "y", "z", "w")},
         "required": ["x", "y", "z", "w"]}


def _enum(title: str, names: list[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


LOCATION_FIX: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string", "description": "Frame of the sensor"},
        "latitude": {"type": "number", "description": "Latitude, degrees"},
        "longitude": {"type": "number", "description": "Longitude, degrees"},
        "altitude": {"type": "number", "description": "Altitude, metres"},
        "position_covariance": {
            "type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9,
            "description": "Position covariance (m^2), East-North-Up, row-major"},
        "position_covariance_type": _enum(
            "foxglove.PositionCovarianceType",
            ["UNKNOWN", "APPROXIMATED", "DIAGONAL_KNOWN", "KNOWN"]),
        "heading": {"type": "number",
                    "description": "Heading (yaw), radians, clockwise from north"},
        "velocity": {**_VEC3, "description": "Velocity, East-North-Up, m/s"},
        "color": _COLOR,
        "metadata": {"type": "array", "description": "User metadata, unique keys",
                     "items": {"type": "object", "title": "foxglove.KeyValuePair",
                               "properties": {"key": {"type": "string"},
                                              "value": {"type": "string"}},
                               "required": ["key", "value"]}},
    },
    "required": ["timestamp", "frame_id", "latitude", "longitude", "altitude",
                 "position_covariance", "position_covariance_type"],
}

GEOJSON: dict[str, Any] = {
    "title": "foxglove.GeoJSON",
    "description": "GeoJSON data for annotating maps",
    "type": "object",
    "properties": {"geojson": {"type": "string", "description": "GeoJSON, UTF-8 string"}},
    "required": ["geojson"],
}

NUMERIC_TYPES = ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32",
                 "FLOAT64"]

GRID: dict[str, Any] = {
    "title": "foxglove.Grid",
    "description": "A 2D grid of data",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string", "description": "Frame of reference"},
        "pose": {"type": "object", "title": "foxglove.Pose",
                 "description": "Origin of the grid's corner in the frame; grid in its x-y plane",
                 "properties": {"position": _VEC3, "orientation": _QUAT},
                 "required": ["position", "orientation"]},
        "column_count": {"type": "integer", "minimum": 0},
        "cell_size": {"type": "object", "title": "foxglove.Vector2",
                      "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
                      "required": ["x", "y"]},
        "row_stride": {"type": "integer", "minimum": 0},
        "cell_stride": {"type": "integer", "minimum": 0},
        "fields": {"type": "array", "items": {
            "type": "object", "title": "foxglove.PackedElementField",
            "properties": {"name": {"type": "string"},
                           "offset": {"type": "integer", "minimum": 0},
                           "type": _enum("foxglove.NumericType", NUMERIC_TYPES)},
            "required": ["name", "offset", "type"]}},
        "data": {"type": "string", "contentEncoding": "base64",
                 "description": "Cell data, row-major (y-major), base64 in JSON"},
    },
    "required": ["timestamp", "frame_id", "pose", "column_count", "cell_size", "row_stride",
                 "cell_stride", "fields", "data"],
}

LOG_LEVELS = ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]

LOG: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": _enum("foxglove.LogLevel", LOG_LEVELS),
        "message": {"type": "string"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}

SCHEMAS: dict[str, dict[str, Any]] = {s["title"]: s for s in (LOCATION_FIX, GEOJSON, GRID, LOG)}
