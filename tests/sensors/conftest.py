"""Fixtures of the sensors tests (helpers in driver_harness.py)."""

from __future__ import annotations

import pytest
from driver_harness import Collected

from services.sensors.settings import SensorsSettings


@pytest.fixture

def collect():
    made: list[Collected] = []

    def make(settings: SensorsSettings) -> Collected:
        c = Collected(settings)
        made.append(c)
        return c

    yield make
    for c in made:
        c.stop.set()
