"""MCAP recorder: chunked, compressed files with rotation, a flush every second, and write errors
reported instead of raised.

Every channel carries JSON (message encoding ``json``) and its schema is a JSON Schema (schema
encoding ``jsonschema``), registered once per file. Times: ``log_time`` = wall-clock receive time
(ns since the Unix epoch), ``publish_time`` = the message's own ``stamp_ns`` (sensor/simulation
time). A flush closes the open chunk, writes it and fsyncs. It is due when the oldest message not
yet flushed was *received* ``flush_period_s - FLUSH_SLACK_S`` ago, so every message is on disk
within ``flush_period_s`` of its receipt and a SIGKILL or power cut loses at most the last
``flush_period_s``; a SIGTERM finishes the file (summary, indexes, footer).

Files: ``<log_dir>/<prefix>_<UTC start>_<pid>_<part>.mcap``, a new part on size or duration.
"""

from __future__ import annotations

import errno
import io
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.writer import CompressionType, Writer

log = logging.getLogger(__name__)

PROFILE = ""  # no ROS profile: plain JSON channels
LIBRARY = "usv-ng monitor"
# A flush starts this long before its message's deadline: ``tick`` runs at least every 0.06 s
# (the monitor's loop) and the flush itself (compress the chunk, write, fsync) takes up to tens
# of ms on a busy disk.
FLUSH_SLACK_S = 0.2
COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD,
               "none": CompressionType.NONE}


@dataclass
class RecorderConfig:
    log_dir: str = "logs"
    file_prefix: str = "usv"
    rotate_size_bytes: int = 256 * 2**20
    rotate_duration_s: float = 3600.0  # 0: never by time
    flush_period_s: float = 1.0
    fsync: bool = True
    chunk_bytes: int = 2**20
    compression: str = "lz4"
    retry_s: float = 5.0


@dataclass
class _Latched:
    """A message repeated at the head of every new file (a map published only on change)."""

    topic: str
    schema: str
    data: bytes
    log_time: int
    publish_time: int


