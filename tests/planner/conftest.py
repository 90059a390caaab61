"""Planner test fixtures: kernels compiled once per process, charts loaded once per session."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import pytest

from services.planner import planning
from usv import chart as chart_mod


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled() -> None:
    planning.warm_up()  # numba JIT (or its disk cache) once, not inside the first test


@cache
def _chart(path: str) -> chart_mod.Chart:
    return chart_mod.load(path)


@pytest.fixture
def plymouth_500(shared: Path) -> chart_mod.Chart:
    return _chart(str(shared / "data/plymouth/plymouth_500.png"))


@pytest.fixture
def default_chart() -> chart_mod.Chart:
    return _chart("default")
