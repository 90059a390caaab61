"""The service's restart loop around a driver (base.supervise): the back-off after a crash."""

from __future__ import annotations

import threading
from pathlib import Path

from driver_harness import Collected

from schemas.registry import GPS
from services.sensors.drivers.base import (
    HEALTHY_RUN_S,
    PUBLISHING_RUN_S,
    Driver,
    DriverContext,
    Spells,
    supervise,
)
from services.sensors.drivers.nmea import NmeaDriver
from services.sensors.settings import SensorsSettings


def _nmea(body: str) -> str:
    x = 0
    for ch in body[1:]:
        x ^= ord(ch)
    return f"{body}*{x:02X}"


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
    assert _waits(7, emits=True, run_s=PUBLISHING_RUN_S) == [0.5] * 7


def test_a_driver_that_publishes_and_crashes_at_once_still_backs_off() -> None:
    # else a restart every 0.5 s, a traceback each, for ever
    assert _waits(7, emits=True, run_s=0.1) == [0.5, 1.0, 2.0, 4.0, 8.0, 10.0, 10.0]


def test_a_long_run_starts_the_back_off_again() -> None:
    assert _waits(3, emits=False, run_s=HEALTHY_RUN_S) == [0.5] * 3


def test_a_replay_restarted_after_a_crash_goes_on_where_it_was(tmp_path: Path) -> None:
    # FileSource.open went back to line 1: after a crash every fix was published again, the
    # 5th behind re-anchoring the stamps backwards; and the line that crashed came again
    rmc = "$GPRMC,0947{:02d},A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A"
    log = tmp_path / "day.log"
    log.write_text("".join(_nmea(rmc.format(s)) + "\n" for s in range(30, 42)))
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"file:{log}", replay_speed=0))
    col.ctx.wait = lambda _s: col.stop.is_set()  # type: ignore[method-assign]
    driver = NmeaDriver(col.ctx)
    feed, fed = driver.decoder.feed, []

    def crash_once(line: str, recv_s: float) -> list:
        fed.append(line)
        if len(fed) == 6:
            raise RuntimeError("a decoder bug on this line")
        return feed(line, recv_s)

    driver.decoder.feed = crash_once  # type: ignore[method-assign]
    supervise(driver, col.ctx)
    assert driver.finished and len(fed) == 12  # each line once, the crashing one too
    stamps = [m["stamp_ns"] for m in col.of("gps")]
    assert stamps == sorted(set(stamps)) and len(stamps) == 11  # all but 35, which crashed


def test_spells_keep_the_driver_degraded_until_the_last_one_ends() -> None:
    # a line of garbage that also goes silent a while: silence's end is not "running"
    states: list[tuple[str, str | None]] = []
    ctx = DriverContext(SensorsSettings(), threading.Event(), lambda _t, _m: True,
                        lambda _w, _y: None, lambda _t, _h: None,
                        on_state=lambda st: states.append((st, ctx.status.get("error"))))
    sp = Spells(ctx)
    assert sp.begin("garbled", "no valid sentence") and not sp.begin("garbled", "again")
    assert sp.begin("silent", "no data")
    sp.end("silent", "data again")
    sp.end("silent", "data again")  # not lasting: nothing
    sp.end("garbled", "sentences again")
    assert sp.begun == {"garbled": 1, "silent": 1}  # counted once each, before the status
    assert states == [("degraded", "no valid sentence"), ("degraded", "no data"),
                      ("degraded", "no valid sentence"), ("running", None)]
