"""Frames: geodetic (WGS84 lat/lon) <-> local east/north metres about a datum <-> map grid cells.

Fusion and the planner both use this module, so a position means the same cell everywhere.

The datum and grid come from a chart's georeference sidecar (``*.json`` beside the image): centre
latitude/longitude, cell size, width, height. Grid: x is the column (grows east), y the row (grows
south), cell (0, 0) is the north-west corner, a cell's centre is at (x + 0.5, y + 0.5); the map
centre is the point (width/2, height/2).

Two projections, chosen by the sidecar's ``projection`` (or the caller):
- ``tangent_sphere`` (the sidecars' own definition, the default): east = R cos(lat0) dlon,
  north = R dlat, R = 6378137 m.
- ``enu_wgs84``: the exact local east-north-up tangent plane on the WGS84 ellipsoid (pymap3d);
  the better choice for charts of more than a few kilometres.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pymap3d

from usv.settings import typed

R_EARTH_M = 6378137.0


def wrap360(deg: float) -> float:
    """Degrees in [0, 360): ``-1e-17 % 360`` is 360.0 in floating point, which no schema takes."""
    a = deg % 360.0
    return 0.0 if a >= 360.0 else a
PROJECTIONS = ("tangent_sphere", "enu_wgs84")


def _number(data: dict, key: str, tp: type[int] | type[float]) -> Any:
    """A number of the sidecar as JSON types it (usv.settings.typed): "5", true or, for a count
    of cells, 10.7 is a mistake in the sidecar, not 5, 1 or 10; 500.0 cells is 500."""
    v = data[key]
    if not typed(tp, v):
        raise ValueError(f"georeference: {key} must be a {'whole ' if tp is int else ''}number,"
                         f" got {v!r}")
    return tp(v)


@dataclass(frozen=True)
class GeoReference:
    width: int  # cells
    height: int  # cells
    cell_m: float  # metres per cell
    center_lat: float  # degrees
    center_lon: float  # degrees
    projection: str = "tangent_sphere"

    def __post_init__(self) -> None:
        if self.projection not in PROJECTIONS:
            raise ValueError(f"unknown projection {self.projection!r}; one of {PROJECTIONS}")
        if self.width <= 0 or self.height <= 0 or not 0 < self.cell_m < math.inf:
            raise ValueError("width, height and cell_m must be positive (cell_m finite)")
        # a NaN or infinite datum made every position NaN; at a pole cos(lat0) is 0
        if not (-90 < self.center_lat < 90 and math.isfinite(self.center_lon)):
            raise ValueError(f"center_lat must be in (-90, 90) and center_lon finite, got "
                             f"{self.center_lat}, {self.center_lon}")

    @classmethod
    def from_sidecar(cls, data: dict | str | Path, projection: str | None = None) -> GeoReference:
        if not isinstance(data, dict):
            data = json.loads(Path(data).read_text())
        if not isinstance(data, dict):
            raise ValueError(f"a georeference is a JSON object, got {type(data).__name__}")
        proj = projection or ("tangent_sphere" if str(data.get("projection", "")).startswith(
            "local tangent plane") or "projection" not in data else data["projection"])
        try:
            return cls(_number(data, "width", int), _number(data, "height", int),
                       _number(data, "cell_m", float), _number(data, "center_lat", float),
                       _number(data, "center_lon", float), proj)
        except KeyError as exc:  # a ValueError as every other fault of the sidecar
            raise ValueError(f"a georeference needs {exc.args[0]!r}") from None

    def to_sidecar(self) -> dict:
        return {"width": self.width, "height": self.height, "cell_m": self.cell_m,
                "center_lat": self.center_lat, "center_lon": self.center_lon,
                "projection": self.projection}

    # geodetic <-> east/north metres
    def latlon_to_en(self, lat: float, lon: float) -> tuple[float, float]:
        if self.projection == "enu_wgs84":
            e, n, _ = pymap3d.geodetic2enu(lat, lon, 0.0, self.center_lat, self.center_lon, 0.0)
            return float(e), float(n)
        dlon = (lon - self.center_lon + 180.0) % 360.0 - 180.0
        return (R_EARTH_M * math.cos(math.radians(self.center_lat)) * math.radians(dlon),
                R_EARTH_M * math.radians(lat - self.center_lat))

    def en_to_latlon(self, east: float, north: float) -> tuple[float, float]:
        if self.projection == "enu_wgs84":
            # the inverse of latlon_to_en: the point on the ellipsoid (h = 0) with this east
            # and north, whose up is -d²/2R, not 0 (-70 m at 30 km: up = 0 put the point 0.33 m
            # off, 12 m at 100 km); Newton on up, dh/du = cos(d/R) ≈ 1, from the sphere's drop
            # (one pymap3d call is then enough within a few km: fused output is a hot path)
            up = -(east * east + north * north) / (2.0 * R_EARTH_M)
            d = math.hypot(east, north)
            for _ in range(4):
                lat, lon, h = pymap3d.enu2geodetic(east, north, up, self.center_lat,
                                                   self.center_lon, 0.0)
                # done once h moves the point sideways by under 1 µm (h · d / R); NaN: as is
                if not abs(h) * d > 1e-6 * R_EARTH_M:
                    break
                up -= float(h)
            return float(lat), float(lon)
        lat = self.center_lat + math.degrees(north / R_EARTH_M)
        lon = self.center_lon + math.degrees(east / (R_EARTH_M * math.cos(
            math.radians(self.center_lat))))
        return lat, (lon + 180.0) % 360.0 - 180.0

    # east/north metres <-> grid (fractional cell coordinates)
    def en_to_cell(self, east: float, north: float) -> tuple[float, float]:
        return self.width / 2 + east / self.cell_m, self.height / 2 - north / self.cell_m

    def cell_to_en(self, x: float, y: float) -> tuple[float, float]:
        return (x - self.width / 2) * self.cell_m, (self.height / 2 - y) * self.cell_m

    def latlon_to_cell(self, lat: float, lon: float) -> tuple[float, float]:
        return self.en_to_cell(*self.latlon_to_en(lat, lon))

    def cell_to_latlon(self, x: float, y: float) -> tuple[float, float]:
        return self.en_to_latlon(*self.cell_to_en(x, y))

    def contains_cell(self, x: float, y: float) -> bool:
        return 0 <= x < self.width and 0 <= y < self.height
