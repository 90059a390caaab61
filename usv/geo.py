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
  the better choice for charts of more than a few kilometres. Dropping "up" folds the globe onto
  the plane twice: a point on the far side of the Earth lands on the same east/north as one on
  the chart's side (the chart's vertical meets the ellipsoid again near the antipode), so
  ``latlon_to_en`` raises ``FarFromChart`` for a point more than ``REACH_M`` beyond the chart
  (the rule is on "up", see ``FarFromChart``), and every caller refuses it the same way.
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
# WGS84's smallest radius of curvature (the meridian's at the equator, b²/a): no normal section
# of the ellipsoid curves more, so none drops below its tangent plane faster than this circle
M_EQ_M = 6356752.314245 ** 2 / R_EARTH_M
REACH_M = 1_000_000.0  # enu_wgs84: how far beyond the chart's corners a point is still in its frame


class FarFromChart(ValueError):
    """A latitude/longitude that the chart's ``enu_wgs84`` plane cannot represent: its height
    below the chart's tangent plane ("up", which east/north drop) is more than any point on the
    ellipsoid within ``reach_m`` (the chart's half-diagonal + REACH_M) of the centre can have.

    The threshold: the ellipsoid curves at most 1/M_EQ_M, so a point at horizontal distance d
    on the chart's side is at most M - sqrt(M² - d²) below the plane (79.4 km at 1000 km).
    Every point within reach passes, its east/north bit for bit as before; from about 1.005 x
    reach on (where the ellipsoid is flatter than M_EQ_M) a point is refused. The far side of
    the Earth lies below the fold (the ring where the plane's verticals graze the ellipsoid),
    which is at least M_EQ_M down, and reach is capped at M_EQ_M: no point of it ever passes,
    and that is the case the rule is for (such a point came out on the chart). Within reach,
    en_to_latlon brings east/north back to the point within 0.3 mm (1 µm within 300 km;
    tests/test_geo.py): the plane is a faithful frame for every point it accepts on a chart up
    to a few hundred km across (its Newton steps run to convergence, a dozen at 3000 km; near
    the fold, for a chart of a continent, they may not: not what the plane is for). The check is
    one comparison on "up", which pymap3d computes anyway. A NaN position is not refused here:
    its east/north are NaN, as before, and callers refuse those already."""

    def __init__(self, lat: float, lon: float, up_m: float, reach_m: float,
                 center: tuple[float, float]) -> None:
        self.lat, self.lon, self.up_m, self.reach_m = lat, lon, up_m, reach_m
        # the great-circle distance (haversine, sphere of R_EARTH_M), for the message
        p1, p2 = math.radians(lat), math.radians(center[0])
        a = (math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2)
             * math.sin(math.radians(center[1] - lon) / 2) ** 2)
        self.distance_m = 2 * R_EARTH_M * math.asin(min(1.0, math.sqrt(a)))
        far = ", on the far side of the Earth" if self.distance_m > math.pi / 2 * R_EARTH_M else ""
        super().__init__(
            f"({lat:.6f}, {lon:.6f}) is about {self.distance_m / 1000:,.0f} km from the chart's "
            f"centre{far}: beyond the reach of its enu_wgs84 plane ({reach_m / 1000:,.0f} km; "
            f"the point is {-up_m / 1000:,.0f} km below the plane)")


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
        # enu_wgs84's lowest "up" still in the frame (FarFromChart); reach capped at M_EQ_M,
        # the near half of the Earth, so the far side never passes even for a continent's chart
        reach = 0.5 * self.cell_m * math.hypot(self.width, self.height) + REACH_M
        d = min(reach, M_EQ_M)
        object.__setattr__(self, "_reach_m", reach)
        object.__setattr__(self, "_up_min_m", -(M_EQ_M - math.sqrt(M_EQ_M * M_EQ_M - d * d)))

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
        """East/north metres of a position; ``enu_wgs84``: FarFromChart beyond its reach."""
        if self.projection == "enu_wgs84":
            e, n, u = pymap3d.geodetic2enu(lat, lon, 0.0, self.center_lat, self.center_lon, 0.0)
            if u < self._up_min_m:  # NaN: not refused here (NaN east/north, as before)
                raise FarFromChart(lat, lon, float(u), self._reach_m,
                                   (self.center_lat, self.center_lon))
            return float(e), float(n)
        dlon = (lon - self.center_lon + 180.0) % 360.0 - 180.0
        return (R_EARTH_M * math.cos(math.radians(self.center_lat)) * math.radians(dlon),
                R_EARTH_M * math.radians(lat - self.center_lat))

    def en_to_latlon(self, east: float, north: float) -> tuple[float, float]:
        if self.projection == "enu_wgs84":
            # the inverse of latlon_to_en: the point on the ellipsoid (h = 0) with this east
            # and north, whose up is -d²/2R, not 0 (-70 m at 30 km: up = 0 put the point 0.33 m
            # off, 12 m at 100 km); Newton on up, dh/du = cos(d/R) ≈ 1, from the sphere's drop
            # (one pymap3d call is then enough within a few km: fused output is a hot path;
            # 3000 km takes a dozen)
            up = -(east * east + north * north) / (2.0 * R_EARTH_M)
            d = math.hypot(east, north)
            for _ in range(50):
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
