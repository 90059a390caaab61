"""A simulated vessel on land is reported: health detail ``aground`` and one warning."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from services.sensors.settings import SensorsSettings
from services.sensors.sim.engine import Simulation


def test_steps_on_land_are_counted_and_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    probe = Simulation(SensorsSettings())
    ys, xs = np.nonzero(probe.chart.free == 0)
    # started at rest on a land cell (the start is not checked against land): every step
    sim = Simulation(SensorsSettings(start_xy=[float(xs[0]), float(ys[0])],
                                     start_speed_mps=0.0), probe.chart)
    with caplog.at_level(logging.WARNING, logger="services.sensors.sim.engine"):
        for _ in range(20):
            sim.step()
    assert sim.details()["aground"] == 20
    assert [r.getMessage() for r in caplog.records] == [
        f"vessel aground at t=0.00 s: true position on land cell ({xs[0]}, {ys[0]})"]


def test_a_vessel_at_sea_is_not_aground() -> None:
    sim = Simulation(SensorsSettings(seed=1))
    for _ in range(200):
        sim.step()
    assert sim.details()["aground"] == 0
