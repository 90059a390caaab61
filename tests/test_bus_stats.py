"""usv/bus.py's rejection counter: every rejection counted, the log line bounded."""

from __future__ import annotations

import logging

from usv.bus import REASON_CHARS, Stats


def test_a_huge_reason_is_counted_and_logged_cut(caplog) -> None:
    s = Stats()
    with caplog.at_level(logging.WARNING, logger="usv.bus"):
        s.reject("nmea: bad or missing checksum", "$GPGGA," + "1" * 60_000)
        s.reject("nmea: bad or missing checksum", "again, within the second: not logged")
    assert s.snapshot()["rejected"] == {"nmea: bad or missing checksum": 2}
    (rec,) = caplog.records
    assert len(rec.getMessage()) < REASON_CHARS + 120
    assert rec.getMessage().endswith("(60007 characters)")


def test_a_queue_of_one_logs_its_next_overflow_after_draining(caplog) -> None:
    # queue_max = 1 (the monitor's settings allow it): "at most half full" was 0, never met
    # after a put, so every overflow but the first went unlogged
    from usv.bus import Overflow

    o = Overflow("q", 1)
    with caplog.at_level(logging.WARNING, logger="usv.bus"):
        o.drop()
        o.drop()  # the same overflow
        o.queued(1)  # drained: there was room for one
        o.drop()
    assert o.dropped == 3 and caplog.text.count("q full (1 messages)") == 2


def test_each_kind_is_logged_once_a_second_of_its_own(caplog, monkeypatch) -> None:
    # "at most once a second per kind": a second kind within that second is still logged
    import types

    from usv import bus

    now = [1000.0]  # the bus's clock, not the machine's: no timing in the verdict
    monkeypatch.setattr(bus, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    s = Stats()
    with caplog.at_level(logging.WARNING, logger="usv.bus"):
        s.reject("gps_fix: malformed", "x")
        now[0] += 0.5
        s.reject("imu: late", "y")
        s.reject("gps_fix: malformed", "again")
        now[0] += 0.6  # a second after the first: that kind is due again, not the other
        s.reject("gps_fix: malformed", "later")
        s.reject("imu: late", "again")
    assert s.snapshot()["rejected"] == {"gps_fix: malformed": 3, "imu: late": 2}
    assert [r.getMessage() for r in caplog.records] == [
        "rejected gps_fix: malformed (1 so far): x", "rejected imu: late (1 so far): y",
        "rejected gps_fix: malformed (3 so far): later"]
