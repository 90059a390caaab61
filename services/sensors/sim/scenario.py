"""Reading the simulation's setup from settings: chart, start point, degradation episodes.

A scenario file is TOML with ``[[sensors.degradation]]`` tables (so the same file can be passed
to the whole vessel with ``--settings``) or bare ``[[degradation]]`` tables. Its other tables
are other services' settings; the sensors service reads only the episodes, but refuses a table
or a ``[sensors]`` key it does not know (a misspelt ``[[sensors.degradaton]]`` would otherwise
give a "degraded" run with no degradation).
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Sequence
from typing import Any

from services.sensors.settings import SensorsSettings
from services.sensors.sim.degradation import Episode
from usv import chart as chart_mod
from usv.paths import resolve
from usv.settings import SERVICES, SHARED, unknown_keys

_TOP = sorted({"degradation", SHARED, *SERVICES})  # the tables a scenario file may have
_SENSORS = sorted(f.name for f in dataclasses.fields(SensorsSettings))


def _closed(where: str, table: Any, known: Sequence[str]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ValueError(f"{where} must be a table, got {table!r}")
    if unknown := unknown_keys(table, known):  # as usv/settings.py reads [sensors]: hyphens too
        raise ValueError(f"{where}: unknown {', '.join(map(repr, unknown))}; known: "
                         f"{', '.join(known)}")
    return table


def _tables(where: str, v: Any) -> list[tuple[str, Any]]:
    """(label, entry) per entry of an array of tables."""
    if not isinstance(v, list):
        raise ValueError(f"{where} must be an array of tables ([[...]]), got {v!r}")
    return [(f"{where} #{i}", t) for i, t in enumerate(v, 1)]


def episodes(s: SensorsSettings) -> list[Episode]:
    """The scenario file's episodes, then the settings' own; ``ValueError`` naming the file,
    the episode and the field for a bad one, and for two outages at once or an episode that
    starts at or after ``duration_s`` (it would never be in force)."""
    labelled: list[tuple[str, Any]] = []
    if s.scenario:
        path = resolve(s.scenario)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"scenario {path}: {exc}") from None
        _closed(f"scenario {path}", data, _TOP)
        sensors = _closed(f"scenario {path}: [sensors]", data.get("sensors", {}), _SENSORS)
        labelled += _tables(f"scenario {path}: [[sensors.degradation]]",
                            sensors.get("degradation", []))
        labelled += _tables(f"scenario {path}: [[degradation]]", data.get("degradation", []))
    labelled += _tables("settings: [[sensors.degradation]]", s.degradation)
    out: list[tuple[str, Episode]] = []
    for label, t in labelled:
        try:
            out.append((label, Episode.from_table(t)))
        except ValueError as exc:
            raise ValueError(f"{label}: {exc}") from None
    _check_schedule(out, s.duration_s)
    return [ep for _, ep in out]


def _check_schedule(eps: list[tuple[str, Episode]], duration_s: float) -> None:
    if duration_s > 0:  # the last step is at duration_s (engine.end_ns): start_s = it is in force
        for label, ep in eps:
            if ep.start_s > duration_s:
                raise ValueError(f"{label}: starts at start_s = {ep.start_s:g}, after "
                                 f"duration_s = {duration_s:g}: it would never be in force")


def load_chart(s: SensorsSettings) -> chart_mod.Chart:
    return chart_mod.load(s.chart)  # "default", or a path resolved as usv/paths.py says


def start_cell(s: SensorsSettings, chart: chart_mod.Chart) -> tuple[float, float]:
    """The start as a cell centre (x + 0.5, y + 0.5)."""
    if s.start_xy:
        if len(s.start_xy) != 2:
            raise ValueError("start_xy is two numbers: x, y (grid cells)")
        x, y = s.start_xy
    else:
        xy = chart.sidecar.get("paper_start_xy") or chart.sidecar.get("default_start_xy")
        if not xy:
            raise ValueError(f"chart {chart.name} has no paper_start_xy/default_start_xy: "
                             "set start_xy")
        x, y = xy
    if not chart.geo.contains_cell(x, y):
        raise ValueError(f"start cell ({x}, {y}) is off the {chart.name} chart")
    return float(int(x)) + 0.5, float(int(y)) + 0.5
