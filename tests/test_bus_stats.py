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
