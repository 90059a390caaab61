"""Messages the codec accepts but a Foxglove conversion cannot take (a finite number whose square
or product is infinite, an empty PNG) are counted and logged as rejections, their raw message is
still recorded and the monitor keeps running; an exception of one message's handling never ends
the service loop."""

from __future__ import annotations

import base64
import logging
import time

import cv2
import numpy as np
import pytest
from conftest import wait_until
from monitor_helpers import (
    Watcher,
    as_json,
    example,
    log_tail,
    publishers,
    put,
    read_all,
    spawn_monitor,
)

from schemas.registry import CR, FUSED, GPS, MAP
from services.monitor import service
from services.monitor.settings import MonitorSettings
from usv import procs
from usv.codec import encode
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings, open_session

_, _PNG = cv2.imencode(".png", np.full((2, 2), 255, np.uint8))
PNG_2X2 = base64.b64encode(_PNG.tobytes()).decode()


def test_unconvertible_messages_are_rejected_recorded_and_survived(router, tmp_path) -> None:
    session = open_session(ZenohSettings(connect=[router]))
    watcher = Watcher(session)
    mon, log_dir = spawn_monitor(router, tmp_path)
    mon_log = tmp_path / "monitor.log"
    try:
        assert wait_until(watcher.ready, 20), log_tail(mon_log)
        pubs = publishers(session, [GPS, MAP, FUSED])
        gps = [dict(example(GPS, 0), accuracy_m=1e200),  # variance 1e400: infinite
               example(GPS, 1)]
        maps = [dict(example(MAP, 0), png_b64=""),  # cv2.error in imdecode
                dict(example(MAP, 1), width=2, height=2, cell_m=1e308,  # pose -1e308 * 2 / 2
                     png_b64=PNG_2X2),
                dict(example(MAP, 2), width=2, height=2, cell_m=1.0, png_b64=PNG_2X2)]
        for m in gps:
            put(pubs[GPS.name], GPS, m)
        for m in maps:
            put(pubs[MAP.name], MAP, m)
        put(pubs[FUSED.name], FUSED, example(FUSED, 0))  # after them: still handled
        want = {"foxglove.LocationFix: not convertible": 1, "foxglove.Grid: not convertible": 2}
        assert wait_until(lambda: mon.poll() is not None or watcher.health["rejected"] == want
                          and watcher.health["details"]["written"] >= 6, 20), (
            watcher.health, log_tail(mon_log))
        assert mon.poll() is None, log_tail(mon_log)
        assert procs.stop(mon) < 2.0 and mon.returncode == 0, log_tail(mon_log)
    finally:
        procs.stop(mon)
        session.close()
    records, readers = read_all(log_dir)
    assert all(r.complete for r in readers)
    # every original message is recorded, the unconvertible ones too
    assert [as_json(r) for r in records if r.topic == GPS.key] == gps
    assert [as_json(r) for r in records if r.topic == MAP.key] == maps
    assert [as_json(r) for r in records if r.topic == FUSED.key] == [example(FUSED, 0)]
    # only the convertible ones have a Foxglove message
    assert len([r for r in records if r.topic == "/foxglove/gps"]) == 1
    assert len([r for r in records if r.topic == "/foxglove/map"]) == 1
    assert len([r for r in records if r.topic == "/foxglove/fused"]) == 1
    text = mon_log.read_text()
    assert "rejected foxglove.Grid: not convertible" in text
    assert "rejected foxglove.LocationFix: not convertible" in text


def test_an_exception_handling_one_message_does_not_end_the_loop(
        router, tmp_path, monkeypatch, caplog: pytest.LogCaptureFixture) -> None:
    rt = ServiceRuntime("monitor", ZenohSettings(connect=[router]), handle_signals=False)
    rt.__enter__()
    mon = service.Monitor(MonitorSettings(log_dir=str(tmp_path / "logs")), rt)
    seen: list[float] = []

    def on_cr(m: dict, recv_ns: int) -> list:  # a bug in a rule, hit by one message
        seen.append(m["cr_pct"])
        if m["cr_pct"] == 50.0:
            raise RuntimeError("a bug")
        return []

    monkeypatch.setitem(mon._handlers, CR.name, on_cr)
    sent = [dict(example(CR, i), cr_pct=cr) for i, cr in enumerate([90.0, 50.0, 91.0])]
    try:
        mon.start()
        for m in sent:
            mon._q.append((CR.key, encode(CR.schema, m), time.time_ns(), time.monotonic()))
        with caplog.at_level(logging.ERROR):
            while mon.step():
                pass
        assert seen == [90.0, 50.0, 91.0]  # the message after it was handled too
        assert rt.bus.stats.rejected["confidence_rate: handling failed"] == 1
        [err] = [r for r in caplog.records if r.exc_info]  # logged once, with its traceback
        assert "RuntimeError: a bug" in caplog.text and CR.key in err.getMessage()
    finally:
        mon.close()
        rt.__exit__(None, None, None)
    records, _ = read_all(tmp_path / "logs")
    assert [as_json(r) for r in records if r.topic == CR.key] == sent  # all recorded
