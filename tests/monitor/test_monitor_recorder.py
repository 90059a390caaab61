"""The recorder on its own: what it writes reads back with the mcap library; flushes survive an
unfinished file; rotation; a full disk and an unwritable folder are reported, not raised."""

from __future__ import annotations

import errno
import json
import os
import shutil
import time
from pathlib import Path

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader

from services.monitor.logfiles import LogReader, recover, summarize
from services.monitor.recorder import FLUSH_SLACK_S, Recorder, RecorderConfig
from services.monitor.service import schema_body


def make(tmp_path: Path, **kw) -> tuple[Recorder, list[str]]:
    errors: list[str] = []
    cfg = RecorderConfig(log_dir=str(tmp_path / "logs"), **kw)
    return Recorder(cfg, schema_body, {"namespace": ""}, on_error=errors.append), errors


def put(rec: Recorder, i: int, topic: str = "usv/sensors/imu", latch: bool = False) -> bool:
    msg = {"stamp_ns": i * 20_000_000, "source": "t", "accel_mps2": [0.0, 0.0, 9.81],
           "gyro_radps": [0.0, 0.0, float(i)]}
    return rec.write(topic, "usv.imu_sample", json.dumps(msg).encode(), 10**18 + i * 1000,
                     msg["stamp_ns"], latch=latch)


