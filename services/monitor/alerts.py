"""Alert rules of the monitor: numbers in, alerts out. No I/O, no clock of its own.

The service feeds it what it sees (risk grades, confidence rates, stamps of sensor, fused and plan
messages, liveliness changes, health rejection counters) and a wall-clock reading for the two
operational rules (silence watchdog, rejection rate limit); it returns the alerts to publish.

Rules (docs/monitor.md has the reasoning):
- risk_grade_change: RA differs from the previous RA (the first RA is compared with 0).
  Level: error when it reaches 3, warning when it rises, info when it falls.
- low_cr: CR drops below the tolerant value A (Table III) -> warning; cleared (info) once CR has
  stayed at A + hysteresis or above for ``cr_clear_s`` of sensor time (a CR that dips at every
  other fix near land is one episode, not an alert pair per fix).
- stale: in sensor time, newest sensor stamp - newest fused (or plan) stamp > limit -> warning,
  info when it comes back; in wall time, no sensor message for ``silence_s`` (before the first
  one: ``startup_silence_s``) -> error.
- service_lost / service_back: a liveliness token disappears (error; info when the service's last
  health said ``stopping``: a clean shutdown) / reappears (info).
- rejections: a service's total of rejected inputs rises (warning), at most once per interval.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

NS = 1_000_000_000


@dataclass(frozen=True)
class Alert:
    level: str  # info | warning | error (schemas/monitor_alert.json)
    kind: str
    reason: str
    values: dict[str, Any]
    stamp_ns: int  # sensor/simulation time the alert refers to

    def to_msg(self, source: str) -> dict[str, Any]:
        return {"stamp_ns": int(self.stamp_ns), "source": source, "level": self.level,
                "kind": self.kind, "reason": self.reason, "values": dict(self.values)}


@dataclass
class AlertConfig:
    cr_tolerant_pct: float = 75.0  # A, percent (Table III)
    cr_hysteresis_pct: float = 2.0  # CR must reach A + this to clear low_cr
    cr_clear_s: float = 30.0  # ...and stay there this long in sensor time (0: at once)
    stale_fused_s: float = 5.0  # sensor-time limit without nav/fused
    stale_plan_s: float = 60.0  # sensor-time limit without plan/path
    silence_s: float = 5.0  # wall-time limit without any sensor message
    startup_silence_s: float = 30.0  # the same limit before the first sensor message
    rejection_alert_interval_s: float = 10.0  # wall time between rejection alerts per service
    # this many sensor messages in a row stamped more than stale_fused_s behind sensor time
    # re-base it on them (a sensor clock reset, as fusion's `time: reset` after as many): else
    # one message an hour ahead left every stream "stale" for good
    resync_after: int = 50


@dataclass
class _Stream:
    """Freshness of one derived stream (fused state, plan) in sensor time."""

    what: str
    limit_s: float
    last_ns: int | None = None
    stale: bool = False


@dataclass
class _Rejections:
    last: dict[str, int] = field(default_factory=dict)  # newest counters seen
    alerted: dict[str, int] = field(default_factory=dict)  # counters at the last alert/baseline
    last_alert_wall_s: float | None = None


class AlertRules:
    def __init__(self, cfg: AlertConfig, start_wall_s: float) -> None:
        self.cfg = cfg
        self.sensor_ns: int | None = None  # newest sensor stamp: the monitor's sensor time
        self.first_sensor_ns: int | None = None
        self._last_sensor_wall_s = start_wall_s
        self._silent = False
        self._streams = {"fused": _Stream("fused state", cfg.stale_fused_s),
                         "plan": _Stream("plan", cfg.stale_plan_s)}
        self.ra: int | None = None
        self.cr_low = False
        self._cr_ok_since_ns: int | None = None  # while low: start of the run at A + hysteresis
        self._cr_dips, self._cr_min = 0, 100.0  # while low: readings below A, the lowest
        self.alive: set[str] = set()
        self.lost: set[str] = set()
        self._rej: dict[str, _Rejections] = {}
        self._state: dict[str, str] = {}  # last health state per service
        self._behind = 0  # consecutive sensor messages far behind sensor time

    @property
    def now_ns(self) -> int:
        return self.sensor_ns or 0

    # --- sensor time and staleness ---------------------------------------------------------

    def on_sensor(self, stamp_ns: int, wall_s: float) -> list[Alert]:
        """A sensor message (GPS, IMU, compass, truth): advances sensor time."""
        out: list[Alert] = []
        if self.first_sensor_ns is None:
            self.first_sensor_ns = stamp_ns
        if self.sensor_ns is not None and (self.sensor_ns - stamp_ns) / NS > self.cfg.stale_fused_s:
            self._behind += 1
            if self._behind >= self.cfg.resync_after > 0:
                out.append(self._rebase(stamp_ns))
        else:
            self._behind = 0
        if self.sensor_ns is None or stamp_ns > self.sensor_ns:
            self.sensor_ns = stamp_ns
        self._last_sensor_wall_s = wall_s
        if self._silent:
            self._silent = False
            out.append(Alert("info", "stale", "sensor data back", {"stream": "sensors"},
                             self.now_ns))
        for name, st in self._streams.items():
            if st.last_ns is not None and (st.last_ns - self.sensor_ns) / NS > st.limit_s:
                # stamped further ahead of sensor time than the stream's limit (a bad clock,
                # years ahead): seen now, not then; its age stayed negative, the rule blind
                st.last_ns = self.sensor_ns
            ref = st.last_ns if st.last_ns is not None else self.first_sensor_ns
            age_s = (self.sensor_ns - ref) / NS
            if not st.stale and age_s > st.limit_s:
                st.stale = True
                never = st.last_ns is None
                reason = (f"no {st.what} {'yet, ' if never else ''}for {age_s:.1f} s "
                          f"of sensor time (limit {st.limit_s:g} s)")
                out.append(Alert("warning", "stale", reason,
                                 {"stream": name, "age_s": round(age_s, 3),
                                  "limit_s": st.limit_s, "never_seen": never}, self.now_ns))
        return out

    def _rebase(self, stamp_ns: int) -> Alert:
        """Sensor time restarts at ``stamp_ns``; a stream last seen after it counts from it."""
        back_s = (self.sensor_ns - stamp_ns) / NS if self.sensor_ns is not None else 0.0
        self.sensor_ns = self.first_sensor_ns = stamp_ns
        self._behind = 0
        for st in self._streams.values():
            if st.last_ns is not None and st.last_ns > stamp_ns:
                st.last_ns = stamp_ns
        return Alert("info", "stale", f"sensor time went back {back_s:.1f} s for "
                     f"{self.cfg.resync_after} messages in a row: re-based on them",
                     {"stream": "sensors", "back_s": round(back_s, 3)}, stamp_ns)

    def _on_stream(self, name: str, stamp_ns: int) -> list[Alert]:
        st = self._streams[name]
        out: list[Alert] = []
        caught_up = self.sensor_ns is None or (self.sensor_ns - stamp_ns) / NS < st.limit_s / 2
        if st.stale and caught_up:  # hysteresis: a lagging stream doesn't flap stale/back
            st.stale = False
            out.append(Alert("info", "stale", f"{st.what} back", {"stream": name},
                             max(stamp_ns, self.now_ns)))
        if st.last_ns is None or stamp_ns > st.last_ns:
            st.last_ns = stamp_ns
        return out

    def on_fused(self, stamp_ns: int) -> list[Alert]:
        return self._on_stream("fused", stamp_ns)

    def on_plan(self, stamp_ns: int) -> list[Alert]:
        return self._on_stream("plan", stamp_ns)

    def tick(self, wall_s: float) -> list[Alert]:
        """Wall-clock rules: the silence watchdog and delayed rejection alerts."""
        out: list[Alert] = []
        quiet_s = wall_s - self._last_sensor_wall_s
        # a vessel starting up is quiet for a while: in lockstep the simulation waits for the
        # planner's kernels, a receiver for its first fix
        started = self.sensor_ns is not None
        limit_s = self.cfg.silence_s if started else self.cfg.startup_silence_s
        if not self._silent and quiet_s > limit_s:
            self._silent = True
            what = "for" if started else "since start"
            out.append(Alert("error", "stale",
                             f"no sensor data {what} {quiet_s:.1f} s of wall time",
                             {"stream": "sensors", "wall_s": round(quiet_s, 3),
                              "limit_s": limit_s}, self.now_ns))
        for service in sorted(self._rej):
            out += self._rejection_alert(service, wall_s)
        return out

    # --- risk and confidence ---------------------------------------------------------------

    def on_risk(self, stamp_ns: int, ra: int, extra: dict[str, Any] | None = None) -> list[Alert]:
        prev = 0 if self.ra is None else self.ra
        self.ra = ra
        if ra == prev:
            return []
        level = "error" if ra == 3 else ("warning" if ra > prev else "info")
        return [Alert(level, "risk_grade_change", f"risk grade {prev} -> {ra}",
                      {"ra_from": prev, "ra_to": ra, **(extra or {})}, stamp_ns)]

    def on_cr(self, stamp_ns: int, cr_pct: float, extra: dict[str, Any] | None = None
              ) -> list[Alert]:
        a = self.cfg.cr_tolerant_pct
        values = {"cr_pct": cr_pct, "a_pct": a, **(extra or {})}
        if not self.cr_low:
            if cr_pct >= a:
                return []
            self.cr_low = True
            self._cr_ok_since_ns = None
            self._cr_dips, self._cr_min = 0, cr_pct
        if cr_pct < a:
            self._cr_dips += 1
            self._cr_min = min(self._cr_min, cr_pct)
            if self._cr_dips == 1:
                return [Alert("warning", "low_cr", f"CR {cr_pct:.1f}% below A = {a:g}%", values,
                              stamp_ns)]
        if cr_pct < a + self.cfg.cr_hysteresis_pct:
            self._cr_ok_since_ns = None
            return []
        # a stamp before the run's start: the clock went back (reset): the run starts again
        # there, else it cleared only once the new clock passed the old one
        if self._cr_ok_since_ns is None or stamp_ns < self._cr_ok_since_ns:
            self._cr_ok_since_ns = stamp_ns
        if stamp_ns - self._cr_ok_since_ns < self.cfg.cr_clear_s * NS:
            return []
        self.cr_low = False
        # the episode in one alert: how often CR was below A, and how low it went
        values.update(below_a_count=self._cr_dips, min_cr_pct=self._cr_min)
        return [Alert("info", "low_cr", f"CR {cr_pct:.1f}% back above A = {a:g}% for "
                      f"{self.cfg.cr_clear_s:g} s ({self._cr_dips} readings below it, lowest "
                      f"{self._cr_min:.1f}%)", values, stamp_ns)]

    # --- services --------------------------------------------------------------------------

    def on_liveliness(self, service: str, alive: bool) -> list[Alert]:
        if alive:
            self.alive.add(service)
            if service in self.lost:
                self.lost.discard(service)
                return [Alert("info", "service_back", f"service {service} is back",
                              {"service": service}, self.now_ns)]
            return []
        self.alive.discard(service)
        if service in self.lost:
            return []
        self.lost.add(service)
        if self._state.get(service) == "stopping":
            return [Alert("info", "service_lost", f"service {service} stopped (clean shutdown)",
                          {"service": service, "clean": True}, self.now_ns)]
        return [Alert("error", "service_lost", f"service {service} lost (liveliness token gone)",
                      {"service": service, "clean": False}, self.now_ns)]

    def on_health(self, service: str, rejected: dict[str, int], wall_s: float,
                  state: str = "running") -> list[Alert]:
        """A health message: its life-cycle state and ``rejected`` counters (per reason, since
        the service started)."""
        self._state[service] = state
        r = self._rej.get(service)
        if r is None or sum(rejected.values()) < sum(r.last.values()):
            # first sight or the service restarted: a new baseline, nothing has risen yet
            self._rej[service] = _Rejections(dict(rejected), dict(rejected))
            return []
        r.last = dict(rejected)
        return self._rejection_alert(service, wall_s)

    def _rejection_alert(self, service: str, wall_s: float) -> list[Alert]:
        r = self._rej[service]
        new = sum(r.last.values()) - sum(r.alerted.values())
        if new <= 0:
            return []
        if (r.last_alert_wall_s is not None
                and wall_s - r.last_alert_wall_s < self.cfg.rejection_alert_interval_s):
            return []
        by_reason = {k: v - r.alerted.get(k, 0) for k, v in r.last.items()
                     if v - r.alerted.get(k, 0) > 0}
        r.alerted = dict(r.last)
        r.last_alert_wall_s = wall_s
        return [Alert("warning", "rejections",
                      f"service {service} rejected {new} more input(s)",
                      {"service": service, "new": new, "total": sum(r.last.values()),
                       "by_reason": by_reason}, self.now_ns)]