class Recorder:
    def __init__(self, cfg: RecorderConfig, schemas: Callable[[str], dict[str, Any]],
                 metadata: dict[str, str] | None = None,
                 on_error: Callable[[str], None] | None = None,
                 on_recover: Callable[[str], None] | None = None,
                 opener: Callable[[Path], IO[bytes]] | None = None) -> None:
        if cfg.compression not in COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(COMPRESSION)}")
        try:  # the compression's package must be installed (zstd needs zstandard)
            Writer(io.BytesIO(), compression=COMPRESSION[cfg.compression])
        except McapError as exc:
            raise ValueError(f"compression {cfg.compression!r} unavailable: {exc}") from None
        if not 0 < cfg.flush_period_s <= 1.0:
            raise ValueError("flush_period_s must be in (0, 1]")
        self.cfg = cfg
        self._schema_of = schemas  # schema name -> JSON Schema dict
        self.metadata = dict(metadata or {})
        self._on_error = on_error or (lambda _m: None)
        self._on_recover = on_recover or (lambda _m: None)
        self._opener = opener or (lambda p: open(p, "xb"))  # noqa: SIM115 - closed in _close
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._opened_at = 0.0
        self._last_flush = 0.0
        self._flush_after = cfg.flush_period_s - min(FLUSH_SLACK_S, cfg.flush_period_s / 2)
        self._dirty_since: float | None = None  # monotonic receipt of the oldest unflushed one
        self._since_size_check = 0
        self._part = 0
        self._stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self._latched: dict[str, _Latched] = {}
        self.path: Path | None = None
        self.files: list[Path] = []
        self.error: str | None = None
        self._retry_at = 0.0
        self.written = 0  # messages written (into a chunk) since start, less those lost after
        self.dropped = 0  # messages not written because of a write error (or lost with a chunk)
        # messages written since the last successful flush: only in memory (the open chunk) or
        # in unsynced buffers, so a failure loses them and moves them from written to dropped
        self._unflushed = 0
        self._in_file = 0  # messages written to the current file (all lost if it is deleted)
        self.flushes = 0

    # --- life cycle ------------------------------------------------------------------------

    @property
    def ok(self) -> bool:
        return self._writer is not None

    def open(self) -> bool:
        """Open the next file; False (and reported) if it cannot be."""
        self._part += 1
        path = Path(self.cfg.log_dir) / (
            f"{self.cfg.file_prefix}_{self._stamp}_{os.getpid()}_{self._part:03d}.mcap")
        f: IO[bytes] | None = None
        try:
            Path(self.cfg.log_dir).mkdir(parents=True, exist_ok=True)
            f = self._opener(path)
            w = Writer(f, chunk_size=self.cfg.chunk_bytes,
                       compression=COMPRESSION[self.cfg.compression])
            w.start(profile=PROFILE, library=LIBRARY)
            self._file, self._writer, self.path = f, w, path
            self._dirty_since = None
            self._in_file = 0
            self._schema_ids.clear()
            self._channel_ids.clear()
            if self.metadata:
                w.add_metadata("usv", self.metadata)
            for m in list(self._latched.values()):
                self._write(m.topic, m.schema, m.data, m.log_time, m.publish_time)
            f.flush()
        except OSError as exc:
            self._fail(f"cannot open {path}: {exc}")
            if self.path == path:  # it failed after the writer started: that file is gone below
                self.path = None
            if f is not None:  # we made it and it holds no message: no empty file per retry
                try:
                    f.close()
                except OSError:
                    pass
                path.unlink(missing_ok=True)
            return False
        self.files.append(path)
        # the latched repeats are in the file too: written is what the files hold
        self.written += len(self._latched)
        self._unflushed += len(self._latched)
        self._in_file += len(self._latched)
        self._opened_at = self._last_flush = time.monotonic()
        if self.error is not None:
            msg = f"recording again to {path} after: {self.error}"
            self.error = None
            log.warning(msg)
            self._on_recover(msg)
        else:
            log.info("recording to %s", path)
        return True

    def close(self) -> None:
        """Finish the current file (summary and footer)."""
        w, self._writer = self._writer, None
        if w is None:
            return
        try:
            w.finish()
            self._sync()
            self._unflushed = 0
            if self._deleted():
                self._lost_file()
        except OSError as exc:
            self._writer = None
            self._fail(f"cannot finish {self.path}: {exc}")
        finally:
            self._close_file()

    def _close_file(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass

    def _fail(self, msg: str) -> None:
        first = self.error is None
        self.error = msg
        # the file is abandoned: what was not flushed is lost, so it moves to dropped
        self.written -= self._unflushed
        self.dropped += self._unflushed
        self._unflushed = 0
        self._writer = None
        self._close_file()
        self._retry_at = time.monotonic() + self.cfg.retry_s
        if first:
            log.error("recorder: %s (retrying every %g s)", msg, self.cfg.retry_s)
            self._on_error(msg)

    # --- writing ---------------------------------------------------------------------------

    def write(self, topic: str, schema: str, data: bytes, log_time: int, publish_time: int,
              latch: bool = False, received: float | None = None) -> bool:
        """Record one JSON message; False if it could not be (counted in ``dropped``).

        ``received``: monotonic time the message was received (default: now), from which its
        flush deadline counts.
        """
        if latch:
            self._latched[topic] = _Latched(topic, schema, data, log_time, publish_time)
        if self._writer is None:
            self.dropped += 1
            return False
        try:
            self._write(topic, schema, data, log_time, publish_time)
        except OSError as exc:
            self.dropped += 1
            self._fail(f"cannot write {self.path}: {exc}")
            return False
        self.written += 1
        self._unflushed += 1
        self._in_file += 1
        if self._dirty_since is None:
            self._dirty_since = time.monotonic() if received is None else received
        self._since_size_check += 1
        if self._since_size_check >= 1000:
            self._since_size_check = 0
            self._maybe_rotate(time.monotonic())
        return True

    def _write(self, topic: str, schema: str, data: bytes, log_time: int,
               publish_time: int) -> None:
        w = self._writer
        assert w is not None
        cid = self._channel_ids.get(topic)
        if cid is None:
            sid = self._schema_ids.get(schema)
            if sid is None:
                body = json.dumps(self._schema_of(schema), separators=(",", ":")).encode()
                sid = w.register_schema(schema, "jsonschema", body)
                self._schema_ids[schema] = sid
            cid = w.register_channel(topic, "json", sid)
            self._channel_ids[topic] = cid
        w.add_message(cid, log_time=log_time, data=data, publish_time=publish_time)

    def _sync(self) -> None:
        if self._file is not None:
            self._file.flush()
            if self.cfg.fsync:
                try:
                    fd = self._file.fileno()
                except (OSError, ValueError, AttributeError):  # not a real file: nothing to do
                    return
                try:
                    os.fsync(fd)
                except OSError as exc:  # EIO, ENOSPC...: the data may not be on disk: a failure
                    if exc.errno != errno.EINVAL:  # EINVAL: this file cannot be synced at all
                        raise

    def flush(self) -> None:
        if self._writer is None:
            return
        try:
            self._writer.flush()  # closes and writes the open chunk
            self._sync()
            self.flushes += 1
            self._unflushed = 0
            self._dirty_since = None
        except OSError as exc:
            self._fail(f"cannot flush {self.path}: {exc}")
            return
        if self._deleted():
            self._lost_file()

    def _deleted(self) -> bool:
        """Is the open file gone from its folder (removed, the folder with it)? Written on, its
        unlinked inode took every message, health said "running", and all of it was lost. No
        links left, and its path no longer naming it: some FUSE file systems report st_nlink 0
        for every file (taken for deleted, a good file's messages were all counted lost, at
        every flush); a rename (the path gone, the links not) is no deletion either."""
        try:
            st = os.fstat(self._file.fileno())  # type: ignore[union-attr]
        except (OSError, ValueError, AttributeError):  # not a real file: cannot tell
            return False
        if st.st_nlink > 0 or self.path is None:
            return False
        try:
            at = os.stat(self.path)
        except OSError:  # gone, or its folder (a file where it was): no links, as it says
            return True
        return (at.st_dev, at.st_ino) != (st.st_dev, st.st_ino)

    def _lost_file(self) -> None:
        """The open file was deleted: what it holds is lost (moved from written to dropped); a
        new file is tried at the next tick, not after ``retry_s``."""
        n, self._in_file = self._in_file, 0
        self.written -= n
        self.dropped += n
        self._fail(f"{self.path} was deleted while recording ({n} messages lost)")
        self._retry_at = time.monotonic()

    def _maybe_rotate(self, now: float) -> None:
        if self._file is None:
            return
        too_big = self._file.tell() >= self.cfg.rotate_size_bytes
        too_old = (self.cfg.rotate_duration_s > 0
                   and now - self._opened_at >= self.cfg.rotate_duration_s)
        if too_big or too_old:
            log.info("rotating %s (%s)", self.path, "size" if too_big else "duration")
            self.close()
            if self.error is None:
                self.open()

    def tick(self, now: float | None = None) -> None:
        """Call often (at least every 0.06 s): flush when the oldest unflushed message's deadline
        nears (and at least every ``flush_period_s``), rotate, retry after errors."""
        now = time.monotonic() if now is None else now
        if self._writer is None:
            if self.error is not None and now >= self._retry_at:
                self.open()
            return
        due = self._dirty_since is not None and now - self._dirty_since >= self._flush_after
        if due or now - self._last_flush >= self.cfg.flush_period_s:
            self._last_flush = now
            self.flush()
            self._maybe_rotate(now)
