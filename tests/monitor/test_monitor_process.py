"""The monitor as a real process on a real router, fed by a real publisher: what was published is
what is in the file (counts, schemas, order); SIGTERM finishes the file; after SIGKILL the file
reads up to the last flush; an unwritable folder degrades the service instead of killing it;
scripted CR / risk sequences and a lost service raise alerts that are published and recorded."""

from __future__ import annotations

import json
import re
import signal
import time

import pytest
from conftest import wait_until
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.reader import NonSeekingReader, make_reader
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

from schemas.registry import ALERTS, CR, FUSED, GPS, IMU, MAP, PATH, RISK, TRUTH, load_schema
from services.monitor.logfiles import recover
from usv import procs
from usv.codec import encode
from usv.session import ZenohSettings, open_session

TOPICS = [IMU, GPS, TRUTH, FUSED, CR, PATH, RISK, MAP]


@pytest.fixture
def session(router):
    s = open_session(ZenohSettings(connect=[router]))
    yield s
    s.close()


def test_file_holds_what_was_published_in_order(router, session, tmp_path) -> None:
    watcher = Watcher(session)
    mon, log_dir = spawn_monitor(router, tmp_path)
    try:
        assert wait_until(watcher.ready, 20), (tmp_path / "monitor.log").read_text()
        pubs = publishers(session, TOPICS)
        sent: dict[str, list[dict]] = {t.key: [] for t in TOPICS}
        for i in range(200):
            for t in TOPICS:
                m = example(t, i)
                put(pubs[t.name], t, m)
                sent[t.key].append(m)
        pubs[IMU.name].put(b"\xc1 not msgpack")  # rejected and counted, not recorded
        assert wait_until(lambda: watcher.health["details"]["written"] >= 200 * len(TOPICS),
                          20)
        # "written" counts the derived /foxglove records too: it reaches 1600 with messages
        # still queued, which a stop then writes raw, without theirs (160-190 of 200 /foxglove/
        # fused on a loaded machine); the foxglove counts below need the queue handled first
        heard = watcher.heard
        assert wait_until(lambda: watcher.drained_since(heard), 20), watcher.health
        elapsed = procs.stop(mon)
        assert mon.returncode == 0 and elapsed < 2.0
    finally:
        procs.stop(mon)
    records, readers = read_all(log_dir)
    assert len(readers) == 1 and readers[0].complete
    for t in TOPICS:
        got = [as_json(r) for r in records if r.topic == t.key]
        assert got == sent[t.key], t.key  # every message, identical, in publish order
    # stamps kept: publish_time is the message's stamp, log_time the receive time
    imu = [r for r in records if r.topic == IMU.key]
    assert [r.publish_time for r in imu] == [m["stamp_ns"] for m in sent[IMU.key]]
    assert all(abs(r.log_time - time.time_ns()) < 120e9 for r in imu)
    # one schema per channel, the JSON Schema file itself
    with open(readers[0].path, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for t in TOPICS:
        sc = topics[t.key]
        assert (sc.name, sc.encoding) == (f"usv.{t.schema}", "jsonschema")
        assert json.loads(sc.data) == load_schema(t.schema)
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    assert topics["/foxglove/fused"].name == "foxglove.LocationFix"
    assert topics["/foxglove/truth"].name == "foxglove.LocationFix"
    assert topics["/foxglove/path"].name == "foxglove.GeoJSON"
    assert topics["/foxglove/vessel"].name == "foxglove.GeoJSON"
    assert topics["/foxglove/map"].name == "foxglove.Grid"
    assert topics["/foxglove/alerts"].name == "foxglove.Log"  # RA 0 -> 1 in the example
    counts = summary.statistics.channel_message_counts
    by_topic = {c.topic: counts.get(c.id, 0) for c in summary.channels.values()}
    assert by_topic["/foxglove/fused"] == 200 and by_topic["/foxglove/map"] == 200
    assert watcher.health["rejected"] == {"imu_sample: malformed": 1}


def test_sigkill_loses_at_most_the_last_second(router, session, tmp_path) -> None:
    watcher = Watcher(session)
    mon, log_dir = spawn_monitor(router, tmp_path)
    try:
        assert wait_until(watcher.ready, 20)
        pubs = publishers(session, [IMU])
        sent: list[tuple[float, dict]] = []
        # 3.6 s: the kill falls mid-way between two flushes (the first health message, which
        # the test waits for, comes about when the first flush does)
        t_end = time.monotonic() + 3.6
        i = 0
        while time.monotonic() < t_end:
            m = example(IMU, i)
            put(pubs[IMU.name], IMU, m)
            sent.append((time.monotonic(), m))
            i += 1
            time.sleep(0.002)
        t_kill = time.monotonic()
        procs.stop(mon, signal.SIGKILL)
    finally:
        procs.stop(mon)
    [path] = sorted(log_dir.glob("*.mcap"))
    # the mcap library's own streaming reader reads the unfinished file up to the cut
    got = []
    with pytest.raises(EndOfFile), open(path, "rb") as f:
        for _, ch, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
            if ch.topic == IMU.key:
                got.append(json.loads(msg.data))
    assert got == [m for _, m in sent[:len(got)]]  # a prefix: nothing out of order or invented
    # the defaults read nothing of it, as docs/monitor.md warns: time order needs the whole file
    in_time_order = []
    with pytest.raises(EndOfFile), open(path, "rb") as f:
        in_time_order += NonSeekingReader(f).iter_messages()
    assert in_time_order == []
    with pytest.raises(RecordLengthLimitExceeded), open(path, "rb") as f:
        list(make_reader(f).iter_messages())
    lost = [t for t, _ in sent[len(got):]]
    # the promise: at most the last second (flush period 1 s) is lost. Every message is on disk
    # within 1 s of its receipt, so the first one missing was published (the times in ``sent``
    # are taken after each put, i.e. before receipt) less than 1 s before the kill.
    assert lost, "the kill was meant to cut an unflushed chunk"
    assert lost[0] >= t_kill - 1.0, (len(sent), len(got), t_kill - lost[0])
    fixed = tmp_path / "fixed.mcap"
    r = recover(path, fixed)
    with open(fixed, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == r["messages"] >= len(got)


def test_unwritable_log_dir_degrades_but_keeps_running(router, session, tmp_path) -> None:
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    watcher = Watcher(session)
    mon = procs.spawn_service("monitor", router, extra=["--log-dir", str(blocker / "logs")],
                              log=tmp_path / "monitor.log")
    try:
        assert wait_until(lambda: watcher.health and watcher.health["state"] == "degraded", 20)
        assert "cannot open" in watcher.health["details"]["recorder_error"]
        assert wait_until(lambda: any(a["kind"] == "recorder" for a in watcher.alerts), 10)
        [a] = [a for a in watcher.alerts if a["kind"] == "recorder"]
        assert a["level"] == "error"
        time.sleep(2.0)
        assert mon.poll() is None  # still running: no crash loop
        assert len([a for a in watcher.alerts if a["kind"] == "recorder"]) == 1
        assert procs.stop(mon) < 2.0 and mon.returncode == 0
    finally:
        procs.stop(mon)
    assert "cannot open" in (tmp_path / "monitor.log").read_text()


def test_scripted_alerts_are_published_and_recorded(router, session, tmp_path) -> None:
    watcher = Watcher(session)
    # CR must stay at A + 2 for 10 ms of sensor time (one step of the script) to clear low_cr
    mon, log_dir = spawn_monitor(router, tmp_path, "--cr-tolerant-pct", "80", "--cr-clear-s",
                                 "0.01")
    fusion = procs.spawn_service("fusion", router, log=tmp_path / "fusion.log")
    try:
        assert wait_until(watcher.ready, 20)
        assert wait_until(lambda: "fusion" in watcher.health["details"]["alive"], 20)
        pubs = publishers(session, [RISK, CR])
        for i, ra in enumerate([0, 1, 2, 3, 2, 0]):
            put(pubs[RISK.name], RISK, dict(example(RISK, i), ra=ra))
        for i, cr in enumerate([90.0, 85.0, 70.0, 60.0, 81.0, 95.0, 96.0]):
            put(pubs[CR.name], CR, dict(example(CR, i), cr_pct=cr))
        procs.stop(fusion, signal.SIGKILL)  # its liveliness token goes with its session
        assert wait_until(lambda: any(a["kind"] == "service_lost" for a in watcher.alerts), 20)
        assert wait_until(lambda: len(watcher.alerts) >= 8, 10), watcher.alerts
        procs.stop(mon)
    finally:
        procs.stop(fusion)
        procs.stop(mon)
    grades = [(a["values"]["ra_from"], a["values"]["ra_to"]) for a in watcher.alerts
              if a["kind"] == "risk_grade_change"]
    assert grades == [(0, 1), (1, 2), (2, 3), (3, 2), (2, 0)]
    cr = [(a["level"], a["values"]["cr_pct"]) for a in watcher.alerts if a["kind"] == "low_cr"]
    # 81 is inside the hysteresis band; 95 starts the 10 ms at A + 2, which 96 completes
    assert cr == [("warning", 70.0), ("info", 96.0)]
    [lost] = [a for a in watcher.alerts if a["kind"] == "service_lost"]
    assert lost["values"] == {"service": "fusion", "clean": False}  # SIGKILL: not clean
    assert lost["level"] == "error"
    records, _ = read_all(log_dir)
    recorded = [as_json(r) for r in records if r.topic == ALERTS.key]
    assert recorded == watcher.alerts  # every alert published is in the file, same order
    logs = [as_json(r) for r in records if r.topic == "/foxglove/alerts"]
    assert len(logs) == len(recorded)


def test_rotation_by_size_and_exclude_in_a_real_run(router, session, tmp_path) -> None:
    watcher = Watcher(session)
    mon, log_dir = spawn_monitor(router, tmp_path, "--rotate-size-mib", "0.02",
                                 "--chunk-kib", "8", "--exclude", "usv/sensors/gps,foxglove/gps")
    try:
        assert wait_until(watcher.ready, 20)
        pubs = publishers(session, [IMU, GPS])
        sent = []
        for i in range(3000):
            m = example(IMU, i)
            put(pubs[IMU.name], IMU, m)
            put(pubs[GPS.name], GPS, example(GPS, i))
            sent.append(m)
        assert wait_until(lambda: watcher.health["details"]["written"] >= 3000, 20)
        procs.stop(mon)
    finally:
        procs.stop(mon)
    records, readers = read_all(log_dir)
    assert len(readers) >= 3 and all(r.complete for r in readers)
    assert [as_json(r) for r in records if r.topic == IMU.key] == sent
    assert not [r for r in records if r.topic in (GPS.key, "/foxglove/gps")]  # excluded
    assert watcher.health["received"]["gps_fix"] == 3000  # still seen (alert rules), not kept


def test_sigterm_writes_a_large_backlog_in_full(router, session, tmp_path) -> None:
    """A burst far faster than the monitor converts, SIGTERM at once: every message the monitor
    received is in the finished file, in order (it writes the rest of its queue raw), exit < 2 s.
    What is still on its way at the stop is recorded as long as it keeps arriving (checked
    in-process, with controlled timing, in test_monitor_shutdown.py); here, on a loaded machine,
    the last of the burst may still be in flight when the monitor stops listening."""
    watcher = Watcher(session)
    mon, log_dir = spawn_monitor(router, tmp_path)
    mon_log = tmp_path / "monitor.log"
    try:
        assert wait_until(watcher.ready, 20)
        pubs = publishers(session, [IMU, FUSED])
        sent: list[tuple[str, dict]] = []
        payloads = []
        for i in range(500):  # 10 IMU samples and one fused state per round, as fusion does
            for j in range(10):
                m = example(IMU, 10 * i + j)
                sent.append((IMU.key, m))
                payloads.append((pubs[IMU.name], encode(IMU.schema, m)))
            m = example(FUSED, i)
            sent.append((FUSED.key, m))
            payloads.append((pubs[FUSED.name], encode(FUSED.schema, m)))
        for pub, p in payloads:  # ~0.05 s: a fraction reaches the monitor's queue meanwhile
            pub.put(p)
        watcher.health = None
        elapsed = procs.stop(mon)
        assert mon.returncode == 0 and elapsed < 2.0, (elapsed, log_tail(mon_log))
        # the runtime's last health message, sent after the file was finished
        assert wait_until(lambda: watcher.health is not None
                          and watcher.health["state"] == "stopping", 5)
    finally:
        procs.stop(mon)
    d = watcher.health["details"]
    assert d["dropped_queue"] == 0 and d["dropped_write"] == 0, d
    records, readers = read_all(log_dir)
    assert all(r.complete for r in readers)
    got = [(r.topic, as_json(r)) for r in records if r.topic in (IMU.key, FUSED.key)]
    # in publish order, nothing invented, nothing missing but (at most) the burst's tail
    assert got == sent[:len(got)], (len(got), len(sent))
    own = [r for r in records if not r.topic.startswith("/foxglove/")
           and r.topic not in (IMU.key, FUSED.key)]
    # messages in = messages in the file
    assert d["received"] == len(got) + len(own), (d, len(got), len(own))
    log_text = mon_log.read_text()
    assert "not written" not in log_text, log_tail(mon_log)  # nothing dropped at the deadline
    # how big the backlog was depends on the machine (a loaded one publishes slower and the
    # monitor keeps up: 498 at the stop in one run); the in-process tests make a sure one
    backlog = re.search(r"shutdown: (\d+) queued messages written \((\d+) queued", log_text)
    print("shutdown backlog:", backlog[0] if backlog else "none")
    if len(got) < len(sent):  # allowed, but said: how much of the tail was still in flight
        print(f"{len(sent) - len(got)} of {len(sent)} messages still in flight at the stop")