def test_finished_file_reads_back_with_summary_and_schemas(tmp_path) -> None:
    rec, errors = make(tmp_path)
    assert rec.open()
    for i in range(500):
        assert put(rec, i)
    rec.close()
    with open(rec.files[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 500
        [schema] = summary.schemas.values()
        assert (schema.name, schema.encoding) == ("usv.imu_sample", "jsonschema")
        assert json.loads(schema.data)["$id"] == "urn:usv:schema:imu_sample"
        [channel] = summary.channels.values()
        assert (channel.topic, channel.message_encoding) == ("usv/sensors/imu", "json")
        assert all(c.compression == "lz4" for c in summary.chunk_indexes)
        gyro = [json.loads(m.data)["gyro_radps"][2] for _, _, m in reader.iter_messages()]
        assert gyro == [float(i) for i in range(500)]
        msgs = list(make_reader(open(rec.files[0], "rb")).iter_messages())
        assert msgs[3][2].publish_time == 3 * 20_000_000  # publish_time = stamp_ns
        assert msgs[3][2].log_time == 10**18 + 3000  # log_time = receive time
    assert errors == []


def test_flush_is_due_before_the_oldest_message_is_a_period_old(tmp_path) -> None:
    rec, _ = make(tmp_path, flush_period_s=1.0)
    rec.open()
    t0 = time.monotonic()
    rec.tick(t0)
    n = rec.flushes
    assert rec.write("usv/sensors/imu", "usv.imu_sample", b"{}", 1, 1, received=t0)
    rec.write("usv/sensors/imu", "usv.imu_sample", b"{}", 2, 2, received=t0 + 0.5)
    rec.tick(t0 + 0.7)
    assert rec.flushes == n  # the oldest is 0.7 s old: not yet
    rec.tick(t0 + 1.0 - FLUSH_SLACK_S / 2)  # past the deadline (not exactly on it: float sums)
    assert rec.flushes == n + 1  # on disk before it is 1 s old
    # a message that waited in the monitor's queue counts from its receipt, not its writing
    rec.write("usv/sensors/imu", "usv.imu_sample", b"{}", 3, 3, received=t0 - 5.0)
    rec.tick(t0 + 1.0 - FLUSH_SLACK_S + 0.01)
    assert rec.flushes == n + 2
    rec.close()


def test_flushed_data_survives_an_unfinished_file(tmp_path) -> None:
    rec, _ = make(tmp_path, flush_period_s=0.5)
    rec.open()
    t0 = time.monotonic()
    for i in range(300):
        put(rec, i)
    rec.tick(t0 + 1.0)  # a flush is due: the open chunk is written
    for i in range(300, 310):
        put(rec, i)  # in the open chunk only, as at a SIGKILL
    cut = tmp_path / "cut.mcap"
    shutil.copy(rec.files[0], cut)  # the file as it is on disk now, never finished
    # the mcap library's streaming reader reads everything flushed, then meets the cut
    got = []
    with pytest.raises(EndOfFile):
        with open(cut, "rb") as f:
            for _, _, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                got.append(m)
    assert len(got) == 300
    r = LogReader(cut)
    assert len(list(r.records())) == 300 and not r.complete
    out = tmp_path / "fixed.mcap"
    assert recover(cut, out)["messages"] == 300
    with open(out, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 300
    rec.close()


def test_rotation_by_size_keeps_every_message_and_repeats_latched(tmp_path) -> None:
    rec, _ = make(tmp_path, rotate_size_bytes=20_000, chunk_bytes=4096)
    rec.open()
    put(rec, 0, topic="usv/plan/map", latch=True)
    for i in range(1, 5000):
        put(rec, i)
    rec.close()
    assert len(rec.files) > 1
    per_file = [[r for r in LogReader(p).records()] for p in rec.files]
    imu = [json.loads(r.data)["gyro_radps"][2] for f in per_file for r in f
           if r.topic == "usv/sensors/imu"]
    assert imu == [float(i) for i in range(1, 5000)]
    # each file starts with the latched map, so it can be viewed alone
    assert all(f[0].topic == "usv/plan/map" for f in per_file)
    # written is what the files hold, the repeats included (they were left out: health said
    # 5000 written for 5005 messages in 6 files)
    assert rec.written == sum(len(f) for f in per_file)


def test_rotation_by_duration(tmp_path) -> None:
    rec, _ = make(tmp_path, rotate_duration_s=10.0)
    rec.open()
    now = time.monotonic()
    put(rec, 0)
    rec.tick(now + 5.0)
    put(rec, 1)
    rec.tick(now + 11.0)
    put(rec, 2)
    rec.close()
    assert [len(list(LogReader(p).records())) for p in rec.files] == [2, 1]
    for p in rec.files:
        r = LogReader(p)
        list(r.records())
        assert r.complete


def test_full_disk_is_reported_not_raised(tmp_path) -> None:
    full = open("/dev/full", "wb")  # every write fails with ENOSPC
    errors: list[str] = []
    recovered: list[str] = []
    opener = [lambda _p: full]
    rec = Recorder(RecorderConfig(log_dir=str(tmp_path / "logs"), retry_s=0.0), schema_body,
                   on_error=errors.append, on_recover=recovered.append,
                   opener=lambda p: opener[0](p))
    ok = rec.open() and all(put(rec, i) for i in range(20000))
    rec.flush()
    assert not ok or rec.error is not None
    assert rec.error is not None and "No space left" in rec.error
    assert len(errors) == 1
    assert not put(rec, 1) and rec.dropped >= 1
    # the disk has room again: the next tick opens a new file and recording resumes
    opener[0] = lambda p: open(p, "xb")
    rec.tick(time.monotonic() + 1)
    assert rec.error is None and recovered and put(rec, 2)
    rec.close()
    assert len(list(LogReader(rec.files[-1]).records())) == 1


class FillingDisk:
    """A file on a disk with ``room`` bytes left: the write that overflows it writes what fits,
    then fails with ENOSPC, as write(2) on a filling disk does; later writes fail at once."""

    def __init__(self, path: Path, room: int) -> None:
        self._f = open(path, "xb", buffering=0)  # noqa: SIM115 - closed by the recorder
        self.room = room

    def write(self, data: bytes) -> int:
        data = bytes(data)
        n = min(len(data), self.room)
        self._f.write(data[:n])
        self.room -= n
        if n < len(data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        self._f.close()


def test_disk_filling_mid_file_counts_the_lost_chunk_as_dropped(tmp_path) -> None:
    errors: list[str] = []
    rec = Recorder(RecorderConfig(log_dir=str(tmp_path / "logs"), retry_s=3600.0), schema_body,
                   on_error=errors.append, opener=lambda p: FillingDisk(p, 30_000))
    assert rec.open()
    offered = 3000
    for i in range(offered):
        put(rec, i)
        if i % 100 == 99:  # a flush per 100 messages (the chunk stays far below chunk_bytes)
            rec.flush()
    rec.close()
    assert errors and "No space left" in errors[0]
    found = list(LogReader(rec.files[0]).records())
    assert 0 < len(found) < offered  # the disk filled up mid-file, after some flushes
    assert rec.written + rec.dropped == offered
    assert rec.written == len(found), (rec.written, len(found), rec.dropped)


def test_a_failing_fsync_is_a_failed_flush(tmp_path, monkeypatch) -> None:
    rec, errors = make(tmp_path, retry_s=3600.0)
    assert rec.open()
    for i in range(10):
        put(rec, i)

    def eio(_fd: int) -> None:
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fsync", eio)
    rec.flush()
    assert errors and "Input/output error" in errors[0]
    assert rec.written + rec.dropped == 10 and rec.dropped == 10  # not on disk for sure


def test_failed_open_leaves_no_empty_file(tmp_path) -> None:
    logs = tmp_path / "logs"
    rec = Recorder(RecorderConfig(log_dir=str(logs), retry_s=0.0), schema_body,
                   opener=lambda p: FillingDisk(p, 0))
    assert not rec.open()
    rec.tick(time.monotonic() + 1)  # a retry, failing the same way
    assert rec.error is not None and "No space left" in rec.error
    assert list(logs.iterdir()) == []


def test_unwritable_folder_is_reported(tmp_path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    errors: list[str] = []
    rec = Recorder(RecorderConfig(log_dir=str(blocker / "logs")), schema_body,
                   on_error=errors.append)
    assert not rec.open()
    assert errors and rec.error and not rec.ok
    assert not put(rec, 0)
    rec.tick()  # retry not yet due: no new error, no exception
    rec.close()
    assert len(errors) == 1


def test_summary_sensor_time_is_the_sensors_span(tmp_path) -> None:
    # on a real receiver's clock, a health beat stamped 0 before any sensor time made a
    # 1,200 s log read "1396516451.0 s sensor time"
    rec, _ = make(tmp_path)
    assert rec.open()
    health = {"stamp_ns": 0, "source": "fusion", "service": "fusion", "state": "running"}
    rec.write("usv/health/fusion", "usv.service_health", json.dumps(health).encode(), 10**18, 0)
    t0 = 1_534_758_457 * 10**9  # 2018-08-20, the B&G log's time
    for i in range(3):
        msg = {"stamp_ns": t0 + i * 10**9, "source": "t", "accel_mps2": [0.0, 0.0, 9.81],
               "gyro_radps": [0.0, 0.0, 0.0]}
        rec.write("usv/sensors/imu", "usv.imu_sample", json.dumps(msg).encode(),
                  10**18 + i + 1, msg["stamp_ns"])
    rec.close()
    assert summarize(rec.files)["duration_sensor_s"] == 2.0


def test_a_file_deleted_under_the_recorder_is_a_write_error(tmp_path) -> None:
    # the log folder removed mid-run (a cleaner, rm -rf) and a file put where it was: the open
    # file wrote on to its unlinked inode, health said "running" with every message "written",
    # no alert, and the whole recording was gone (reproduced on a real monitor)
    recovered: list[str] = []
    rec, errors = make(tmp_path, retry_s=60.0)
    rec._on_recover = recovered.append
    assert rec.open()
    for i in range(10):
        assert put(rec, i)
    rec.flush()
    log_dir = Path(rec.cfg.log_dir)
    shutil.rmtree(log_dir)
    log_dir.write_text("a file where the folder was")
    for i in range(10, 15):
        put(rec, i)
    rec.flush()  # finds the file gone: its messages are lost, not written
    assert errors and "deleted" in errors[0] and not rec.ok
    assert (rec.written, rec.dropped) == (0, 15)
    log_dir.unlink()  # the folder can be made again: the next tick opens a new file at once
    rec.tick()
    assert rec.ok and recovered
    assert put(rec, 15)
    rec.close()
    [path] = log_dir.glob("*.mcap")
    assert [r.json()["stamp_ns"] for r in LogReader(path).records()] == [15 * 20_000_000]


def test_a_file_system_that_says_no_links_is_not_a_deleted_file(tmp_path, monkeypatch) -> None:
    """Some FUSE file systems report st_nlink 0 for every file (an MTP mount's did until it was
    fixed): the file still at its path is not gone. Taken for deleted, every flush moved the
    good file's messages to dropped, alerted, and started a new file."""
    rec, errors = make(tmp_path)
    assert rec.open()
    real = os.fstat

    def no_links(fd: int) -> os.stat_result:
        st = list(real(fd))
        st[3] = 0  # st_nlink
        return os.stat_result(st)

    monkeypatch.setattr(os, "fstat", no_links)
    for i in range(10):
        assert put(rec, i)
    rec.flush()
    assert not errors and rec.ok and (rec.written, rec.dropped) == (10, 0)
    rec.close()
    assert not errors and rec.written == 10
    [path] = rec.files
    assert len(list(LogReader(path).records())) == 10


def test_a_file_replaced_at_its_path_is_a_deleted_one(tmp_path) -> None:
    """Another file renamed over the open one: its inode unlinked, the path names another."""
    rec, errors = make(tmp_path, retry_s=60.0)
    assert rec.open()
    for i in range(5):
        assert put(rec, i)
    rec.flush()
    other = tmp_path / "other"
    other.write_bytes(b"x")
    os.replace(other, rec.path)
    rec.flush()
    assert errors and "deleted" in errors[0] and (rec.written, rec.dropped) == (0, 5)
