"""Reading the monitor's MCAP files, complete or cut short (SIGKILL, power cut).

Reading is sequential with the ``mcap`` library's stream reader, which needs no summary or
footer: a file the recorder never finished reads up to its last complete chunk, and ``recover``
rewrites it as a complete, indexed file. Used by ``usv log`` and the tests.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from schemas.registry import ALERTS, SENSORS, TRUTH
from usv.codec import validate

FOXGLOVE_PREFIX = "/foxglove/"  # derived channels; every other topic is a bus key


@dataclass
class Record:
    topic: str
    schema: str
    log_time: int
    publish_time: int
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


@dataclass
class LogReader:
    """Messages of one file in file order (= the order the monitor received them)."""

    path: Path
    complete: bool = False  # the footer was reached: the file was finished
    # the MCAP header was read: an MCAP recording, though perhaps cut before its first chunk
    # (a SIGKILL in a part's first flush period); not one: a text file, an empty file
    started: bool = False
    error: str | None = None  # why reading stopped early
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def records(self) -> Iterator[Record]:
        with open(self.path, "rb") as f:
            reader = StreamReader(f, validate_crcs=True)
            try:
                for rec in reader.records:
                    if isinstance(rec, Header):
                        self.started = True
                    elif isinstance(rec, Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        self.channels[rec.id] = rec
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, Message):
                        ch = self.channels[rec.channel_id]
                        sc = self.schemas.get(ch.schema_id)
                        yield Record(ch.topic, sc.name if sc else "", rec.log_time,
                                     rec.publish_time, rec.data)
                    elif isinstance(rec, Footer):
                        self.complete = True
            except (McapError, EOFError, struct.error, zlib.error, RuntimeError,
                    ValueError, KeyError) as exc:
                # a cut-off tail: everything before the last complete chunk has been read
                self.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def expand(paths: list[str | Path]) -> list[Path]:
    """Files, or folders of *.mcap files, in name order (= recording order)."""
    out: list[Path] = []
    for p in map(Path, paths):
        out += sorted(p.glob("*.mcap")) if p.is_dir() else [p]
    return out


SENSOR_KEYS = tuple(t.key for t in SENSORS)  # namespaced keys end so


@dataclass
class RunStart:
    """The run's start, from which ``usv log summary`` and ``usv report`` count every time
    (docs/monitor.md, Tools): the earliest stamp (MCAP publish_time, which the monitor sets to
    the message's stamp_ns) of any recorded bus message, except a stamp of 0 on a message
    that is not a sensor's: a service stamps its health and alerts 0 before it has any sensor
    time, which on a receiver's clock is 1970, not the start (a simulation's sensors do start
    at 0)."""

    ns: int | None = None

    def see(self, topic: str, stamp_ns: int) -> None:
        if topic.startswith(FOXGLOVE_PREFIX):  # derived copies of bus messages
            return
        if stamp_ns == 0 and not topic.endswith(SENSOR_KEYS):
            return
        if self.ns is None or stamp_ns < self.ns:
            self.ns = stamp_ns


class RunBreak:
    """Where a second run begins in a recording (``usv report`` reads up to it, ``usv log
    summary`` names it): the simulator's truth stamped back by more than a second (its time
    never goes back within a run; a sensors service restarted under a monitor that kept
    recording starts again at 0). Not fused: it goes back at a fusion ``time: reset`` (a
    receiver's clock reset), which is the same run."""

    TOLERANCE_NS = 1_000_000_000

    def __init__(self) -> None:
        self._last: tuple[int, Path] | None = None  # the truth's newest stamp, its file

    def see(self, topic: str, stamp_ns: int, path: Path) -> str | None:
        """Where the second run begins, if this message is its first; else None."""
        if topic != TRUTH.key and not topic.endswith("/" + TRUTH.key):
            return None
        prev = self._last
        if prev is not None and stamp_ns < prev[0] - self.TOLERANCE_NS:
            after = "" if prev[1] == path else f" (after {prev[1]})"
            return f"{path}: {topic} stamp_ns {stamp_ns} after {prev[0]}{after}"
        self._last = (stamp_ns, path)
        return None


def alert_time(stamp_ns: int, start_ns: int | None) -> str:
    """An alert's time as both tools show it: seconds from the run's start, or ``none`` for
    one stamped 0 (raised before any sensor time) in a run whose clock does not start at 0."""
    start = start_ns or 0
    return "none" if stamp_ns == 0 < start else f"{(stamp_ns - start) / 1e9:.3f}"


def summarize(paths: list[Path]) -> dict[str, Any]:
    counts: Counter[str] = Counter()
    schema_of: dict[str, str] = {}
    alerts: list[dict[str, Any]] = []
    alerts_refused = 0
    files = []
    t_log = [None, None]
    t_pub = [None, None]  # of the sensors' messages: the others' stamps follow them, and a
    # service's health before any sensor time is stamped 0 (on a real receiver's clock, 1970)
    t_any = [None, None]  # of every message: a log without sensors
    start = RunStart()
    runs, second_run = RunBreak(), None
    for path in paths:
        r = LogReader(path)
        n = 0
        for rec in r.records():
            n += 1
            if second_run is None:
                second_run = runs.see(rec.topic, rec.publish_time, path)
            counts[rec.topic] += 1
            schema_of[rec.topic] = rec.schema
            start.see(rec.topic, rec.publish_time)
            spans = [(t_log, rec.log_time), (t_any, rec.publish_time)]
            if rec.topic.endswith(SENSOR_KEYS):
                spans.append((t_pub, rec.publish_time))
            for t, v in spans:
                t[0] = v if t[0] is None else min(t[0], v)
                t[1] = v if t[1] is None else max(t[1], v)
            if rec.topic == ALERTS.key:
                try:  # another writer's file: not JSON, or not an alert (no stamp_ns, ...)
                    alerts.append(validate(ALERTS.schema, rec.json()))
                except ValueError:
                    alerts_refused += 1
        files.append({"path": str(path), "messages": n, "complete": r.complete,
                      "stopped_by": r.error, "mcap": r.started})

    def span(t: list) -> float:
        return 0.0 if t[0] is None else (t[1] - t[0]) / 1e9

    return {"files": files,
            "channels": {k: {"schema": schema_of[k], "count": counts[k]} for k in sorted(counts)},
            "messages": sum(counts.values()),
            "log_start_ns": t_log[0], "log_end_ns": t_log[1],
            "duration_wall_s": span(t_log),
            "duration_sensor_s": span(t_pub if t_pub[0] is not None else t_any),
            "sensor_start_ns": t_pub[0] if t_pub[0] is not None else t_any[0],
            "start_ns": start.ns,  # what alert times count from (RunStart)
            "second_run": second_run,  # where one begins (RunBreak), or None
            "alerts": alerts, "alerts_refused": alerts_refused}


def recover(src: Path, dst: Path, compression: str = "lz4") -> dict[str, Any]:
    """Rewrite what can be read of ``src`` as a complete, indexed MCAP file ``dst``."""
    stopped_by: str | None = None
    kind = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD,
            "none": CompressionType.NONE}[compression]
    n = 0
    started = False  # its MCAP header was read (LogReader.started)
    # the source first: a missing one must not leave an empty output behind, which a retry
    # (never overwriting) would then refuse
    with open(src, "rb") as g, open(dst, "xb") as f:
        w = Writer(f, compression=kind)
        w.start(library="usv-ng log recover")
        sids: dict[int, int] = {}
        cids: dict[int, int] = {}
        meta_done: set[str] = set()
        stream = StreamReader(g, validate_crcs=True)
        try:
            for rec in stream.records:
                if isinstance(rec, Header):
                    started = True
                elif isinstance(rec, Schema) and rec.id not in sids:
                    sids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel) and rec.id not in cids:
                    cids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                      sids.get(rec.schema_id, 0),
                                                      dict(rec.metadata))
                elif isinstance(rec, Metadata) and rec.name not in meta_done:
                    meta_done.add(rec.name)
                    w.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Message):
                    w.add_message(cids[rec.channel_id], rec.log_time, rec.data,
                                  rec.publish_time, rec.sequence)
                    n += 1
        except (McapError, EOFError, struct.error, zlib.error, RuntimeError, ValueError,
                KeyError) as exc:
            stopped_by = f"{type(exc).__name__}: {exc}"
        w.finish()
    return {"messages": n, "stopped_by": stopped_by, "mcap": started}
