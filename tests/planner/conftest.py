"""Planner test fixtures: kernels compiled once per process, charts loaded once per session."""

from __future__ import annotations

from collections.abc import Iterator
from functools import cache
from pathlib import Path

import pytest
import zenoh

from services.planner import planning
from services.planner.service import PlannerService
from services.planner.settings import PlannerSettings
from tests.planner.test_planner_service import lagoon_chart
from usv import chart as chart_mod
from usv.bus import Bus
from usv.session import ZenohSettings, open_session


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


@pytest.fixture
def make_svc(router: str, tmp_path) -> Iterator:
    """make_svc(namespace="", **settings) → a PlannerService on the lagoon chart, not started:
    tests call its entry points (handle, decide, queries) directly."""
    sessions: list[zenoh.Session] = []
    lagoon_chart(tmp_path / "lagoon.png")

    def make(namespace: str = "", **kw) -> PlannerService:
        session = open_session(ZenohSettings(connect=[router]))
        sessions.append(session)
        s = PlannerSettings(chart=str(tmp_path / "lagoon.png"), **kw)
        return PlannerService(s, Bus(session, namespace))

    yield make
    for s in sessions:
        s.close()
