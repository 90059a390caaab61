"""Monitor service: records every published key to MCAP and raises alerts on usv/monitor/alerts.

Reads: every key of schemas/registry.py PUBLISHED (sensors, truth, fused, CR, path, risk, map,
alerts of other monitors, health) and the liveliness tokens usv/alive/*.
Writes: usv/monitor/alerts; MCAP files in ``log_dir`` (recorder.py); its health.

Zenoh threads only append (key, payload, receive time) to a queue; this service's loop decodes,
validates, writes the file, derives the Foxglove channels and runs the alert rules, in one thread.
"""

from __future__ import annotations

import collections
import functools
import logging
import math
import time
from collections.abc import Callable
from typing import Any

import zenoh

from schemas.registry import (
    ALERTS,
    ALIVE,
    CR,
    FUSED,
    GPS,
    HEALTH,
    MAP,
    PATH,
    PUBLISHED,
    RISK,
    SENSORS,
    TRUTH,
    Topic,
    load_schema,
)
from services.monitor import foxglove_convert as fx
from services.monitor.alerts import Alert, AlertConfig, AlertRules
from services.monitor.fastpath import decode_to_json, to_json
from services.monitor.foxglove_schemas import SCHEMAS as FOXGLOVE_SCHEMAS
from services.monitor.recorder import Recorder, RecorderConfig
from services.monitor.settings import MonitorSettings
from usv.bus import Overflow
from usv.codec import MessageError, encode
from usv.runtime import ServiceRuntime
from usv.session import ZenohSettings

NAME = "monitor"
log = logging.getLogger(__name__)

SENSOR_TOPICS = {t.name for t in SENSORS}  # advance sensor time
LATCHED = {MAP.name, PATH.name, RISK.name}  # repeated at the head of each new file
BATCH = 2000  # messages handled between two ticks of the loop (fewer if STEP_S runs out)
STEP_S = 0.05  # wall seconds of handling between two checks of the stop event and the timers
# a lost token is judged this long (wall s) after it came: the service's last health, sent
# before its token went, arrives on another Zenoh thread and may be queued just after it
LOST_GRACE_S = 0.25
# On SIGTERM the queue's rest is written within the 2 s exit budget: fully handled (Foxglove
# channels, alert rules) for SHUTDOWN_FULL_S, then raw (decoded, validated, written to its JSON
# channel, nothing derived) until SHUTDOWN_DRAIN_S after the stop; what is left then is dropped
# (counted, logged). The rest of the budget: finishing the file, closing the session, exiting.
SHUTDOWN_FULL_S = 0.1
SHUTDOWN_DRAIN_S = 1.2
# input quiet this long (counted from the stop at the earliest): nothing more on its way, stop
# subscribing. Generous: on a loaded machine delivery from the router pauses for tens of ms (with
# 50 ms, and counted from the last message only, a CI run lost a burst's last 25 messages and a
# loaded local run all 5,500).
SHUTDOWN_QUIET_S = 0.1
SHUTDOWN_LISTEN_S = 0.4  # stop subscribing this long after the stop request at the latest
_LOG_LEVEL = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def schema_name(schema: str) -> str:
    """MCAP schema name of one of our messages (Foxglove's are ``foxglove.*``)."""
    return f"usv.{schema}"


def schema_body(name: str) -> dict[str, Any]:
    if name in FOXGLOVE_SCHEMAS:
        return FOXGLOVE_SCHEMAS[name]
    return load_schema(name.removeprefix("usv."))


def all_keys_pattern() -> str:
    """One key expression covering every PUBLISHED key (their common leading chunks + ``/**``),
    derived from the registry rather than spelled here."""
    chunks = [t.pattern.split("/") for t in PUBLISHED]
    common: list[str] = []
    for parts in zip(*chunks, strict=False):
        if len(set(parts)) != 1 or "*" in parts[0]:
            break
        common.append(parts[0])
    return "/".join([*common, "**"])


@functools.lru_cache(maxsize=4096)  # bounded: keys come from the network
def topic_for_key(key: str) -> Topic | None:
    """The registry topic a key (relative to the namespace) belongs to; None if not PUBLISHED."""
    try:
        k = zenoh.KeyExpr(key)
    except zenoh.ZError:
        return None
    return next((t for t in PUBLISHED if zenoh.KeyExpr(t.pattern).includes(k)), None)


