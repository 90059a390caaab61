"""Degradation episodes of the simulated sensors: when and where each one is in force.

Pure. An episode is a TOML table (``[[sensors.degradation]]``) with a ``kind`` and optional
limits in time and space; it is active while every limit given holds:

    kind      "multipath" | "outage" | "jump" | "compass" | "freeze"
    start_s   sim time it starts (default 0)          end_s  sim time it ends (default never)
    region_xy [x0, y0, x1, y1] grid cells: only while the true position is inside this box
    within_m  only while the true position is closer than this to land (chart distance map)

Kind-specific fields:
    multipath  range_m (50): extra GPS noise grows from 0 at range_m from land to extra_m (6) at
               the shore, linearly: sigma = extra_m * max(0, 1 - d / range_m); tau_s (5): its
               correlation time (multipath errors are coloured, not white)
    outage     (none): no GPS fix is produced
    jump       offset_en_m [east, north] (50, 0): added to every GPS fix (spoofing)
    compass    offset_deg (20): added to the heading; noise_deg (0): extra white noise, 1-sigma
    freeze     (none): the receiver repeats the position of its last fix before the episode,
               bit for bit, while its speed and course (Doppler) stay live: a receiver whose
               position output stuck
Any kind takes ``report = true`` to let the receiver's reported accuracy include the extra
error (default false: like most receivers, the simulated one does not notice).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

KINDS = ("multipath", "outage", "jump", "compass", "freeze")
_FIELDS = {
    "common": {"kind", "start_s", "end_s", "region_xy", "within_m", "report", "name"},
    "multipath": {"range_m", "extra_m", "tau_s"},
    "outage": set(),
    "jump": {"offset_en_m"},
    "compass": {"offset_deg", "noise_deg"},
    "freeze": set(),
}


@dataclass(frozen=True)
class Episode:
    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    region_xy: tuple[float, float, float, float] | None = None
    within_m: float | None = None
    report: bool = False
    name: str = ""
    range_m: float = 50.0
    extra_m: float = 6.0
    tau_s: float = 5.0
    offset_en_m: tuple[float, float] = (50.0, 0.0)
    offset_deg: float = 20.0
    noise_deg: float = 0.0

    @classmethod
    def from_table(cls, t: Mapping[str, Any]) -> Episode:
        kind = t.get("kind")
        if kind not in KINDS:
            raise ValueError(f"degradation: kind must be one of {KINDS}, got {kind!r}")
        unknown = set(t) - _FIELDS["common"] - _FIELDS[kind]
        if unknown:
            raise ValueError(f"degradation {kind}: unknown fields {sorted(unknown)}")
        kw: dict[str, Any] = {k: v for k, v in t.items()}
        if "region_xy" in kw:
            r = [float(v) for v in kw["region_xy"]]
            if len(r) != 4:
                raise ValueError("degradation: region_xy is [x0, y0, x1, y1]")
            kw["region_xy"] = (min(r[0], r[2]), min(r[1], r[3]), max(r[0], r[2]),
                               max(r[1], r[3]))
        if "offset_en_m" in kw:
            o = [float(v) for v in kw["offset_en_m"]]
            if len(o) != 2:
                raise ValueError("degradation: offset_en_m is [east, north]")
            kw["offset_en_m"] = (o[0], o[1])
        for k in ("start_s", "end_s", "within_m", "range_m", "extra_m", "tau_s", "offset_deg",
                  "noise_deg"):
            if k in kw:
                kw[k] = float(kw[k])
        ep = cls(**kw)
        if ep.end_s <= ep.start_s:
            raise ValueError(f"degradation {kind}: end_s must be after start_s")
        if ep.range_m <= 0 or ep.tau_s <= 0:
            raise ValueError(f"degradation {kind}: range_m and tau_s must be positive")
        return ep

    def active(self, t_s: float, cell_xy: tuple[float, float], land_m: float) -> bool:
        if not (self.start_s <= t_s < self.end_s):
            return False
        if self.region_xy is not None:
            x0, y0, x1, y1 = self.region_xy
            if not (x0 <= cell_xy[0] <= x1 and y0 <= cell_xy[1] <= y1):
                return False
        return self.within_m is None or land_m < self.within_m

    def multipath_sigma_m(self, land_m: float) -> float:
        return self.extra_m * max(0.0, 1.0 - land_m / self.range_m)


@dataclass
class Effects:
    """What the active episodes do to the sensors at one instant."""

    gps_out: bool = False
    gps_frozen: bool = False  # the position repeats the last one before the freeze
    gps_offset_en_m: tuple[float, float] = (0.0, 0.0)
    multipath_sigma_m: float = 0.0  # combined (root-sum-square) extra coloured noise
    multipath_tau_s: float = 5.0
    compass_offset_deg: float = 0.0
    compass_noise_deg: float = 0.0
    reported_extra_m: float = 0.0  # extra error the receiver admits to (report = true)
    active: tuple[str, ...] = ()


def effects(episodes: Iterable[Episode], t_s: float, cell_xy: tuple[float, float],
            land_m: float) -> Effects:
    fx = Effects()
    mp2, rep2, names = 0.0, 0.0, []
    oe, on = 0.0, 0.0
    for ep in episodes:
        if not ep.active(t_s, cell_xy, land_m):
            continue
        names.append(ep.name or ep.kind)
        if ep.kind == "outage":
            fx.gps_out = True
        elif ep.kind == "freeze":
            fx.gps_frozen = True
        elif ep.kind == "jump":
            oe, on = oe + ep.offset_en_m[0], on + ep.offset_en_m[1]
            if ep.report:
                rep2 += ep.offset_en_m[0] ** 2 + ep.offset_en_m[1] ** 2
        elif ep.kind == "multipath":
            s = ep.multipath_sigma_m(land_m)
            mp2 += s * s
            fx.multipath_tau_s = ep.tau_s
            if ep.report:
                rep2 += s * s
        elif ep.kind == "compass":
            fx.compass_offset_deg += ep.offset_deg
            fx.compass_noise_deg = math.hypot(fx.compass_noise_deg, ep.noise_deg)
    fx.gps_offset_en_m = (oe, on)
    fx.multipath_sigma_m = math.sqrt(mp2)
    fx.reported_extra_m = math.sqrt(rep2)
    fx.active = tuple(names)
    return fx


def parse(tables: Iterable[Mapping[str, Any]]) -> list[Episode]:
    return [Episode.from_table(t) for t in tables]
