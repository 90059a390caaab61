"""Where NMEA lines come from: a serial port (pyserial), UDP, TCP, or a recorded file.

Each source yields ``(receive_s, line)`` pairs, ``receive_s`` on the source's clock: the host's
monotonic clock for live sources; for a file, the recording's own time (below). Reads time out
after ``timeout`` wall seconds so the caller can check its stop event. A lost device or
connection raises ``OSError`` (the driver retries); the end of a file raises ``EOFError``.
A serial line or TCP connection that sends no byte for ``idle_timeout_s`` wall seconds (0: no
limit) raises ``Silence``, an ``OSError``: a half-open connection or a dead device looks just
like that, and only reopening tells. TCP also has keepalive on, so the kernel notices a peer
that is gone even when nobody is waiting for data.

File replay: a log has no receive times, so they are rebuilt from the sentences' own UTC time
of day: the first sentence of each new second is an anchor at that time, and the lines between
two anchors are spread evenly between them (a log with no timed sentence at all: 10 lines per
second). ``speed`` 1 replays at the recorded pace, 10 ten times faster, 0 at once; the stamps
are the same at every speed. The file is streamed: a line goes out once the next anchor is read
(a log with no timed sentence at all: once the end is).

Source strings: ``serial:/dev/ttyUSB0``, ``udp:HOST:PORT`` (bind and listen), ``tcp:HOST:PORT``
(connect), ``file:PATH``.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from pathlib import Path
from typing import BinaryIO

import serial

from services.sensors.drivers.nmea_decode import time_of_day_s

Lines = list[tuple[float, str]]
MAX_LINE = 4096  # longer than any NMEA sentence (82 chars) by far: garbage, dropped
# a name lookup taking longer is reported (degraded) and waited for again at the next attempt
LOOKUP_LIMIT_S = 5.0
# TCP keepalive probes (Linux): first after 10 s idle, then every 5 s, gone after 3 unanswered
KEEPALIVE = (("TCP_KEEPIDLE", 10), ("TCP_KEEPINTVL", 5), ("TCP_KEEPCNT", 3))


class Silence(TimeoutError):
    """No byte from a stream source for longer than its idle timeout."""


class _IdleWatch:
    """When a stream source last received a byte, and whether it has been silent too long."""

    def __init__(self, describe: str, idle_timeout_s: float) -> None:
        self.describe, self.limit = describe, idle_timeout_s
        self.last = time.monotonic()

    def saw(self, data: bytes) -> None:
        if data:
            self.last = time.monotonic()

    def check(self) -> None:
        silent = time.monotonic() - self.last
        if self.limit > 0 and silent > self.limit:
            raise Silence(f"{self.describe}: no data for {silent:.1f} s")


class LineSource(ABC):
    describe = ""
    _split: _Splitter | None = None  # a stream source's

    @property
    def overlong(self) -> int:
        """Partial lines cut because they grew past the source's longest line."""
        return self._split.overlong if self._split is not None else 0

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self, timeout: float) -> Lines: ...

    def close(self) -> None:  # noqa: B027 - optional
        pass


class _Splitter:
    """Bytes → complete lines; a partial line waits for its end, up to ``max_line`` bytes."""

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.buf = b""
        self.max_line = max_line
        self.overlong = 0  # partial lines cut at max_line (kept over clear: a health counter)

    def clear(self) -> None:
        """A new connection: what was left of the old one's last line is not its start."""
        self.buf = b""

    def feed(self, data: bytes, recv_s: float) -> Lines:
        self.buf += data
        *lines, self.buf = self.buf.replace(b"\r", b"\n").split(b"\n")
        if len(self.buf) > self.max_line:
            # binary without a line end: keep only what may be the start of a sentence
            self.overlong += 1
            start = max(self.buf.rfind(b"$"), self.buf.rfind(b"!"))
            keep = start >= 0 and len(self.buf) - start <= self.max_line
            self.buf = self.buf[start:] if keep else b""
        return [(recv_s, ln.decode("ascii", "replace")) for ln in lines if ln.strip()]