class KeyFilter:
    """include / exclude key expressions (relative to the namespace), decided once per key."""

    def __init__(self, include: list[str], exclude: list[str]) -> None:
        self._inc = [zenoh.KeyExpr(k) for k in include]
        self._exc = [zenoh.KeyExpr(k) for k in exclude]
        self._cache: dict[str, bool] = {}

    def __call__(self, key: str) -> bool:
        ok = self._cache.get(key)
        if ok is None:
            k = zenoh.KeyExpr(key.lstrip("/"))  # derived channels: /foxglove/x -> foxglove/x
            ok = ((not self._inc or any(i.includes(k) for i in self._inc))
                  and not any(e.includes(k) for e in self._exc))
            if len(self._cache) >= 4096:  # keys come from the network: keep the cache bounded
                self._cache.clear()
            self._cache[key] = ok
        return ok


def recorder_config(s: MonitorSettings) -> RecorderConfig:
    return RecorderConfig(log_dir=s.log_dir, file_prefix=s.file_prefix,
                          rotate_size_bytes=int(s.rotate_size_mib * 2**20),
                          rotate_duration_s=s.rotate_duration_s, flush_period_s=s.flush_period_s,
                          fsync=s.fsync, chunk_bytes=s.chunk_kib * 1024,
                          compression=s.compression, retry_s=s.retry_s)


def alert_config(s: MonitorSettings) -> AlertConfig:
    return AlertConfig(cr_tolerant_pct=s.cr_tolerant_pct, cr_hysteresis_pct=s.cr_hysteresis_pct,
                       cr_clear_s=s.cr_clear_s,
                       stale_fused_s=s.stale_fused_s, stale_plan_s=s.stale_plan_s,
                       silence_s=s.silence_s, startup_silence_s=s.startup_silence_s,
                       rejection_alert_interval_s=s.rejection_alert_interval_s,
                       resync_after=s.resync_after)


