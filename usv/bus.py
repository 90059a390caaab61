"""Typed publish/subscribe over a Zenoh session: keys from the registry, payloads through the
codec, a vessel namespace in front of every key, and counters of what went in, out, and was
rejected. A bad payload is logged (rate-limited), counted, and dropped; the handler never sees it.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import zenoh

from schemas.registry import ALIVE, Topic
from usv.codec import MessageError, decode, encode, shorten

log = logging.getLogger(__name__)
REASON_CHARS = 200  # longest rejection reason logged

Handler = Callable[[Topic, dict], None]
TimedHandler = Callable[[Topic, dict, float], None]  # + perf_counter() at the sample's arrival


class Stats:
    """Thread-safe counters: received / published per message, rejected per reason."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.received: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self._last_log: dict[str, float] = {}

    def count(self, counter: Counter[str], name: str) -> None:
        with self._lock:
            counter[name] += 1

    def reject(self, what: str, reason: str) -> None:
        """Count a rejected input and log it, at most once a second per kind."""
        with self._lock:
            self.rejected[what] += 1
            n = self.rejected[what]
            now = time.monotonic()
            due = now - self._last_log.get(what, 0.0) >= 1.0
            if due:
                self._last_log[what] = now
        if due:
            # a 60 kB line must not become a 60 kB log line
            log.warning("rejected %s (%d so far): %s", what, n, shorten(reason, REASON_CHARS))

    def snapshot(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {"received": dict(self.received), "published": dict(self.published),
                    "rejected": dict(self.rejected)}


class Publisher:
    def __init__(self, bus: Bus, topic: Topic, key: str) -> None:
        self._bus, self.topic = bus, topic
        self._pub = bus.session.declare_publisher(key)

    def put(self, msg: dict) -> None:
        self._pub.put(encode(self.topic.schema, msg))
        self._bus.stats.count(self._bus.stats.published, self.topic.schema)


class Overflow:
    """Drops from a bounded queue: counted in ``dropped``, and the start of each overflow logged,
    once until the queue has drained to half (a saturated queue would otherwise log at every
    message). Shared by the services' input queues, so none of them drops silently."""

    def __init__(self, name: str, maxsize: int) -> None:
        self.name, self.maxsize = name, maxsize
        self.dropped = 0
        self.active = False  # dropped since the queue was last at most half full
        self._lock = threading.Lock()  # Zenoh delivers on several threads

    def drop(self) -> None:
        """One message lost to the full queue."""
        with self._lock:
            self.dropped += 1
            if self.active:
                return
            self.active = True
            n = self.dropped
        log.warning("%s full (%d messages): dropping input, %d dropped so far",
                    self.name, self.maxsize, n)

    def queued(self, size: int) -> None:
        """A message was queued; ``size``: the queue's length now."""
        # half, or for a queue of one: a put found room, so it had drained (1 // 2 is 0: never)
        if not self.active:  # the common case, every put: no lock (a drop() racing it sets
            return  # active after this read, and the next put sees it)
        with self._lock:  # against a drop() on another of Zenoh's threads
            if self.active and size <= max(self.maxsize // 2, 1):
                self.active = False


class Inbox:
    """One queue for every subscription of a service, so its loop handles them in one thread."""

    def __init__(self, maxsize: int = 100_000, name: str = "inbox") -> None:
        self._q: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize)
        self.name = name
        self.overflow = Overflow(name, maxsize)

    @property
    def dropped(self) -> int:
        return self.overflow.dropped

    def put(self, topic: Topic, msg: dict, *extra: Any) -> None:
        """Queue ``(topic, msg, *extra)``; ``get`` returns the same tuple. A full queue drops
        it (``Overflow``: counted in ``dropped``, the start of each overflow logged)."""
        try:
            self._q.put_nowait((topic, msg, *extra))
        except queue.Full:
            self.overflow.drop()
            return
        self.overflow.queued(self._q.qsize())

    def get(self, timeout: float) -> tuple[Any, ...] | None:
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None

    def qsize(self) -> int:
        return self._q.qsize()


class InlineWhenIdle:
    """Hands ``(topic, msg, *extra)`` to ``handle`` in arrival order, one at a time. A message of
    an ``inline`` topic runs on the caller's (Zenoh's) thread when nothing is running and at most
    ``max_ahead`` messages are queued, right after those (they arrived first); otherwise, and for
    every other topic, it is queued for ``run_once`` on the service's own thread. A full queue
    drops the message (``Overflow``: counted in ``dropped``, the start of each overflow logged).

    Why: the latency-critical message (a GPS fix) then skips the thread hand-off, which is most of
    its time in the service, while the high-rate stream (IMU) holds up Zenoh's reading of the link
    only for the few samples a fix must wait for anyway. Order is kept because a message runs
    inline only together with everything that arrived before it. A handler that raises is logged
    and counted in ``errors``; the messages after it still run.
    """

    def __init__(self, handle: Callable[..., None], inline: tuple[Topic, ...],
                 maxsize: int = 100_000, max_ahead: int = 32, name: str = "inbox") -> None:
        self._handle, self._maxsize, self._max_ahead = handle, maxsize, max_ahead
        self._inline = frozenset(t.key for t in inline)
        self._cv = threading.Condition()
        self._q: deque[tuple[Any, ...]] = deque()
        self._busy = False
        self.overflow = Overflow(name, maxsize)
        self.inlined = 0  # messages of the inline topics handled on a caller's thread
        self.errors = 0

    def put(self, topic: Topic, msg: dict, *extra: Any) -> None:
        item = (topic, msg, *extra)
        with self._cv:
            if (self._busy or len(self._q) > self._max_ahead
                    or topic.key not in self._inline):
                if len(self._q) >= self._maxsize:
                    self.overflow.drop()
                else:
                    self._q.append(item)
                    self.overflow.queued(len(self._q))
                    self._cv.notify()
                return
            self._busy = True
            items = [*self._q, item]
            self._q.clear()
            self.inlined += sum(1 for it in items if it[0].key in self._inline)
        self._run(items)

    @property
    def dropped(self) -> int:
        """Messages lost to a full queue."""
        return self.overflow.dropped

    def run_once(self, timeout: float) -> bool:
        """Handle the oldest queued message, waiting up to ``timeout`` s; False if none."""
        with self._cv:
            if not self._cv.wait_for(lambda: self._q and not self._busy, timeout):
                return False
            item = self._q.popleft()
            self._busy = True
        self._run([item])
        return True

    def _run(self, items: list[tuple[Any, ...]]) -> None:
        done = 0
        try:
            for item in items:
                try:
                    self._handle(*item)
                except Exception:
                    self.errors += 1
                    log.exception("handler for %s failed", item[0].name)
                done += 1
        finally:
            with self._cv:
                self._busy = False
                if done < len(items):  # interrupted (KeyboardInterrupt...): back, in order
                    self._q.extendleft(reversed(items[done:]))
                if self._q:
                    self._cv.notify()

    def qsize(self) -> int:
        with self._cv:
            return len(self._q)


class Bus:
    def __init__(self, session: zenoh.Session, namespace: str = "", service: str = "") -> None:
        self.session = session
        self.namespace = namespace.strip("/")
        self.service = service
        self.stats = Stats()
        self._keep: list[Any] = []  # declared entities live as long as the bus

    def key(self, topic: Topic | str, **fields: str) -> str:
        k = topic.key_for(**fields) if isinstance(topic, Topic) else topic.format(**fields)
        return f"{self.namespace}/{k}" if self.namespace else k

    def pattern(self, topic: Topic) -> str:
        return self.key(topic.pattern)

    def publisher(self, topic: Topic, **fields: str) -> Publisher:
        return Publisher(self, topic, self.key(topic, **fields))

    def decode(self, topic: Topic, payload: bytes, what: str | None = None) -> dict | None:
        """Decode or count a rejection; None when rejected."""
        try:
            msg = decode(topic.schema, payload)
        except MessageError as exc:
            self.stats.reject(what or f"{topic.schema}: malformed", exc.reason)
            return None
        self.stats.count(self.stats.received, topic.schema)
        return msg

    def subscribe(self, topic: Topic, handler: Handler, key: str | None = None) -> None:
        """Call ``handler(topic, msg)`` on a Zenoh thread for every valid message on ``topic``.

        ``key`` overrides the subscription key (already namespaced), e.g. a wildcard.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            msg = self.decode(topic, sample.payload.to_bytes())
            if msg is not None:
                try:
                    handler(topic, msg)
                except Exception:  # a handler bug must not kill Zenoh's thread
                    log.exception("handler for %s failed", topic.key)
                    self.stats.reject(f"{topic.schema}: handler error", "see traceback")

        sub = self.session.declare_subscriber(key or self.pattern(topic), on_sample)
        self._keep.append(sub)

    def subscribe_group(self, topics: tuple[Topic, ...], handler: Handler | TimedHandler,
                        timed: bool = False,
                        on_refused: Callable[[Topic], None] | None = None) -> None:
        """Like ``subscribe`` for several topics, through ONE subscriber on their common prefix.

        zenoh-python runs each subscriber's callbacks on its own thread, so separate
        subscriptions lose the order between keys; one subscriber keeps the publisher's order
        (e.g. a GPS fix stays between the IMU samples around it). Other keys under the prefix
        are ignored. ``timed``: the handler also gets ``time.perf_counter()`` taken as the sample
        arrived, before decoding (for a service's own arrival -> output latency). ``on_refused``:
        also told the topic of each payload refused (after it is counted in ``stats``).
        """
        chunks = [t.pattern.split("/") for t in topics]
        common = []
        for parts in zip(*chunks, strict=False):
            if len(set(parts)) != 1 or "*" in parts[0]:
                break
            common.append(parts[0])
        exact = {self.key(t): t for t in topics if "*" not in t.pattern}
        wild = [(zenoh.KeyExpr(self.pattern(t)), t) for t in topics if "*" in t.pattern]

        def on_sample(sample: zenoh.Sample) -> None:
            t_in = time.perf_counter()
            key = str(sample.key_expr)
            topic = exact.get(key) or next((t for ke, t in wild if ke.includes(key)), None)
            if topic is None:
                return
            msg = self.decode(topic, sample.payload.to_bytes())
            if msg is None:
                if on_refused is not None:
                    on_refused(topic)
            else:
                try:
                    if timed:
                        handler(topic, msg, t_in)  # type: ignore[call-arg]
                    else:
                        handler(topic, msg)  # type: ignore[call-arg]
                except Exception:
                    log.exception("handler for %s failed", topic.key)
                    self.stats.reject(f"{topic.schema}: handler error", "see traceback")

        prefix = self.key("/".join([*common, "**"]))
        self._keep.append(self.session.declare_subscriber(prefix, on_sample))

    def declare_queryable(self, key_topic: Topic, handler: Callable[[zenoh.Query], None]) -> None:
        self._keep.append(self.session.declare_queryable(self.key(key_topic), handler))

    def liveliness_token(self, service: str) -> Any:
        tok = self.session.liveliness().declare_token(self.key(ALIVE, service=service))
        self._keep.append(tok)
        return tok

    def alive_services(self, timeout: float = 1.0) -> list[str]:
        """Names of services whose liveliness token is present."""
        prefix = self.key(ALIVE, service="")
        names = []
        for reply in self.session.liveliness().get(self.key(ALIVE, service="*"), timeout=timeout):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr)[len(prefix):])
        return sorted(set(names))  # a session holding a token itself sees it twice

    def close(self) -> None:
        for ent in reversed(self._keep):
            try:
                ent.undeclare()
            except Exception:  # already gone with the session
                pass
        self._keep.clear()