class SerialSource(LineSource):
    def __init__(self, device: str, baud: int, idle_timeout_s: float = 0.0) -> None:
        self.device, self.baud = device, baud
        self.describe = f"serial:{device}@{baud}"
        self.idle_timeout_s = idle_timeout_s
        self._port: serial.Serial | None = None
        self._split = _Splitter()
        self._idle = _IdleWatch(self.describe, idle_timeout_s)

    def open(self) -> None:
        # exclusive (flock): a second reader of the same port (another sensors instance) is
        # refused and retried, not given half the bytes while both report "running"
        self._port = serial.Serial(self.device, self.baud, timeout=0.2, exclusive=True)
        self._split.clear()
        self._idle = _IdleWatch(self.describe, self.idle_timeout_s)

    def read(self, timeout: float) -> Lines:
        assert self._port is not None
        self._port.timeout = timeout
        data = self._port.read(max(1, self._port.in_waiting))  # SerialException is an OSError
        self._idle.saw(data)
        if not data:
            self._idle.check()
            return []
        return self._split.feed(data, time.monotonic())

    def close(self) -> None:
        if self._port is not None:
            with contextlib.suppress(Exception):
                self._port.close()
            self._port = None


def _host_port(spec: str, what: str) -> tuple[str, int]:
    """At start (ValueError: exit 2): a port out of 1-65535 made bind raise OverflowError (a
    crash loop), and connect wrap it silently to another port."""
    host, _, port = spec.rpartition(":")
    if not host or not (port.isascii() and port.isdigit()):
        raise ValueError(f"{what}: expected HOST:PORT, got {spec!r}")
    if not 1 <= int(port) <= 65535:
        raise ValueError(f"{what}: port must be 1-65535, got {spec!r}")
    return host, int(port)


class _SocketSource(LineSource):
    """What the UDP and TCP sources share: one socket, a timed receive, close."""

    _sock: socket.socket | None

    def _recv(self, timeout: float) -> bytes | None:
        """Up to 64 KiB, or None when nothing came within ``timeout``."""
        assert self._sock is not None
        self._sock.settimeout(timeout)
        try:
            return self._sock.recv(65536)
        except TimeoutError:
            return None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class UdpSource(_SocketSource):
    def __init__(self, spec: str) -> None:
        self.addr = _host_port(spec, "udp source")
        self.describe = f"udp:{spec}"
        self._sock: socket.socket | None = None

    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            # no SO_REUSEADDR: with it a second process on the port silently takes every
            # datagram; without, its bind fails (EADDRINUSE) and it shows as degraded
            s.bind(self.addr)
        except OSError:
            s.close()
            raise
        self._sock = s

    @property
    def port(self) -> int:
        assert self._sock is not None
        return int(self._sock.getsockname()[1])

    def read(self, timeout: float) -> Lines:
        data = self._recv(timeout)
        if data is None:
            return []
        split = _Splitter()  # a datagram holds whole sentences
        return split.feed(data + b"\n", time.monotonic())


