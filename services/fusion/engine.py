"""Fusion engine: sensor messages in (as decoded dicts), usv/nav/fused and usv/nav/cr messages out.

Holds the time base and every bad-input rule (docs/fusion.md) around the Kalman filter
(filter.py) and the confidence rate (confidence.py). Pure: no Zenoh, no wall clock — only the
messages' stamp_ns — so a run is reproducible and the service, tests and benchmarks share it.
Reads messages of schemas gps_fix, imu_sample, compass_heading; produces nav_fused and
confidence_rate.
"""

from __future__ import annotations

import math
import statistics
from bisect import bisect_right
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from schemas.registry import COMPASS, CR, FUSED, GPS, IMU, Topic
from services.fusion import confidence, offset, scatter
from services.fusion.filter import FixResult, PositionFilter, mahalanobis2
from services.fusion.settings import FusionSettings
from usv.geo import FarFromChart, GeoReference, wrap360

Output = tuple[Topic, dict]
RejectFn = Callable[[str, str], None]
NS = 1_000_000_000
# Intervals between fixes needed before their median counts as the receiver's period: one
# outlier among three (an outage right after the first fix) leaves the median alone.
PERIOD_MIN_INTERVALS = 3


class _TrackLeft(NamedTuple):
    """A step of the fixes kept for cr_release_on_return (a gate reset's, or one the gate let
    in): the track it left is the current one minus its and the later entries' shifts."""

    shift: np.ndarray  # a reset's fix minus prediction (0 for a step the gate let in)
    cov: np.ndarray  # its innovation covariance Σp + Σm
    step: np.ndarray  # the fixes' step (cr_release_by_step; a shift across a gap)
    step_cov: np.ndarray  # its covariance
    stamp: int
    holds: bool  # it started a hold: a return to the track it left ends that
    hold_until_before: int | None  # the hold in force before it, restored when it is undone
    returnable: bool  # a step of the fixes, not a shift across a gap (dead reckoning's drift)


_ZERO2, _ZERO22 = np.zeros(2), np.zeros((2, 2))


class _Step(NamedTuple):
    """How a fix moved from the one before it, beyond what the vessel's velocity explains."""

    m2: float  # squared Mahalanobis distance of d under c
    d: np.ndarray  # z - z_before - v dt, east/north m
    c: np.ndarray  # R + R_before + dt² P_v


def _plus(a: _Step | None, b: _Step) -> _Step:
    if a is None:
        return b
    d, c = a.d + b.d, a.c + b.c
    return _Step(mahalanobis2(d, c, 0.0), d, c)


@dataclass
class _State:
    """Everything that changes per message, so a checkpoint can restore it exactly."""

    t_kf: int | None = None  # time of the filter's state, ns
    t_last: int | None = None  # newest stamp processed, ns
    heading_deg: float | None = None  # last compass heading, true
    heading_ns: int | None = None
    compass_active: bool = False  # a heading within compass_timeout_s (for "compass: silent")
    imu_ns: int | None = None  # last usable IMU sample
    u: tuple[float, float] | None = None  # its east/north acceleration (held to the next sample)
    imu_active: bool = False
    fix_ns: int | None = None  # last fused fix
    fix_std: float = 0.0  # its R's 1-sigma per axis (the estimate's spread: its floor)
    fix_seen_ns: int | None = None  # last fix of any verdict (duplicates)
    same_pos: tuple[float, float] | None = None  # lat/lon of the last fix (a frozen receiver)
    same_ns: int = 0  # stamp of the last fix with that position
    same_moved_en: tuple[float, float] = (0.0, 0.0)  # how far its velocity says it moved since
    outage_ref: np.ndarray | None = None  # covariance scaling the outage boundaries
    cr_last: float = 100.0  # CR of the last fix, as published (window, hold, caps)
    cr_last_method: float = 100.0  # its METHOD §2 CR alone
    cr_recent: tuple[float, ...] = ()  # the per-fix CRs inside cr_window_s
    cr_recent_ns: tuple[int, ...] = ()  # their stamps
    scatter_run: tuple[scatter.ChainFix, ...] = ()  # the fixes' unbroken run (cr_scatter_*)
    scatter_lags: tuple[scatter.Lag, ...] = ()  # its lags inside the scatter window in force
    # the scatter window in force, ns: cr_scatter_window_s, or more for a slow receiver
    # (scatter.window_ns)
    scatter_window_ns: int = 0
    level: offset.Level | None = None  # the fixes' level of their current run (cr_offset_*)
    hold_until_ns: int | None = None  # CR capped at the worst band until then (gate reset)
    tracks_left: tuple[_TrackLeft, ...] = ()  # gate resets in cr_return_window_s, oldest first
    gated_run: int = 0  # consecutive gated fixes
    gated_since_ns: int | None = None  # stamp of the first of them
    run_gap: bool = False  # the first of them came after a gap: no step measurable
    run_largest: _Step | None = None  # the largest of their steps from the fix before each
    run_steps: _Step | None = None  # the sum of those beyond gate_sigma (None: no step)
    run_track_s: float = 0.0  # how long the fixes had agreed with the track when it began
    track_since_ns: int = 0  # the current track's first fix (start, reset, or after a gap)
    prev_fix: tuple[int, np.ndarray, np.ndarray, np.ndarray | None] | None = None  # (stamp, z,
    # R, the fix's own velocity) of the last fix
    reinit: bool = False  # restart the filter at the next fix
    reset_unconfirmed: bool = False  # a gate reset with no fix accepted by the gate since
    next_fused_ns: int = 0
    next_outage_ns: int = 0
    # the outage threshold in force, ns: outage_after_s, or more for a slow receiver (a float,
    # as outage_after_s * NS is, so a 1 Hz run compares exactly as with the fixed setting)
    outage_after_ns: float = 0.0
    fix_any_ns: int | None = None  # stamp of the last fix of any verdict (the fix period)
    fix_periods: tuple[int, ...] = ()  # the last intervals between fixes taken as periods, ns
    fix_period_ns: float | None = None  # their median once there are enough: the fix period
    fixes_used: int = 0
    fixes_rejected: int = 0
    predicts: int = 0

    def clone(self) -> _State:
        """A shallow copy (its arrays are replaced, never mutated); faster than copy.copy."""
        new = _State.__new__(_State)
        new.__dict__.update(self.__dict__)
        return new


class _Entry(NamedTuple):
    """A processed message."""

    stamp: int
    topic: Topic
    msg: dict


