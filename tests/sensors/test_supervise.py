"""The service's restart loop around a driver (base.supervise): the back-off after a crash."""

from __future__ import annotations

import threading

from schemas.registry import GPS
from services.sensors.drivers.base import HEALTHY_RUN_S, Driver, DriverContext, supervise
from services.sensors.settings import SensorsSettings


class Crashing(Driver):
    """Crashes on each run (after publishing one message if ``emits``), ``runs`` times."""

    def __init__(self, ctx: DriverContext, runs: int, emits: bool) -> None:
        super().__init__(ctx)
        self.left, self.emits = runs, emits

    def run(self) -> None:
        self.left -= 1
        if self.left < 0:
            return
        if self.emits:
            self.ctx.emit(GPS, {})
        raise RuntimeError("a bad input the driver did not survive")


def _waits(runs: int, emits: bool, run_s: float = 0.0) -> list[float]:
    """The back-off waits supervise makes for a driver crashing ``runs`` times."""
    waits: list[float] = []
    ctx = DriverContext(SensorsSettings(retry_max_s=10.0), threading.Event(),
                        lambda _t, _m: True, lambda _w, _y: None, lambda _t, _h: None)
    ctx.wait = lambda s: bool(waits.append(s))  # type: ignore[method-assign]
    now = [0.0]

    def clock() -> float:  # each run lasts run_s
        now[0] += run_s
        return now[0]

    supervise(Crashing(ctx, runs, emits), ctx, clock)
    return waits


def test_crashes_in_a_row_back_off_up_to_retry_max_s() -> None:
    assert _waits(7, emits=False) == [0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 10.0]


def test_a_run_that_published_starts_the_back_off_again() -> None:
    # a voyage's occasional crash costs 0.5 s, not retry_max_s once five have happened
    assert _waits(7, emits=True) == [0.5] * 7


def test_a_long_run_starts_the_back_off_again() -> None:
    assert _waits(3, emits=False, run_s=HEALTHY_RUN_S) == [0.5] * 3