class _Lookup:
    """getaddrinfo on a daemon thread: it has no timeout (create_connection's does not cover
    it), and a host name whose lookup hangs held the driver, on the service's main thread, and
    with it SIGTERM. The caller waits in steps, watching its stop event; a lookup still running
    is waited for again by the next call, not started twice."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._done: threading.Event | None = None
        self._result: list | OSError = []

    def _run(self, done: threading.Event) -> None:
        try:
            self._result = socket.getaddrinfo(self.host, self.port, 0, socket.SOCK_STREAM)
        except OSError as exc:  # socket.gaierror
            self._result = exc
        done.set()

    def resolve(self, stop: threading.Event, limit_s: float) -> list:
        if self._done is None:
            self._done = threading.Event()
            threading.Thread(target=self._run, args=(self._done,), name="tcp-lookup",
                             daemon=True).start()
        t0 = time.monotonic()
        while not self._done.wait(0.05):
            if stop.is_set():
                raise InterruptedError(f"{self.host}: stopping during the name lookup")
            if time.monotonic() - t0 > limit_s:
                raise TimeoutError(f"{self.host}: name lookup took over {limit_s:g} s")
        self._done, result = None, self._result
        if isinstance(result, OSError):
            raise result
        return result


class TcpSource(_SocketSource):
    def __init__(self, spec: str, idle_timeout_s: float = 0.0, max_line: int = MAX_LINE,
                 stop: threading.Event | None = None) -> None:
        """``max_line``: the longest line taken (gpsd's JSON reports are longer than NMEA's);
        ``stop``: watched during a name lookup (the service's stop event)."""
        self.addr = _host_port(spec, "tcp source")
        self._lookup = _Lookup(*self.addr)
        self._stop = stop or threading.Event()
        self.describe = f"tcp:{spec}"
        self.idle_timeout_s = idle_timeout_s
        self._sock: socket.socket | None = None
        self._split = _Splitter(max_line)
        self._idle = _IdleWatch(self.describe, idle_timeout_s)

    def open(self) -> None:
        # short: SIGTERM must stop the service within 2 s even mid-connect; retried anyway
        s = self._connect(self._lookup.resolve(self._stop, LOOKUP_LIMIT_S), 1.0)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        for name, value in KEEPALIVE:  # the kernel's default waits 2 h before the first probe
            if hasattr(socket, name):
                s.setsockopt(socket.IPPROTO_TCP, getattr(socket, name), value)
        self._sock = s
        self._split.clear()
        self._idle = _IdleWatch(self.describe, self.idle_timeout_s)

    @staticmethod
    def _connect(infos: list, timeout: float) -> socket.socket:
        """The first address of ``infos`` (getaddrinfo's) that takes the connection, as
        socket.create_connection does with the addresses it looks up itself."""
        error: OSError = OSError("no address")
        for family, kind, proto, _, sockaddr in infos:
            s = socket.socket(family, kind, proto)
            s.settimeout(timeout)
            try:
                s.connect(sockaddr)
            except OSError as exc:
                s.close()
                error = exc
                continue
            s.settimeout(None)
            return s
        raise error

    def read(self, timeout: float) -> Lines:
        data = self._recv(timeout)
        if data is None:
            self._idle.check()
            return []
        if not data:
            raise ConnectionError(f"{self.describe}: closed by the other end")
        self._idle.saw(data)
        return self._split.feed(data, time.monotonic())

    def send(self, data: bytes) -> None:
        assert self._sock is not None
        self._sock.sendall(data)

    def restart_idle(self) -> None:
        """Count the idle timeout from now (a request sent: its answer gets the full time)."""
        self._idle.last = time.monotonic()


# A sentence up to this much older than the latest anchor is late, not from the next day.
LATE_S = 600.0


class _Stamper:
    """``replay_times`` one line at a time: a line's time is known once the next anchor (or
    the end of the log) is, so only the lines since the last anchor wait (about a second of
    log; all of a log without any timed sentence)."""

    def __init__(self) -> None:
        self.offset = 0.0  # days passed (midnights), s
        self.last: float | None = None  # the latest anchor's time
        self.held: list[str] = []  # lines from it (or from the start) on, not yet stamped

    def feed(self, line: str) -> list[tuple[float, str]]:
        """The lines stamped by ``line`` (those before it, once it is a new anchor)."""
        out: list[tuple[float, str]] = []
        t = time_of_day_s(line)
        if t is not None:
            t += self.offset
            if self.last is not None and t < self.last - 43200:
                self.offset += 86400.0  # past midnight
                t += 86400.0
            elif self.last is not None and self.last - LATE_S <= t - 86400.0 < self.last:
                # a late sentence of before midnight, after it: the day before, no anchor (it
                # was one a day ahead, and the replay waited a day for the lines after it); a
                # log spliced on more than 12 h later is still anchored there
                t -= 86400.0
            if self.last is None or t > self.last:  # spliced logs go back in time: no anchor
                t0, n = self.last, len(self.held)  # held: the anchor's line and those after it
                out = [(t if t0 is None else t0 + (t - t0) * j / n, ln)
                       for j, ln in enumerate(self.held)]
                self.last, self.held = t, []
        self.held.append(line)
        return out

    def end(self) -> list[tuple[float, str]]:
        """The end of the log: the lines after the last anchor 10 ms apart (no anchor: 0.1 s)."""
        t0 = self.last
        out = [(0.1 * j if t0 is None else t0 + 0.01 * j, ln) for j, ln in enumerate(self.held)]
        self.held = []
        return out


def replay_times(lines: list[str]) -> list[float]:
    """Receive times (s) for the lines of a log, rebuilt from their UTC times of day."""
    stamper = _Stamper()
    out = [t for ln in lines for t, _ in stamper.feed(ln)]
    return out + [t for t, _ in stamper.end()]


FILL_LINES = 1000  # file lines read (and parsed, ~20 ms) per read() at most: stop is checked


class FileSource(LineSource):
    """A log replayed as it is read: each line stamped as soon as the next anchor is read
    (``_Stamper``), so the first line goes out at once however large the log (it was read and
    stamped whole first: 20 s for 53 MB)."""

    def __init__(self, path: str, speed: float, stop: threading.Event | None = None) -> None:
        self.path, self.speed = Path(path), speed
        self.describe = f"file:{path}"
        self._stop = stop or threading.Event()
        self._file: BinaryIO | None = None
        self._pos = 0  # bytes read, kept over close: a reopen goes on from there
        self._eof = False
        self._stamper = _Stamper()
        self._ready: deque[tuple[float, str]] = deque()  # stamped, not yet returned
        self._t0: float | None = None  # the first line's time: the replay clock's origin
        self._i = 0
        self._wall0: float | None = None

    def open(self) -> None:
        if not self._eof:
            self._file = self.path.open("rb")
            self._file.seek(self._pos)
        # opened again (the driver restarted after a crash): the replay goes on where it was,
        # at its pace, the next line due at once (read sets _wall0 from it); from line 1 it
        # would publish every fix again, stamps going back
        self._wall0 = None

    def close(self) -> None:
        if self._file is not None:
            self._pos = self._file.tell()
            self._file.close()
            self._file = None

    @property
    def done(self) -> int:
        return self._i

    def _fill(self, want: int) -> None:
        """Read on until ``want`` lines are stamped or the log ends, FILL_LINES at most (about:
        whole lines of 64 KiB at a time; what is read is held here, so a reopen seeks past it)."""
        read = 0
        while len(self._ready) < want and not self._eof and read < FILL_LINES:
            assert self._file is not None
            chunk = self._file.readlines(65536)
            if not chunk:
                self._eof = True
                self._ready.extend(self._stamper.end())
                return
            read += len(chunk)
            # as read_text(errors="replace").splitlines() split the whole log: \r, \r\n too
            for ln in b"".join(chunk).decode("ascii", "replace").splitlines():
                if ln.strip() and not ln.startswith("#"):
                    self._ready.extend(self._stamper.feed(ln))

    def read(self, timeout: float) -> Lines:
        self._fill(200 if self.speed <= 0 else 1)
        if not self._ready:
            if self._eof:
                raise EOFError(self.describe)
            return []  # no anchor yet in FILL_LINES lines: read on at the next call
        if self._t0 is None:
            self._t0 = self._ready[0][0]
        if self.speed <= 0:  # as fast as possible, in batches so stop is checked often
            n = min(len(self._ready), 200)
        else:
            if self._wall0 is None:  # just opened: the next line is due now
                self._wall0 = time.monotonic() - (self._ready[0][0] - self._t0) / self.speed
            now_rec = self._t0 + (time.monotonic() - self._wall0) * self.speed
            n = 0
            while n < len(self._ready) and self._ready[n][0] <= now_rec:
                n += 1
            if n == 0:  # nothing due yet: sleep until the next line (or the timeout)
                wait = (self._ready[0][0] - now_rec) / self.speed
                self._stop.wait(min(timeout, max(0.0, wait)))
                return []
        out = [self._ready.popleft() for _ in range(n)]
        self._i += n
        return out


def make_source(spec: str, *, baud: int = 4800, replay_speed: float = 1.0,
                stop: threading.Event | None = None, idle_timeout_s: float = 0.0) -> LineSource:
    """``idle_timeout_s`` applies to serial and TCP: a UDP listener cannot tell a silent sender
    from a gone one and reopening would not help (the NMEA driver reports its silence); a file
    has no wall time."""
    kind, _, rest = spec.partition(":")
    if kind == "serial" and rest:
        return SerialSource(rest, baud, idle_timeout_s)
    if kind == "udp":
        return UdpSource(rest)
    if kind == "tcp":
        return TcpSource(rest, idle_timeout_s, stop=stop)
    if kind == "file" and rest:
        return FileSource(rest, replay_speed, stop)
    raise ValueError(f"nmea_source {spec!r}: expected serial:DEVICE, udp:HOST:PORT, "
                     "tcp:HOST:PORT or file:PATH")