class Monitor:
    def __init__(self, s: MonitorSettings, rt: ServiceRuntime) -> None:
        self.s, self.rt, self.bus = s, rt, rt.bus
        self.selected = KeyFilter(s.include, s.exclude)
        self.rules = AlertRules(alert_config(s), time.monotonic())
        self._pending: list[Alert] = []  # alerts raised from inside the recorder
        self.recorder = Recorder(
            recorder_config(s), schema_body,
            metadata={"namespace": self.bus.namespace, "service": NAME,
                      "log_time": "wall clock receive time, ns since Unix epoch",
                      "publish_time": "message stamp_ns, sensor/simulation time"},
            on_error=lambda m: self._pending.append(Alert("error", "recorder", m, {},
                                                          self.rules.now_ns)),
            on_recover=lambda m: self._pending.append(Alert("info", "recorder", m, {},
                                                            self.rules.now_ns)))
        # (key, payload, receive time: wall ns for the file, monotonic s for the flush deadline)
        self._q: collections.deque[tuple[str, bytes, int, float]] = collections.deque()
        self.overflow = Overflow("monitor: sample queue", s.queue_max)
        self._live: collections.deque[tuple[str, bool]] = collections.deque()
        self._live_due: collections.deque[tuple[float, str, bool]] = collections.deque()
        self.received = 0  # samples taken in by the Zenoh callback (queued), since start
        self._last_rx = 0.0  # monotonic time of the latest sample
        self.raw_at_shutdown = 0  # written without Foxglove channels or alert rules (shutdown)
        self._subs: list[Any] = []
        self._unsubscribed = False  # stopping: our own alerts no longer come back to be recorded
        self._prefix = f"{self.bus.namespace}/" if self.bus.namespace else ""
        self._alert_pub = self.bus.publisher(ALERTS)
        self._last_vessel_ns: int | None = None
        self._last_tick = 0.0
        self._error_logged: dict[str, float] = {}  # per kind of _guarded's errors: last logged
        self._handlers: dict[str, Callable[[dict[str, Any], int], list[Alert]]] = {
            FUSED.name: self._on_fused, PATH.name: self._on_path, RISK.name: self._on_risk,
            CR.name: self._on_cr, MAP.name: self._on_map, HEALTH.name: self._on_health,
            TRUTH.name: self._on_truth, GPS.name: self._on_gps, ALERTS.name: self._on_alert,
        }

    # --- Zenoh side (its threads): only queue --------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        q = self._q
        if len(q) >= self.overflow.maxsize:
            self.overflow.drop()
            return
        self.received += 1
        self._last_rx = now = time.monotonic()
        q.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns(), now))
        self.overflow.queued(len(q))

    @property
    def queue_dropped(self) -> int:
        """Samples lost to the full queue, and those left unwritten at shutdown."""
        return self.overflow.dropped

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).removeprefix(self.bus.key(ALIVE, service=""))
        self._live.append((name, sample.kind == zenoh.SampleKind.PUT))

    def start(self) -> None:
        self.recorder.open()
        session = self.bus.session
        # One subscriber for every key: zenoh-python runs each subscriber's callbacks on its own
        # thread, so only a single subscription keeps the order in which messages arrived.
        # Our own alerts and health come back through it too (local delivery), so they are
        # recorded in the same stream as everything else.
        self._subs.append(session.declare_subscriber(self.bus.key(all_keys_pattern()),
                                                     self._on_sample))
        self._subs.append(session.liveliness().declare_subscriber(
            self.bus.key(ALIVE, service="*"), self._on_liveliness, history=True))
        self.rt.details = self.details

    # --- the loop ------------------------------------------------------------------------

    def step(self) -> bool:
        """Handle up to BATCH queued messages, then the timers; False if nothing was queued."""
        q = self._q
        n = 0
        until = time.monotonic() + STEP_S
        # the budget is looked at before every message (a monotonic read is ~50 ns): looked at
        # every 64th only, a run of slow ones (large maps) held the stop request and the flush
        # deadline for 63 of them, seconds
        while q and n < BATCH and time.monotonic() < until:
            self._guarded(self._handle, q.popleft())
            n += 1
        now = time.monotonic()
        self._judge_liveliness(now)
        self.recorder.tick(now)
        if now - self._last_tick >= 0.2:
            self._last_tick = now
            self._emit(self.rules.tick(now))
        if self._pending:
            pending, self._pending = self._pending, []
            self._emit(pending)
        self.rt.state = "degraded" if self.recorder.error else "running"
        return n > 0

    def _judge_liveliness(self, now: float, force: bool = False) -> None:
        """Alerts of the tokens that came and went, a loss LOST_GRACE_S after it arrived (the
        health sent before it may be queued just after it); ``force``: every one now (the
        monitor is stopping)."""
        while self._live:  # in order of arrival: a service back waits for its loss before it
            name, alive = self._live.popleft()
            self._live_due.append((now if alive else now + LOST_GRACE_S, name, alive))
        while self._live_due and (force or self._live_due[0][0] <= now):
            _, name, alive = self._live_due.popleft()
            self._emit(self.rules.on_liveliness(name, alive))

    def _record(self, key: str, payload: bytes, recv_ns: int,
                recv_mono: float | None = None) -> tuple[Topic, dict] | None:
        """Decode, validate and write one message to its own JSON channel; (topic, message), or
        None if rejected (counted)."""
        rel = key[len(self._prefix):] if self._prefix and key.startswith(self._prefix) else key
        topic = topic_for_key(rel)
        if topic is None:
            self.bus.stats.reject("unknown key", f"{rel} is not in schemas/registry.py")
            return None
        try:
            msg, data = decode_to_json(topic.schema, payload)
        except MessageError as exc:  # counted and logged, as the bus does
            self.bus.stats.reject(f"{topic.schema}: malformed", exc.reason)
            return None
        self.bus.stats.count(self.bus.stats.received, topic.schema)
        if self.selected(rel):
            self.recorder.write(rel, schema_name(topic.schema), data, recv_ns, msg["stamp_ns"],
                                latch=topic.name in LATCHED, received=recv_mono)
        return topic, msg

    def _handle(self, key: str, payload: bytes, recv_ns: int,
                recv_mono: float | None = None) -> None:
        """Record one message, derive its Foxglove channels and run the alert rules on it."""
        got = self._record(key, payload, recv_ns, recv_mono)
        if got is None:
            return
        topic, msg = got
        stamp = msg["stamp_ns"]
        alerts: list[Alert] = []
        if topic.name in SENSOR_TOPICS:
            alerts += self.rules.on_sensor(stamp, time.monotonic())
            # the rules' sensor time: the newest stamp, re-based after a clock reset (a newest
            # stamp of its own stayed 10 years ahead after one sample stamped so)
            self.rt.sim_time_ns = self.rules.now_ns
        handler = self._handlers.get(topic.name)
        if handler is not None:
            alerts += handler(msg, recv_ns)
        self._emit(alerts)

    def _guarded(self, handle: Callable[..., Any], item: tuple[str, bytes, int, float]) -> Any:
        """``handle(*item)``, or None if it raised: bad input is rejected before this, so that is
        a bug hit by one message; it is counted and logged (with its traceback, at most once a
        second per kind), and the loop goes on with the next message rather than exiting."""
        try:
            return handle(*item)
        except Exception as exc:
            topic = topic_for_key(item[0].removeprefix(self._prefix))
            what = f"{topic.schema if topic else 'unknown key'}: handling failed"
            self.bus.stats.count(self.bus.stats.rejected, what)  # in health: a rejections alert
            now = time.monotonic()
            if now - self._error_logged.get(what, -math.inf) >= 1.0:
                self._error_logged[what] = now
                log.error("%s (%d so far): %s, key %s", what, self.bus.stats.rejected[what],
                          type(exc).__name__, item[0], exc_info=True)
            return None

    def _derived(self, channel: str, schema: str, make: Callable[[dict], dict], msg: dict,
                 recv_ns: int, latch: bool = False) -> None:
        if not self.s.foxglove or not self.selected(channel):
            return
        try:  # the encoding too: a finite input can make an infinite output (1e200 squared)
            data = to_json(make(msg))
        except Exception as exc:  # any of them, e.g. cv2.error of an empty PNG
            # one message's values, not a fault of the monitor: its raw message is recorded
            self.bus.stats.reject(f"{schema}: not convertible",
                                  f"{channel} from {msg.get('source')!r} stamped "
                                  f"{msg['stamp_ns']}: {type(exc).__name__}: {exc}")
            return
        self.recorder.write(channel, schema, data, recv_ns, msg["stamp_ns"], latch=latch)

    def _on_fused(self, m: dict, recv_ns: int) -> list[Alert]:
        self._derived("/foxglove/fused", "foxglove.LocationFix", fx.location_from_fused, m,
                      recv_ns)
        period_ns = 1e9 / self.s.vessel_marker_hz if self.s.vessel_marker_hz > 0 else None
        if period_ns is not None and (self._last_vessel_ns is None
                                      or m["stamp_ns"] - self._last_vessel_ns >= period_ns
                                      or m["stamp_ns"] < self._last_vessel_ns):
            self._last_vessel_ns = m["stamp_ns"]
            self._derived("/foxglove/vessel", "foxglove.GeoJSON", fx.geojson_vessel, m, recv_ns)
        return self.rules.on_fused(m["stamp_ns"])

    def _on_truth(self, m: dict, recv_ns: int) -> list[Alert]:
        self._derived("/foxglove/truth", "foxglove.LocationFix", fx.location_from_truth, m,
                      recv_ns)
        return []

    def _on_gps(self, m: dict, recv_ns: int) -> list[Alert]:
        self._derived("/foxglove/gps", "foxglove.LocationFix", fx.location_from_gps, m, recv_ns)
        return []

    def _on_path(self, m: dict, recv_ns: int) -> list[Alert]:
        self._derived("/foxglove/path", "foxglove.GeoJSON", fx.geojson_from_path, m, recv_ns,
                      latch=True)
        return self.rules.on_plan(m["stamp_ns"])

    def _on_map(self, m: dict, recv_ns: int) -> list[Alert]:
        self._derived("/foxglove/map", "foxglove.Grid", fx.grid_from_map, m, recv_ns, latch=True)
        return []

    def _on_risk(self, m: dict, recv_ns: int) -> list[Alert]:
        # ra_assessed: not in logs recorded before it existed
        extra = {k: m[k] for k in ("alpha", "cr_pct", "w_cr", "w_obs", "min_dobs_cells",
                                   "d_safe_cells", "ra_assessed") if k in m}
        return self.rules.on_risk(m["stamp_ns"], m["ra"], extra)

    def _on_cr(self, m: dict, recv_ns: int) -> list[Alert]:
        return self.rules.on_cr(m["stamp_ns"], m["cr_pct"], {"mode": m["mode"]})

    def _on_health(self, m: dict, recv_ns: int) -> list[Alert]:
        return self.rules.on_health(m["service"], m["rejected"], time.monotonic(), m["state"])

    def _on_alert(self, m: dict, recv_ns: int) -> list[Alert]:  # ours or another monitor's
        self._derived("/foxglove/alerts", "foxglove.Log", fx.log_from_alert, m, recv_ns)
        return []

    def _emit(self, alerts: list[Alert]) -> None:
        for a in alerts:
            msg = a.to_msg(NAME)
            log.log(_LOG_LEVEL[a.level], "alert %s: %s %s", a.kind, a.reason, a.values)
            try:  # recorded when it comes back through our own subscription
                self._alert_pub.put(msg)
            except Exception:  # a bad value in an alert must not stop the monitor
                log.exception("alert not published")
                continue
            if self._unsubscribed:  # stopping: it will not come back, written here (raw)
                self._guarded(self._record, (self.bus.key(ALERTS), encode(ALERTS.schema, msg),
                                             time.time_ns(), None))

    def details(self) -> dict[str, Any]:
        r = self.recorder
        return {"file": str(r.path) if r.path else None, "files": len(r.files),
                "written": r.written, "dropped_write": r.dropped,
                "dropped_queue": self.queue_dropped, "queue": len(self._q),
                "received": self.received, "raw_at_shutdown": self.raw_at_shutdown,
                "recorder_error": r.error, "alive": sorted(self.rules.alive),
                "lost": sorted(self.rules.lost)}

    def _unsubscribe(self) -> None:
        self._unsubscribed = self._unsubscribed or bool(self._subs)
        for sub in reversed(self._subs):
            try:
                sub.undeclare()
            except Exception:  # already gone with the session
                pass
        self._subs.clear()

    def close(self, stopped_at: float | None = None) -> None:
        """Write everything received, finish the file.

        ``stopped_at``: monotonic time of the stop request. Until the input has been quiet for
        SHUTDOWN_QUIET_S since the stop (at most SHUTDOWN_LISTEN_S), it keeps its subscription, so
        messages already on their way to it (in Zenoh's buffers) are recorded too, then stops
        subscribing. Queued messages are fully handled for SHUTDOWN_FULL_S, then written raw
        (the raw path skips the Foxglove conversions and alert rules, a fused state's biggest
        costs); only what is left SHUTDOWN_DRAIN_S after the stop is dropped, counted, logged.
        """
        t0 = time.monotonic() if stopped_at is None else stopped_at
        q = self._q
        backlog = len(q)
        full_until, deadline = t0 + SHUTDOWN_FULL_S, t0 + SHUTDOWN_DRAIN_S
        listen_until = t0 + SHUTDOWN_LISTEN_S
        n = raw = 0
        while True:
            now = time.monotonic()
            if now >= deadline:
                break
            # quiet since the stop too: input on its way but held up (a loaded machine) has at
            # least that long to come, even when the last message came well before the stop
            if self._subs and (now >= listen_until or (
                    not q and now - max(self._last_rx, t0) >= SHUTDOWN_QUIET_S)):
                self._unsubscribe()
            elif self._subs:
                self._judge_liveliness(now)
            if q:
                if now < full_until:
                    self._guarded(self._handle, q.popleft())
                else:
                    got = self._guarded(self._record, q.popleft())
                    if got is not None and got[0] is HEALTH:  # cheap, and a "stopping" one
                        self._emit(self._on_health(got[1], 0))  # tells a clean loss
                    raw += 1
                n += 1
            elif self._subs:
                time.sleep(0.001)  # still arriving: let Zenoh's thread deliver it
            else:
                break
        self._unsubscribe()
        # a loss still in its grace: judged now, with every health handled by now, and its alert
        # written here (_emit: it would come back through the subscription, which is gone)
        self._judge_liveliness(time.monotonic(), force=True)
        self.raw_at_shutdown += raw
        if q:
            log.error("shutdown: %d queued messages not written (no time left), %d written",
                      len(q), n)
            self.overflow.dropped += len(q)  # logged just above, not as an overflow
            q.clear()
        elif n:
            log.info("shutdown: %d queued messages written (%d queued at the stop; %d without "
                     "Foxglove channels or alert rules) in %.2f s", n, backlog, raw,
                     time.monotonic() - t0)
        self.recorder.close()
        if self.recorder.path:
            log.info("finished %s (%d messages written, %d received, %d dropped)",
                     self.recorder.path, self.recorder.written, self.received,
                     self.queue_dropped + self.recorder.dropped)


def main(settings: MonitorSettings, zs: ZenohSettings) -> int:
    with ServiceRuntime(NAME, zs) as rt:
        try:
            mon = Monitor(settings, rt)
        except (ValueError, zenoh.ZError) as exc:  # a bad setting: say which, do not start
            log.error("monitor: bad settings: %s", exc)
            return 2
        mon.start()
        rt.ready()
        try:
            while not rt.stop.is_set():
                if not mon.step():
                    rt.wait(0.01)
        finally:
            mon.close()  # within STEP_S of the stop request
    return 0