# Messages per checkpoint: a replay re-runs at most this many more than the late message needs,
# where a checkpoint before every message cost a fifth of the service's time per message.
CHECKPOINT_EVERY = 8


class _Segment(NamedTuple):
    """Messages processed in a row, and the checkpoint taken just before the first of them."""

    state: _State
    kf: tuple
    events: dict[str, int]
    entries: list[_Entry]


class FusionEngine:
    def __init__(self, settings: FusionSettings, geo: GeoReference,
                 on_reject: RejectFn | None = None) -> None:
        self.s = settings
        self.geo = geo
        self.kf = PositionFilter()
        self._outage_base_ns = settings.outage_after_s * NS
        self._period_keep = settings.outage_period_intervals
        self._period_min = min(PERIOD_MIN_INTERVALS, self._period_keep)
        self._scatter_base_ns = int(settings.cr_scatter_window_s * NS)
        self.st = self._fresh_state()
        self.rejected: Counter[str] = Counter()
        # non-rejection happenings: of the filter's processing (resets, restarts...), checkpointed
        # so a replay recounts them as in time order; of arrivals (replays, time resets), not
        self._events: Counter[str] = Counter()
        self._arrival_events: Counter[str] = Counter()
        self._on_reject = on_reject
        self._quiet = False  # replaying: rejections were counted the first time
        self._once_quiet = False  # a late message's run: its once-only rejections wait (_replay)
        self._history: deque[_Segment] = deque()  # in stamp order
        self._late_run = 0
        # per topic: (newest accepted stamp, arrival number of its last accepted message), for
        # the future rule; about arrivals, so outside the replay checkpoints
        self._accepted: dict[str, tuple[int, int]] = {}
        self._arrivals = 0
        self._last_accept: tuple[str, int] = ("", 0)  # (topic, its newest stamp) of the latest
        # topic -> (arrival, its stamp, the others' newest) at its last refusal as ahead
        self._refused: dict[str, tuple[int, int, int]] = {}
        # fixes rejected by the time base (late, future): decided on arrival, never replayed, so
        # kept outside the checkpoints (a replay restoring one must not lose them); added at output
        self._fixes_refused_on_arrival = 0
        self._max_lead_ns = int(settings.max_lead_s * NS)
        self._bands = confidence.Bands(settings.cr_good_min_pct, settings.cr_normal_min_pct,
                                       settings.cr_worst_pct)
        self._window_ns = int(settings.reorder_window_s * NS)
        self._reinit_gap_ns = settings.reinit_gap_s * NS
        self._imu_timeout_ns = settings.imu_timeout_s * NS  # per IMU sample: once here
        self._fused_period_ns = int(NS / settings.fused_rate_hz)
        self._q_density = settings.q_density()
        self._handlers = {GPS.name: self._gps, IMU.name: self._imu, COMPASS.name: self._compass}
        # once-only rejections: the in-order event that marks each, and what counts it
        self._once = {"gap_reinit": self._reject_gap, "compass_silent": self._reject_compass_silent,
                      "imu_stopped": self._reject_imu_stopped}
        # the fixes' steps feed only these rules, and need the gate (no gate: no reset)
        self._offset_used = settings.cr_offset_pct > 0 and settings.cr_tolerance_m > 0
        self._steps_used = settings.gate_sigma > 0 and bool(
            settings.cr_release_by_step or settings.cr_hold_needs_step
            or settings.cr_step_hold_to_return)

    # ---------------------------------------------------------------- time base
    def handle(self, topic: Topic, msg: dict) -> list[Output]:
        """Process one decoded message; returns what to publish, in order."""
        t = int(msg["stamp_ns"])
        self._arrivals += 1
        lead = self._lead_ns(topic, t)
        if lead is None:
            self._refused.pop(topic.name, None)
        else:  # neither moves t_last nor resets _late_run
            if topic is GPS:
                self._fixes_refused_on_arrival += 1
            self._reject(f"{topic.name}: future", f"stamp {lead / NS:.3f} s ahead of the other "
                         f"sensors' newest, beyond max_lead_s {self.s.max_lead_s}")
            return []
        last = self.st.t_last
        if last is None or t >= last:
            self._late_run = 0
            self._note_accepted(topic, t)
            return self._process(topic, msg, t)
        if t < last - self._window_ns:
            self._late_run += 1
            if self._late_run >= self.s.resync_after:  # the clock went back for good
                self._arrival_events["time_reset"] += 1
                self._reject("time: reset", f"{self._late_run} messages older than processed "
                             "time in a row; restarting on the new time base")
                self._restart()
                self._note_accepted(topic, t)
                return self._process(topic, msg, t)
            if topic is GPS:
                self._fixes_refused_on_arrival += 1
            self._reject(f"{topic.name}: late", f"stamp {(last - t) / NS:.3f} s before the "
                         f"newest processed, beyond the {self.s.reorder_window_s} s window")
            return []
        self._late_run = 0
        self._note_accepted(topic, t)
        return self._replay(topic, msg, t)

    def _lead_ns(self, topic: Topic, t: int) -> int | None:
        """How far ``t`` is ahead of the other topics, if beyond max_lead_s, else None. Only
        topics accepted since this one's last accepted message are evidence (they are alive and
        on the time base): silent ones say nothing, and a topic whose clock lags is rejected as
        late and so never counts against the others. While a topic is refused, only topics
        accepted since its last refusal are evidence; when none has been for max_lead_s of its
        own stamps, the others are taken for gone and it is accepted (after a pause of every
        sensor, the first to speak again would otherwise be refused for ever)."""
        if self._max_lead_ns <= 0 or topic.name not in self._handlers:
            return None
        name = topic.name
        last_name, last_stamp = self._last_accept
        # the latest accepted message of all is evidence by itself: if it is this topic's own,
        # no other topic was accepted since; if it is within max_lead_s, neither is the newest
        if last_name == name or t - last_stamp <= self._max_lead_ns:
            return None
        mine = self._accepted.get(name)
        since = mine[1] if mine is not None else 0
        refused = self._refused.get(name)
        if refused is not None:
            since = max(since, refused[0])
        newest = None
        for other, (stamp, seq) in self._accepted.items():  # a loop: this runs per message
            if seq > since and other != name and (newest is None or stamp > newest):
                newest = stamp
        if newest is not None:
            if t - newest <= self._max_lead_ns:
                return None
            self._refused[name] = (self._arrivals, t, newest)
            return t - newest
        if refused is not None and t - refused[1] < self._max_lead_ns:
            return t - refused[2]  # no word from the others since: wait before calling them gone
        return None

    def _note_accepted(self, topic: Topic, t: int) -> None:
        if topic.name in self._handlers:
            prev = self._accepted.get(topic.name)
            newest = t if prev is None else max(prev[0], t)
            self._accepted[topic.name] = (newest, self._arrivals)
            self._last_accept = (topic.name, newest)

    def _process(self, topic: Topic, msg: dict, t: int) -> list[Output]:
        handler = self._handlers.get(topic.name)
        if handler is None:
            self._reject(f"{topic.name}: unexpected", "fusion does not read this topic")
            return []
        if self._window_ns > 0:
            self._remember(topic, msg, t)
        st = self.st
        if st.t_last is not None and t - st.t_last > self._reinit_gap_ns and (
                st.fix_ns is not None):
            self._event("gap_reinit")
            self._reject_gap(t - st.t_last)
            st.reinit = True
        st.t_last = t if st.t_last is None else max(st.t_last, t)
        return handler(msg, t)

    def _remember(self, topic: Topic, msg: dict, t: int) -> None:
        """Keep the message for replays; a segment whose every message is older than the window
        goes (a late message inside it sorts after them all, so the next checkpoint serves)."""
        h = self._history
        if not h or len(h[-1].entries) >= CHECKPOINT_EVERY:
            h.append(_Segment(self.st.clone(), self.kf.snapshot(), dict(self._events), []))
        h[-1].entries.append(_Entry(t, topic, msg))
        while len(h) > 1 and h[0].entries[-1].stamp < t - self._window_ns:
            h.popleft()

    def _replay(self, topic: Topic, msg: dict, t: int) -> list[Output]:
        """A late message inside the window: rewind to the last checkpoint before it, re-run the
        messages from there up to its stamp, fuse it, replay what came after (their rejections
        not counted again: they were decided on arrival; events are recounted from the
        checkpoint's). Published: the late fix's CR, then the resulting current state."""
        h = self._history
        if not h:  # cannot happen: t < t_last; be safe
            return self._process(topic, msg, t)
        k = max(bisect_right([seg.entries[0].stamp for seg in h], t) - 1, 0)
        segments = list(h)[k:]
        for _ in segments:
            h.pop()
        later = [e for seg in segments for e in seg.entries]
        # once-only rejections (a sensor gone silent, a gap) were counted on arrival; the late
        # message's run from the older checkpoint may meet them again, or find one arrival
        # order missed: counted are only those the replay's in-order events add
        before = {k: self._events[k] for k in self._once}
        self.st = segments[0].state.clone()
        self.kf.restore(segments[0].kf)
        self._events = Counter(segments[0].events)
        self._arrival_events["replays"] += 1
        n_before = bisect_right([e.stamp for e in later], t)  # same stamp: it came after them
        self._rerun(later[:n_before])
        # a late fix's own CR is published (it still has its say on the CR; its stamp is the
        # fix's); its fused state is stale by now, and what the replay recomputes was published
        # once already
        self._once_quiet = True
        try:
            out = [o for o in self._process(topic, msg, t) if o[0] is CR and topic is GPS]
        finally:
            self._once_quiet = False
        self._rerun(later[n_before:])
        for event, reject in self._once.items():
            for _ in range(self._events[event] - before[event]):
                reject()
        return out + ([self._fused()] if self.kf.initialized else [])

    def _rerun(self, entries: list[_Entry]) -> None:
        self._quiet = True
        try:
            for e in entries:
                self._process(e.topic, e.msg, e.stamp)
        finally:
            self._quiet = False

    def _restart(self) -> None:
        self.kf = PositionFilter()
        self.st = self._fresh_state()  # the period is learnt afresh
        self._history.clear()
        self._late_run = 0
        self._accepted.clear()  # stamps of the old time base
        self._last_accept = ("", 0)
        self._refused.clear()
        self._fixes_refused_on_arrival = 0  # the counts restart with the state

    def _fresh_state(self) -> _State:
        """A state with no fix period known: the thresholds from the settings alone."""
        return _State(outage_after_ns=self._outage_base_ns,
                      scatter_window_ns=self._scatter_base_ns)

    def _reject(self, what: str, reason: str, once: bool = False) -> None:
        """Count a rejection (``once``: of a sensor or time base changing state, counted once per
        change)."""
        if self._quiet or (once and self._once_quiet):
            return
        self.rejected[what] += 1
        if self._on_reject is not None:
            self._on_reject(what, reason)

    def _reject_gap(self, gap_ns: int | None = None) -> None:
        took = "" if gap_ns is None else f"{gap_ns / NS:.1f} s "
        self._reject("time: gap", f"{took}without any message (more than reinit_gap_s "
                     f"{self.s.reinit_gap_s} s); filter restarts at the next fix", once=True)

    def _reject_compass_silent(self) -> None:
        self._reject("compass: silent", f"no heading for {self.s.compass_timeout_s} s; the "
                     "fused course stands in when fast enough, else none", once=True)

    def _reject_imu_stopped(self) -> None:
        self._reject("imu: stopped", f"no sample for {self.s.imu_timeout_s} s; "
                     "constant-velocity model", once=True)

    def _event(self, what: str) -> None:
        self._events[what] += 1  # checkpointed: a re-run recounts it, so counts are in-order's

    # ---------------------------------------------------------------- prediction
    def _predict_to(self, t: int, u: tuple[float, float] | None) -> None:
        st = self.st
        if st.t_kf is None or t <= st.t_kf:
            return
        sigma_a = self.s.accel_noise_mps2 if u is not None else self.s.cv_accel_noise_mps2
        self.kf.predict(t - st.t_kf, u, sigma_a, self._q_density)
        st.t_kf = t
        st.predicts += 1

    def _state_finite(self) -> bool:
        """x and P finite? Checked where the state is used (published, or a fix fused), not at
        every predict (the hot path). If not, an overflow: the filter restarts at the next fix,
        since every later step from this state would overflow too."""
        if self.kf.finite():
            return True
        self._reject("filter: non-finite state", "x or P overflowed in a predict; the filter "
                     "restarts at the next fix")
        self.st.reinit = True
        return False

    def _imu_fresh(self, t: int) -> bool:
        st = self.st
        return st.imu_ns is not None and t - st.imu_ns <= self._imu_timeout_ns

    def _heading_source(self, t: int) -> tuple[str, float | None]:
        """("compass", its heading) if fresh, else ("course", the fused velocity's course) if
        fast enough, else ("none", None)."""
        st = self.st
        if st.heading_ns is not None and t - st.heading_ns <= self.s.compass_timeout_s * NS:
            return "compass", st.heading_deg
        if self.kf.initialized:
            ve, vn = float(self.kf.x[2, 0]), float(self.kf.x[3, 0])
            if math.hypot(ve, vn) >= self.s.min_course_speed_mps:
                return "course", wrap360(math.degrees(math.atan2(ve, vn)))
        return "none", None

    def _heading(self, t: int) -> float | None:
        return self._heading_source(t)[1]

    def _note_compass_silent(self, t: int) -> None:
        """Count a compass that times out once (like imu: stopped), whatever stands in."""
        st = self.st
        if st.compass_active and st.heading_ns is not None and (
                t - st.heading_ns > self.s.compass_timeout_s * NS):
            st.compass_active = False
            self._event("compass_silent")
            self._reject_compass_silent()

    def _imu(self, msg: dict, t: int) -> list[Output]:
        st = self.st
        self._note_compass_silent(t)
        ax, ay = float(msg["accel_mps2"][0]), float(msg["accel_mps2"][1])
        if math.hypot(ax, ay) > self.s.max_accel_mps2:
            self._reject("imu: impossible", f"horizontal specific force {math.hypot(ax, ay):.1f}"
                         f" m/s² above {self.s.max_accel_mps2}")
            return []
        if not self.kf.initialized or st.reinit:
            return self._waiting_cr(t)  # nothing to predict from until the (next) first fix
        if t - st.t_kf > self._imu_timeout_ns:  # t_kf: the last predict (this sample's start)
            # the first sample after a silence (of every sensor: nothing predicted meanwhile)
            # does not say what the vessel did during it: constant velocity up to it; its
            # acceleration counts from here
            self._note_imu_stopped()
            self._predict_to(t, None)
        heading = self._heading(t)
        if heading is None:
            self._reject("imu: no heading", "compass silent and too slow for a course; "
                         "predicting with constant velocity")
            self._predict_to(t, None)
            st.u = None
        else:
            # body FRD -> east/north with the heading ψ (clockwise from north); roll/pitch ignored
            sp, cp = math.sin(math.radians(heading)), math.cos(math.radians(heading))
            u = (ax * sp + ay * cp, ax * cp - ay * sp)
            # eq. METHOD §1 predict: this sample's acceleration over the interval it ends
            self._predict_to(t, u)
            st.u = u
        if not st.imu_active:
            st.imu_active = True
            self._event("imu_started")
        st.imu_ns = t
        return [] if st.reinit else self._after_predict(t)

    def _compass(self, msg: dict, t: int) -> list[Output]:
        st = self.st
        h = float(msg["heading_deg"])
        if msg["reference"] == "magnetic":
            var = msg.get("variation_deg")
            h += self.s.magnetic_variation_deg if var is None else float(var)
        st.heading_deg, st.heading_ns = wrap360(h), t
        st.compass_active = True
        if not self.kf.initialized or st.reinit:
            return self._waiting_cr(t)
        if self._imu_fresh(t):
            return []  # IMU samples drive the prediction
        self._note_imu_stopped()
        self._predict_to(t, None)  # no IMU: constant velocity, at the compass's rate
        return [] if st.reinit else self._after_predict(t)

    def _note_imu_stopped(self) -> None:
        if self.st.imu_active:
            self.st.imu_active = False
            self._event("imu_stopped")
            self._reject_imu_stopped()

    def _next_slot(self, t: int) -> int:
        """Next usv/nav/fused slot on a fixed grid of sensor time, so inputs at a rate slightly
        above fused_rate_hz still give fused_rate_hz (not half of it)."""
        p = self._fused_period_ns
        return (t // p + 1) * p

    def _after_predict(self, t: int) -> list[Output]:
        st = self.st
        out: list[Output] = []
        fused_due = t >= st.next_fused_ns
        outage_due = (st.fix_ns is not None and st.outage_ref is not None
                      and t - st.fix_ns >= st.outage_after_ns
                      and t >= st.next_outage_ns)
        if (fused_due or outage_due) and not self._state_finite():
            return out
        if fused_due:
            out.append(self._fused())
            st.next_fused_ns = self._next_slot(t)
        if outage_due:
            out.append(self._outage_cr(t))
            st.next_outage_ns = t + int(self.s.outage_cr_period_s * NS)
        return out

    # ---------------------------------------------------------------- GPS
    def _frozen(self, msg: dict, t: int, v: np.ndarray | None) -> bool:
        """True when the fix repeats the last fix's position bit for bit although its own
        velocity (speed and course: Doppler, which a stuck position output does not stop) says
        the vessel moved frozen_after_m since that position first came. Only the fixes' own
        velocity counts, each at least frozen_min_speed_mps: the filter's would feed on the
        refusals (nothing corrects it then), and a moored boat's Doppler noise is not motion.
        A fix without one (or slower, or a glitch above max_speed_mps) starts the sum afresh."""
        st = self.st
        pos = (float(msg["lat_deg"]), float(msg["lon_deg"]))
        if pos != st.same_pos or v is None or math.hypot(*v) < self.s.frozen_min_speed_mps:
            st.same_pos, st.same_ns, st.same_moved_en = pos, t, (0.0, 0.0)
            return False
        dt = (t - st.same_ns) / NS
        st.same_moved_en = (st.same_moved_en[0] + float(v[0]) * dt,
                            st.same_moved_en[1] + float(v[1]) * dt)
        st.same_ns = t
        return self.s.frozen_after_m > 0 and math.hypot(*st.same_moved_en) >= \
            self.s.frozen_after_m

    def _fix_std(self, msg: dict) -> float | None:
        acc = msg.get("accuracy_m")
        if not self.s.use_fix_accuracy or acc is None:
            return self.s.gps_std_m
        acc = float(acc)
        if acc > self.s.max_accuracy_m:
            return None
        return max(acc, self.s.min_accuracy_m)

    def _predict_to_fix(self, t: int) -> None:
        fresh = self._imu_fresh(t)
        if not fresh:
            self._note_imu_stopped()
        self._predict_to(t, self.st.u if fresh else None)  # the last IMU acceleration held

    def _after_refused_fix(self, t: int) -> list[Output]:
        """A fix refused before the update still brings the filter to its stamp: on a boat whose
        only sensor is the GPS nothing else would, and no outage CR would say the fixes are
        not fused (the outage rule runs after a predict)."""
        if not self.kf.initialized or self.st.reinit:
            return self._waiting_cr(t)
        self._predict_to_fix(t)
        return self._after_predict(t)

    def _note_fix_period(self, t: int) -> None:
        """The interval since the last fix (any verdict: the receiver's cadence, not the
        filter's) into the period estimate, and the outage threshold from it: outage_after_s,
        or outage_period_factor x the median of the last outage_period_intervals intervals if
        more; and the scatter window from that median (scatter.window_ns). Once a period is
        known, an interval beyond factor x that period (a fix lost: two periods or more; an
        outage) is not a period and is left out, even when outage_after_s
        keeps the threshold above it: a real outage must not teach a long period, nor a run of
        lost fixes a longer one step by step (1 Hz losing fixes: intervals of 2, 3, 4... s would
        each raise the threshold enough to let the next, longer, one in). Before, any interval
        up to reinit_gap_s counts, so a receiver slower than outage_after_s is learnt from its
        start."""
        st = self.st
        last, st.fix_any_ns = st.fix_any_ns, t
        if last is None or not self.s.outage_period_factor > 0:
            return
        gap = t - last
        periods = st.fix_periods
        limit = (self._reinit_gap_ns if st.fix_period_ns is None
                 else self.s.outage_period_factor * st.fix_period_ns)
        if not 0 < gap <= limit:  # 0: a duplicate
            return
        periods = (*periods, gap)[-self._period_keep:]
        st.fix_periods = periods
        if len(periods) >= self._period_min:
            st.fix_period_ns = period = statistics.median(periods)
            st.outage_after_ns = max(self._outage_base_ns, self.s.outage_period_factor * period)
            st.scatter_window_ns = scatter.window_ns(self._scatter_base_ns, period)

    def _gps(self, msg: dict, t: int) -> list[Output]:
        st = self.st
        self._note_compass_silent(t)
        self._note_fix_period(t)
        if msg["fix_quality"] == 6:
            st.fixes_rejected += 1
            self._reject("gps: dead reckoning", "fix_quality 6 is the receiver's own estimate")
            return self._after_refused_fix(t)
        if st.fix_seen_ns is not None and t == st.fix_seen_ns:
            st.fixes_rejected += 1
            self._reject("gps: duplicate", "a second fix with the same stamp")
            return self._after_refused_fix(t)
        v_fix = self._velocity_of(msg)  # speed and course (Doppler); None: none usable
        if self._frozen(msg, t, v_fix):
            st.fix_seen_ns = t
            st.fixes_rejected += 1
            self._reject("gps: frozen", f"the position of {math.hypot(*st.same_moved_en):.0f} m "
                         "of motion ago, repeated exactly")
            return self._after_refused_fix(t)
        std = self._fix_std(msg)
        if std is None:
            st.fixes_rejected += 1
            self._reject("gps: accuracy", f"accuracy {msg['accuracy_m']} m above "
                         f"{self.s.max_accuracy_m} m")
            return self._after_refused_fix(t)
        try:
            z = np.array(self.geo.latlon_to_en(float(msg["lat_deg"]), float(msg["lon_deg"])))
        except FarFromChart as exc:  # enu_wgs84: its east/north would alias (usv.geo)
            st.fixes_rejected += 1
            self._reject("gps: far from chart", str(exc))
            return self._after_refused_fix(t)
        st.fix_seen_ns = t
        r = np.eye(2) * (std * std)
        if self.s.cr_scatter_pct > 0:
            self._scatter_add(v_fix, t, z, std * std)
        if self._offset_used and v_fix is not None and math.hypot(
                float(v_fix[0]), float(v_fix[1])) >= self.s.cr_offset_min_speed_mps:
            st.level = offset.extend(st.level, t, float(z[0]), float(z[1]), std * std,
                                     (float(v_fix[0]), float(v_fix[1])), st.outage_after_ns,
                                     self.s.cr_offset_window_s, self.s.gate_sigma)
        if not self.kf.initialized or st.reinit:
            self._start(msg, t, z, r, v_fix)
            return [self._fused()]
        self._predict_to_fix(t)
        if not self._state_finite():  # the predicts up to this fix overflowed: restart on it
            self._start(msg, t, z, r, v_fix)
            return [self._fused()]
        step = self._step(t, z, r, v_fix) if self._steps_used else None
        st.prev_fix = (t, z, r, v_fix)
        res = self.kf.fix(z, r, self.s.gate_sigma)
        if not res.finite:
            st.fixes_rejected += 1
            self._reject("gps: non-finite update", "x or P would overflow; fix skipped")
            return []
        mode = "update"
        if res.accepted:
            if self.s.cr_release_by_step and self._steps_used:  # steps without a reset
                self._step_let_in(t, step)
            st.gated_run = 0
            st.reset_unconfirmed = False
            if st.fix_ns is not None and t - st.fix_ns > st.outage_after_ns:
                st.track_since_ns = t  # after a gap the track is confirmed afresh
            st.fixes_used += 1
        else:
            if st.gated_run == 0:
                st.gated_since_ns = t
                st.run_gap, st.run_largest, st.run_steps = step is None, None, None
                st.run_track_s = (t - st.track_since_ns) / NS
            if step is not None:
                if st.run_largest is None or step.m2 > st.run_largest.m2:
                    st.run_largest = step
                if step.m2 > self.s.gate_sigma ** 2:
                    st.run_steps = _plus(st.run_steps, step)
            st.gated_run += 1
            st.track_since_ns = t  # a refused fix disputes the track: confirmed afresh after
            if st.gated_run >= self.s.gate_reset_after:  # ArduPilot-style reset to GPS
                self._event("gate_resets")
                self._hold_at_reset(t, z - res.mu_p, res.cov_p + res.cov_m)
                st.track_since_ns = t
                vel = None  # kept; restarted when it is what is wrong:
                if st.reset_unconfirmed:  # the position alone did not help
                    vel = self._fix_velocity(msg)
                elif self.s.reset_velocity_after_outage and self._refused_after_outage():
                    vel = v_fix  # dead reckoning drifted it off (None: kept)
                if vel is not None:
                    self._event("velocity_resets")
                self.kf.reset_position(z, r, vel, self.s.init_vel_std_mps)
                st.reset_unconfirmed = True
                st.gated_run = 0
                st.fixes_used += 1
                res = FixResult(res.mu_p, res.cov_p, res.mu_m, res.cov_m, z.copy(), r.copy(),
                                res.mahalanobis, True)
            else:
                st.fixes_rejected += 1
                mode = "rejected"
                self._reject("gps: gated", f"innovation {res.mahalanobis:.1f} sigma above the "
                             f"{self.s.gate_sigma} sigma gate")
        if res.accepted:
            st.fix_ns = t
            st.fix_std = std
            st.outage_ref = r if self.s.outage_reference == "measurement" else res.cov_f
            st.next_outage_ns = t + int(st.outage_after_ns)
        cr_fix, comps = confidence.confidence(res.mu_p, res.mu_m, res.mu_f, res.cov_p,
                                              res.cov_m, self.s.cr_weights, self.s.cr_k,
                                              self._bands)
        cr, caps = self._capped(t, self._window(t, cr_fix), self._offset(t))
        st.cr_last = cr  # a rejected fix lowers the CR the outage rule starts from, too
        st.cr_last_method = cr_fix
        out = [self._fused()]
        st.next_fused_ns = self._next_slot(t)
        msg_cr = self._cr_msg(t, cr, mode, [c.as_msg() for c in comps], cr_fix, caps)
        # what eq. (7) was computed from, so a reader can check each ΔS(i) and its scale
        msg_cr.update({"predicted_m": res.mu_p.tolist(), "measured_m": res.mu_m.tolist(),
                       "fused_m": res.mu_f.tolist(), "sigma_p_m": confidence.sigma(res.cov_p),
                       "sigma_m_m": confidence.sigma(res.cov_m),
                       "mahalanobis": res.mahalanobis})
        out.append((CR, msg_cr))
        return out

    def _window(self, t: int, cr_fix: float) -> float:
        """The mean of the fixes' METHOD §2 CRs over cr_window_s (docs/fusion.md)."""
        st = self.st
        if not self.s.cr_window_s > 0:
            return cr_fix
        lo = t - int(self.s.cr_window_s * NS)
        # stamps ascend: cut the expired ones off the front (one tuple per fix, no generator)
        cut = bisect_right(st.cr_recent_ns, lo)
        st.cr_recent_ns = (*st.cr_recent_ns[cut:], t)
        st.cr_recent = (*st.cr_recent[cut:], cr_fix)
        return sum(st.cr_recent) / len(st.cr_recent)

    def _capped(self, t: int, cr: float, offset_m: float | None = None
                ) -> tuple[float, dict]:
        """``cr`` under our caps at t (docs/fusion.md: the gate-reset hold, the fixes' scatter,
        the estimate's spread, its offset from the fixes' level: None between fixes), and the
        message fields that show each (None: not in force)."""
        ratio, scatter_cap = self._scatter_cap(t)
        spread = self._spread()
        tol = self.s.cr_tolerance_m
        accuracy_cap = confidence.within(spread, tol, self.s.cr_worst_pct) if tol > 0 else None
        offset_cap = offset.cap(offset_m, tol, self.s.cr_offset_pct, self.s.cr_worst_pct)
        hold_cap = self._cap(t)
        for c in (hold_cap, scatter_cap, accuracy_cap, offset_cap):
            cr = cr if c is None else min(cr, c)
        return cr, {"cap_pct": hold_cap, "scatter_ratio": ratio, "scatter_cap_pct": scatter_cap,
                    "sigma_est_m": spread, "accuracy_cap_pct": accuracy_cap,
                    "offset_m": offset_m, "offset_cap_pct": offset_cap}

    def _offset(self, t: int) -> float | None:
        """The estimate's offset from the fixes' level at this fix (offset.py); None: off, or
        this fix not in the level (no usable velocity)."""
        level = self.st.level
        if not self._offset_used or level is None or level.t_ns != t:
            return None
        x = self.kf.x
        return offset.offset(level, float(x[0, 0]), float(x[1, 0]))

    def _spread(self) -> float:
        """σ(P_pos), not below cr_spread_floor of the last fused fix's 1-sigma: the filter takes
        the fixes' errors as independent, so its σ shrinks with the fix rate where the true
        error, correlated over seconds, does not."""
        return max(confidence.sigma(self.kf.P[:2, :2]), self.s.cr_spread_floor * self.st.fix_std)

    def _scatter_add(self, v: np.ndarray | None, t: int, z: np.ndarray, var: float) -> None:
        """This fix into the fixes' run and its lag into the window (the fixes' scatter); a fix
        without a usable velocity (none, no course, above max_speed_mps) is left out."""
        st = self.st
        if v is None:
            return
        run = scatter.extend(st.scatter_run, t, float(z[0]), float(z[1]), var,
                             (float(v[0]), float(v[1])), int(st.outage_after_ns))
        st.scatter_run, lag = scatter.lag(run, int(self.s.cr_scatter_lag_s * NS),
                                          self.s.cr_scatter_speed_std_mps)
        if lag is not None:
            st.scatter_lags += (lag,)

    def _scatter_cap(self, t: int) -> tuple[float | None, float | None]:
        """(the scatter ratio over the window before t, the CR's cap from it); None: off or too
        few lags."""
        if not self.s.cr_scatter_pct > 0:
            return None, None
        st = self.st
        lo = t - st.scatter_window_ns
        if st.scatter_lags and st.scatter_lags[0].t_ns <= lo:
            st.scatter_lags = tuple(g for g in st.scatter_lags if g.t_ns > lo)
        r = scatter.ratio(st.scatter_lags)
        return r, scatter.cap(r, self.s.cr_scatter_free, self.s.cr_scatter_pct,
                             self.s.cr_worst_pct)

    def _step(self, t: int, z: np.ndarray, r: np.ndarray, v_fix: np.ndarray | None
              ) -> _Step | None:
        """This fix's step from the fix before it (any verdict), with the filter predicted to
        t; None after a gap longer than the outage threshold (drift, not a step, is then
        expected).
        Fix to fix, so an error both share (bias, slow multipath) and the filter's own position
        error cancel: a jump of the GPS shows as one large step, a filter drifting off does not.
        The vessel's motion is the two fixes' own velocity (Doppler: a jump does not move it,
        and it does not share the filter's errors), else the filter's."""
        prev = self.st.prev_fix
        if prev is None or t - prev[0] > self.st.outage_after_ns:
            return None
        dt = (t - prev[0]) / NS
        x, p = self.kf.x, self.kf.P
        v_prev = prev[3]
        v = x[2:4, 0] if v_fix is None or v_prev is None else 0.5 * (v_fix + v_prev)
        d = z - prev[1] - dt * v
        c = r + prev[2] + dt * dt * p[2:4, 2:4]
        return _Step(mahalanobis2(d, c, 0.0), d, c)

    def _run_stepped(self) -> bool:
        """Did a fix of the current run of gated fixes step beyond gate_sigma?"""
        return self.st.run_steps is not None

    def _reset_record(self, shift: np.ndarray, cov: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, bool]:
        """A reset's step for the return test, and whether it can be returned to: its run's
        steps beyond gate_sigma summed (a jump in two steps is one jump), else its largest (a
        return smaller than the gate); the shift when no step was measurable (after a gap)."""
        st = self.st
        step = None if st.run_gap else (st.run_steps or st.run_largest)
        if step is None:  # across a gap: dead reckoning's drift as well, never returned to
            return shift, cov, False
        return step.d, step.c, True

    def _reset_holds(self) -> bool:
        """Does this gate reset start the CR hold? Not when off; with cr_hold_after_outage false,
        not when the refused fixes began after an outage (the first came more than the outage
        threshold after the last fused fix): the GPS correcting dead-reckoning drift, which
        the outage CR already reported, rather than a jump inside a continuous stream."""
        if not self.s.cr_reset_hold_s > 0:
            return False
        st = self.st
        after_outage = self._refused_after_outage()
        if self.s.cr_hold_needs_step and not after_outage and st.run_steps is None:
            return False  # the fixes crept away: the filter drifted, and the reset mended it
        return self.s.cr_hold_after_outage or not after_outage

    def _hold_at_reset(self, t: int, shift: np.ndarray, cov: np.ndarray) -> None:
        """The CR hold at a gate reset (our rules, docs/fusion.md): a reset back onto the track
        an earlier reset or step left (cr_release_on_return) ends the holds since, restoring
        the one in force before them, and starts none; otherwise it holds unless _reset_holds
        says not, until the return for a step off a confirmed track (cr_step_hold_to_return)."""
        st = self.st
        step, step_cov, returnable = (self._reset_record(shift, cov)
                                      if self.s.cr_release_by_step else (_ZERO2, _ZERO22, False))
        if self._returned(t, shift, cov, step, step_cov):
            return
        before = st.hold_until_ns if self._cap(t) is not None else None
        holds = self._reset_holds()  # a reset is evidence of inconsistency
        if holds:
            hold_s = self.s.cr_reset_hold_s
            if (self.s.cr_step_hold_to_return and self.s.cr_release_on_return
                    and self._run_stepped() and st.run_track_s >= self.s.cr_reset_hold_s):
                # a step off a track fixes had confirmed for a hold's length: until it steps back
                hold_s = max(hold_s, self.s.cr_return_window_s)
            until = t + int(hold_s * NS)
            st.hold_until_ns = until if before is None else max(until, before)
        if self.s.cr_release_on_return:
            st.tracks_left = st.tracks_left + (
                _TrackLeft(shift, cov, step, step_cov, t, holds, before, returnable),)

    def _step_let_in(self, t: int, step: _Step | None) -> None:
        """A fix the gate accepts, after a run of refused ones too short for a reset or none:
        their steps beyond gate_sigma and its own, summed (a fix out and back cancels), if
        beyond gate_sigma too, are a step of the fixes: a return, or kept for a later one."""
        st = self.st
        g2 = self.s.gate_sigma ** 2
        cand = st.run_steps if st.gated_run > 0 else None
        if step is not None and step.m2 > g2:
            cand = _plus(cand, step)
        if cand is None or not cand.m2 > g2 or not self.s.cr_release_on_return:
            return
        if not self._returned(t, None, None, cand.d, cand.c):
            st.tracks_left = st.tracks_left + (
                _TrackLeft(_ZERO2, _ZERO22, cand.d, cand.c, t, False, None, True),)

    def _returned(self, t: int, shift: np.ndarray | None, cov: np.ndarray | None,
                  step: np.ndarray, step_cov: np.ndarray) -> bool:
        """Drop the entries older than cr_return_window_s; if this reset (``shift``, None for
        a step the gate let in) or step returns to the track an entry left, drop it and the
        later ones and end the holds they started (event cr_hold_releases if one was on)."""
        st = self.st
        lo = t - int(self.s.cr_return_window_s * NS)
        left = tuple(e for e in st.tracks_left if e.stamp >= lo)  # () with the rule off
        st.tracks_left = left
        back = self._track_returned_to(left, shift, cov, step, step_cov)
        if back is None:
            return False
        held = [e for e in left[back:] if e.holds]
        if held:
            self._event("cr_hold_releases")
            st.hold_until_ns = held[0].hold_until_before
        st.tracks_left = left[:back]
        return True

    def _track_returned_to(self, left: tuple[_TrackLeft, ...], shift: np.ndarray | None,
                           cov: np.ndarray | None, step: np.ndarray, step_cov: np.ndarray
                           ) -> int | None:
        """Index of the latest entry of ``left`` whose track this returns to. By the resets'
        shifts: a hold-starting reset whose and every later reset's shifts this reset's
        cancels within gate_sigma (Mahalanobis distance against the summed covariances). Or
        (cr_release_by_step) by the fixes' steps: a returnable entry (a step, not a shift
        across a gap) whose and every later one's steps this step cancels within gate_sigma,
        where that sum alone is beyond gate_sigma of its own covariance (a return can be told
        from staying put)."""
        g2 = self.s.gate_sigma ** 2
        by_step = self.s.cr_release_by_step
        d_s, c_s = (_ZERO2, _ZERO22) if shift is None else (shift, cov)
        d_t, c_t, rest, c_rest = step, step_cov, _ZERO2, _ZERO22
        for i in range(len(left) - 1, -1, -1):
            e = left[i]
            d_s, c_s = d_s + e.shift, c_s + e.cov
            d_t, c_t = d_t + e.step, c_t + e.step_cov
            rest, c_rest = rest + e.step, c_rest + e.step_cov
            if shift is not None and e.holds and mahalanobis2(d_s, c_s, math.inf) <= g2:
                return i
            if by_step and e.returnable and mahalanobis2(d_t, c_t, math.inf) <= g2 and (
                    mahalanobis2(rest, c_rest, 0.0) > g2):
                return i
        return None

    def _refused_after_outage(self) -> bool:
        """Did the run of gated fixes begin after an outage (its first fix more than the outage
        threshold after the last fused one)?"""
        st = self.st
        if st.fix_ns is None or st.gated_since_ns is None:
            return False
        return st.gated_since_ns - st.fix_ns > st.outage_after_ns

    def _cap(self, t: int) -> float | None:
        hold = self.st.hold_until_ns
        return self.s.cr_worst_pct if hold is not None and t < hold else None

    def _velocity_of(self, msg: dict) -> np.ndarray | None:
        """East/north velocity from the fix's speed and course; None without them or when the
        speed is above max_speed_mps (a receiver's glitch)."""
        spd, course = msg.get("speed_mps"), msg.get("course_deg")
        if spd is None or course is None or float(spd) > self.s.max_speed_mps:
            return None
        c = math.radians(float(course))
        return np.array([float(spd) * math.sin(c), float(spd) * math.cos(c)])

    def _fix_velocity(self, msg: dict) -> np.ndarray:
        """The fix's velocity, else zero (a speed above max_speed_mps counted: a receiver's
        glitch must not start the filter)."""
        v = self._velocity_of(msg)
        if v is not None:
            return v
        spd = msg.get("speed_mps")
        if spd is not None and float(spd) > self.s.max_speed_mps:
            self._reject("gps: speed", f"speed {float(spd):.1f} m/s above "
                         f"{self.s.max_speed_mps}; velocity starts at 0")
        return np.zeros(2)

    def _start(self, msg: dict, t: int, z: np.ndarray, r: np.ndarray,
               v_fix: np.ndarray | None) -> None:
        st = self.st
        self.kf.init(z, r, self._fix_velocity(msg), self.s.init_vel_std_mps)
        if st.reinit:
            self._event("reinits")
        st.reinit = False
        st.reset_unconfirmed = False
        held = [e.stamp for e in st.tracks_left if e.holds]
        if held and st.hold_until_ns is not None:  # nothing can release it now: timed only
            st.hold_until_ns = min(st.hold_until_ns, held[-1] + int(self.s.cr_reset_hold_s * NS))
        st.tracks_left = ()  # shifts of the old filter's track, which this one may not share
        st.prev_fix = (t, z, r, v_fix)
        st.track_since_ns = t
        st.t_kf = st.fix_ns = t
        st.fix_std = math.sqrt(float(r[0, 0]))
        st.outage_ref = r
        st.gated_run = 0
        st.fixes_used += 1
        st.next_fused_ns = self._next_slot(t)
        st.next_outage_ns = t + int(st.outage_after_ns)

    # ---------------------------------------------------------------- outputs
    def _outage_cr(self, t: int) -> Output:
        st = self.st
        assert st.outage_ref is not None
        cr, comp = confidence.outage(self.kf.P[:2, :2], st.outage_ref, st.cr_last,
                                     self.s.outage_k, self._bands)
        # cr_method_pct: the same rule on the last fix's CR before the window and the hold
        cr_method = min(st.cr_last_method, comp.cr_pct)
        cr, caps = self._capped(t, cr)
        return CR, self._cr_msg(t, cr, "outage", [comp.as_msg()], cr_method, caps)

    def _waiting_cr(self, t: int) -> list[Output]:
        """Waiting to restart at the next fix (after a gap, or a state that overflowed): there is
        no estimate to publish, and the last CR must not stand while the other sensors go on:
        the worst CR, in outage mode, every outage_cr_period_s of sensor time."""
        st = self.st
        if not (self.kf.initialized and st.reinit) or t < st.next_outage_ns:
            return []
        st.next_outage_ns = t + int(self.s.outage_cr_period_s * NS)
        worst = self.s.cr_worst_pct
        return [(CR, self._cr_msg(t, worst, "outage", [], worst, {}))]

    def _gps_age(self, t: int) -> float | None:
        fix = self.st.fix_ns
        return None if fix is None else max(0.0, (t - fix) / NS)

    def _cr_msg(self, t: int, cr: float, mode: str, comps: list[dict], cr_method: float,
                caps: dict) -> dict:
        return {"stamp_ns": t, "source": self.s.source, "cr_pct": cr, "mode": mode,
                "components": comps, "weights": list(self.s.cr_weights),
                "gps_age_s": self._gps_age(t), "cr_method_pct": cr_method, **caps}

    def _fused(self) -> Output:
        st = self.st
        t = st.t_kf or 0
        x = self.kf.x[:, 0]
        e, n, ve, vn = float(x[0]), float(x[1]), float(x[2]), float(x[3])
        lat, lon = self.geo.en_to_latlon(e, n)
        cx, cy = self.geo.en_to_cell(e, n)
        return FUSED, {
            "stamp_ns": t, "source": self.s.source, "east_m": e, "north_m": n,
            "lat_deg": lat, "lon_deg": lon, "cell_xy": [cx, cy], "vel_east_mps": ve,
            "vel_north_mps": vn, "speed_mps": math.hypot(ve, vn), "heading_deg": self._heading(t),
            "covariance": self.kf.P.ravel().tolist(), "fixes_used": st.fixes_used,
            "fixes_rejected": self.fixes_rejected, "predicts": st.predicts,
            "gps_age_s": self._gps_age(t)}

    # ---------------------------------------------------------------- status
    def count_refused_fix(self) -> None:
        """A fix the codec refused before the engine (malformed, NaN, latitude beyond ±90...):
        counted in fixes_rejected, like those refused on arrival here."""
        self._fixes_refused_on_arrival += 1

    @property
    def fixes_rejected(self) -> int:
        """Fixes rejected: by the filter's rules (checkpointed) and on arrival (not)."""
        return self.st.fixes_rejected + self._fixes_refused_on_arrival

    @property
    def events(self) -> Counter[str]:
        return self._arrival_events + self._events

    @property
    def time_ns(self) -> int:
        return self.st.t_last or 0

    def details(self) -> dict:
        st = self.st
        return {"initialized": self.kf.initialized, "mode": "imu" if st.imu_active else "cv",
                # the outage threshold in force, and the fix period it came from (None: none
                # known yet)
                "outage_after_s": st.outage_after_ns / NS,
                "fix_period_s": None if st.fix_period_ns is None else st.fix_period_ns / NS,
                # the fixes' scatter window in force (cr_scatter_window_s, or 3 fix periods)
                "scatter_window_s": st.scatter_window_ns / NS,
                "fixes_used": st.fixes_used, "fixes_rejected": self.fixes_rejected,
                "predicts": st.predicts, "cr_last": st.cr_last,
                "heading_source": self._heading_source(st.t_last or 0)[0],
                "rejected": dict(self.rejected), "events": dict(self.events)}
