"""Line-of-sight (LOS) path following, hold and loiter: what the simulated vessel steers by.

Pure. LOS (Fossen, *Handbook of Marine Craft Hydrodynamics*, lookahead-based steering): on the
active segment from p_k to p_k+1 with path angle chi_p and cross-track error e (positive to
starboard of the path), the desired course is chi_d = chi_p - atan(e / Delta). A segment is done
when the vessel's along-track position passes its end. The last waypoint is the goal: the speed
command tapers near it and the vessel stops within ``goal_radius_m``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

EN = tuple[float, float]


@dataclass
class GuidanceParams:
    speed_mps: float = 1.5
    lookahead_m: float = 20.0
    goal_radius_m: float = 4.0
    max_accel_mps2: float = 0.15
    no_plan: str = "hold"  # "hold" | "loiter"
    loiter_radius_m: float = 20.0


@dataclass
class Command:
    heading_rad: float
    speed_mps: float


@dataclass
class Guidance:
    """Holds the path being followed and turns a vessel position into a heading/speed command."""

    p: GuidanceParams
    home: EN  # where to hold or loiter before any path
    path: list[EN] = field(default_factory=list)
    k: int = 0  # index of the active segment's start waypoint
    state: str = "holding"  # holding | following | arrived

    def set_path(self, path: Sequence[Sequence[float]], pos: EN) -> None:
        """Follow ``path`` (east, north metres) from the segment nearest ``pos``."""
        pts = [(float(e), float(n)) for e, n in path]
        # drop repeated points: a zero-length segment has no direction
        clean = [pts[0]] if pts else []
        for q in pts[1:]:
            if math.dist(q, clean[-1]) > 1e-6:
                clean.append(q)
        if not clean:
            return
        if len(clean) == 1:
            clean = [pos, clean[0]]
        self.path = clean
        self.k = _nearest_segment(clean, pos)
        goal_d = math.dist(pos, clean[-1])
        if self.state == "arrived" and goal_d <= self.p.goal_radius_m:
            return  # same goal, already there
        self.state = "following"

    @property
    def goal(self) -> EN | None:
        return self.path[-1] if self.path else None

    def command(self, pos: EN, heading_rad: float, speed_mps: float) -> Command:
        if self.state == "following":
            return self._follow(pos, heading_rad, speed_mps)
        if self.state == "holding" and self.p.no_plan == "loiter":
            return self._loiter(pos, heading_rad)
        return Command(heading_rad, 0.0)

    def _follow(self, pos: EN, heading_rad: float, speed_mps: float) -> Command:
        pts = self.path
        while self.k < len(pts) - 2 and _along(pts[self.k], pts[self.k + 1], pos) >= 1.0:
            self.k += 1
        a, b = pts[self.k], pts[self.k + 1]
        goal_d = math.dist(pos, pts[-1])
        if goal_d <= self.p.goal_radius_m:
            self.state = "arrived"
            return Command(heading_rad, 0.0)
        chi_p = math.atan2(b[0] - a[0], b[1] - a[1])  # clockwise from north
        # cross-track error, positive to starboard of the path direction
        e = (pos[0] - a[0]) * math.cos(chi_p) - (pos[1] - a[1]) * math.sin(chi_p)
        chi_d = chi_p - math.atan2(e, self.p.lookahead_m)
        if self.k == len(pts) - 2 and _along(a, b, pos) >= 1.0:
            chi_d = math.atan2(b[0] - pos[0], b[1] - pos[1])  # overshot the end: head back to it
        # taper so the vessel can stop at the goal: v = sqrt(2 a d), never above cruise
        v = min(self.p.speed_mps, math.sqrt(2 * self.p.max_accel_mps2 * max(
            0.0, goal_d - 0.5 * self.p.goal_radius_m)))
        return Command(chi_d % (2 * math.pi), v)

    def _loiter(self, pos: EN, heading_rad: float) -> Command:
        dx, dy = pos[0] - self.home[0], pos[1] - self.home[1]
        r = math.hypot(dx, dy)
        bearing_out = math.atan2(dx, dy)  # from home to the vessel
        tangent = bearing_out + math.pi / 2  # clockwise circle
        # steer in when outside the circle and out when inside, like LOS on a circle
        chi_d = tangent + math.atan2(r - self.p.loiter_radius_m, self.p.lookahead_m)
        return Command(chi_d % (2 * math.pi), min(self.p.speed_mps, 1.0))


def _along(a: EN, b: EN, pos: EN) -> float:
    """Fraction of segment a→b covered by the projection of ``pos`` on it."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    len2 = dx * dx + dy * dy
    if len2 == 0.0:  # a one-point path at the vessel's position: covered (then "arrived")
        return 1.0
    return ((pos[0] - a[0]) * dx + (pos[1] - a[1]) * dy) / len2


def _nearest_segment(pts: list[EN], pos: EN) -> int:
    best, best_d = 0, math.inf
    for i in range(len(pts) - 1):
        t = min(1.0, max(0.0, _along(pts[i], pts[i + 1], pos)))
        q = (pts[i][0] + t * (pts[i + 1][0] - pts[i][0]), pts[i][1] + t * (pts[i + 1][1] -
                                                                          pts[i][1]))
        d = math.dist(q, pos)
        if d < best_d - 1e-9:
            best, best_d = i, d
    return best
