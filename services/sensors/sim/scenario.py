"""Reading the simulation's setup from settings: chart, start point, degradation episodes.

A scenario file is TOML with ``[[sensors.degradation]]`` tables (so the same file can be passed
to the whole vessel with ``--settings``) or bare ``[[degradation]]`` tables.
"""

from __future__ import annotations

import tomllib

from services.sensors.settings import SensorsSettings
from services.sensors.sim.degradation import Episode, parse
from usv import chart as chart_mod
from usv.paths import resolve


def episodes(s: SensorsSettings) -> list[Episode]:
    tables = list(s.degradation)
    if s.scenario:
        data = tomllib.loads(resolve(s.scenario).read_text())
        tables = list(data.get("sensors", {}).get("degradation", [])) + \
            list(data.get("degradation", [])) + tables
    return parse(tables)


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
