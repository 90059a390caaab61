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
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

from usv.settings import check, check_in, typed, unknown_keys

KINDS = ("multipath", "outage", "jump", "compass", "freeze")
_FIELDS = {
    "common": {"kind", "start_s", "end_s", "region_xy", "within_m", "report", "name"},
    "multipath": {"range_m", "extra_m", "tau_s"},
    "outage": set(),
    "jump": {"offset_en_m"},
    "compass": {"offset_deg", "noise_deg"},
    "freeze": set(),
}
# the rule (usv/settings.py's: never a bool or a string, NaN fails every one) of each numeric
# field, called with (its name, its value)
_NUMBERS: dict[str, Callable[[str, object], None]] = {
    "start_s": partial(check, rule="non-negative", note="sim time starts at 0"),
    "end_s": partial(check_in, lo=0.0, hi=math.inf, low_open=True, note="inf: never"),
    **dict.fromkeys(("within_m", "range_m", "tau_s"), partial(check, rule="positive")),
    **dict.fromkeys(("extra_m", "noise_deg"), partial(check, rule="non-negative")),
    "offset_deg": partial(check, rule="finite"),
}
_VECTORS = {"region_xy": (4, "[x0, y0, x1, y1]"), "offset_en_m": (2, "[east, north]")}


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
    def from_table(cls, t: Any) -> Episode:
        """An episode from its TOML table; ``ValueError`` naming the field for anything else
        (a wrong type, NaN, a sign that means nothing, an unknown key): checked here, a bad
        value would otherwise disable a GPS or an episode silently, or crash the loop."""
        if not isinstance(t, Mapping):
            raise ValueError(f"an episode is a table with a kind, got {t!r}")
        kind = t.get("kind")
        if not isinstance(kind, str) or kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        known = _FIELDS["common"] | _FIELDS[kind]
        # not hyphens: an episode's fields have no flags, and start-s would then be ignored
        if unknown := unknown_keys(t, known, hyphens=False):
            raise ValueError(f"{kind}: unknown fields {unknown}; known: {sorted(known)}")
        kw: dict[str, Any] = {"kind": kind}
        for k, v in t.items():
            if k in ("report", "name"):
                tp = bool if k == "report" else str
                if not typed(tp, v):
                    raise ValueError(f"{kind}: {k} must be a {tp.__name__}, got {v!r}")
                kw[k] = v
            elif k in _VECTORS:
                n, what = _VECTORS[k]
                if not isinstance(v, (list, tuple)) or len(v) != n:
                    raise ValueError(f"{kind}: {k} must be {what}, got {v!r}")
                for i, x in enumerate(v):
                    check(f"{kind}: {k}[{i}]", x, "finite")
                kw[k] = tuple(float(x) for x in v)
            elif k in _NUMBERS:
                _NUMBERS[k](f"{kind}: {k}", v)
                kw[k] = float(v)
        if "region_xy" in kw:
            x0, y0, x1, y1 = kw["region_xy"]
            kw["region_xy"] = (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))
        ep = cls(**kw)
        if ep.end_s <= ep.start_s:
            raise ValueError(f"{kind}: end_s must be after start_s")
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
    # (episode index, σ here, τ) of each active multipath episode, in episode order: each is its
    # own coloured process (sensor_models.GpsModel), so overlapping ones add with their own τ
    multipath: tuple[tuple[int, float, float], ...] = ()
    compass_offset_deg: float = 0.0
    compass_noise_deg: float = 0.0
    reported_extra_m: float = 0.0  # extra error the receiver admits to (report = true)
    active: tuple[str, ...] = ()


def effects(episodes: Iterable[Episode], t_s: float, cell_xy: tuple[float, float],
            land_m: float) -> Effects:
    fx = Effects()
    rep2, names, mp = 0.0, [], []
    oe, on = 0.0, 0.0
    for i, ep in enumerate(episodes):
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
            mp.append((i, s, ep.tau_s))
            if ep.report:
                rep2 += s * s
        elif ep.kind == "compass":
            fx.compass_offset_deg += ep.offset_deg
            fx.compass_noise_deg = math.hypot(fx.compass_noise_deg, ep.noise_deg)
    fx.gps_offset_en_m = (oe, on)
    fx.multipath = tuple(mp)
    fx.reported_extra_m = math.sqrt(rep2)
    fx.active = tuple(names)
    return fx


def parse(tables: Iterable[Mapping[str, Any]]) -> list[Episode]:
    return [Episode.from_table(t) for t in tables]
