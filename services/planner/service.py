"""Planner service: risk-assessed constrained FM* on a chart; publishes usv/plan/path and answers
plan queries on it.

Reads ``usv/nav/fused`` (the vessel's cell) and ``usv/nav/cr`` (confidence rate). Publishes
``usv/plan/path`` (plan_path), ``usv/plan/risk`` (risk_assessment) with every plan, and
``usv/plan/map`` (constrained_map) when alpha changes, and ``usv/plan/progress`` after each
fused message's decision (and its replan). Plans: an initial one at the first fused
position, then every ``replan_interval_s`` of simulation time (message stamps) and at once when
the risk grade changes, decided per fused message in publication order (fused and CR come
through one subscriber), so the replans of a run do not depend on how messages were batched.
A vessel whose start no plan can leave (on land beyond ``start_snap_cells``, off the map) is
refused once per situation (cause and grade in force), not at every fix; health is "degraded"
with ``details.refusing`` while it lasts (``Refusal``).
A CR older than ``cr_max_age_s`` (sensor time, against the fused stamp) counts as 0 %. Stamps
behind their stream or more than ``max_lead_s`` ahead are refused, and a clock reset re-bases
the time (``timebase.py``). Replans
run on a helper thread that the loop waits for, and SIGTERM sets the marcher's abort flag, so the
service exits within 2 s even mid-replan. The queryable on ``usv/plan/path``: no payload →
the latest path (or plan_error no_plan), answered at once on Zenoh's thread; a plan_request
payload → a new path or a plan_error reply. Plan requests are queued to a worker thread with its
own marching workspace (made at the first plan request), so they never block the replan loop; a
full queue, or a request that waited longer than ``query_deadline_s``, gets plan_error busy.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from schemas.registry import CR, FUSED, MAP, PATH, PLAN_ERROR, PLAN_REQUEST, PROGRESS, RISK
from services.planner import constrained_map, messages, planning, risk
from services.planner.planning import Aborted, PlanError, Planner
from services.planner.settings import PlannerSettings
from services.planner.timebase import TimeBase, Verdict
from usv import chart as chart_mod
from usv.bus import Bus, Inbox
from usv.codec import MessageError, decode, encode
from usv.runtime import ServiceRuntime
from usv.session import Stopped, ZenohSettings, call_until_stopped

NAME = "planner"
log = logging.getLogger(__name__)


@dataclass
class Vessel:
    """The latest inputs, shared by the loop and the query worker (under ``State.lock``)."""

    stamp_ns: int = -1
    cell: tuple[float, float] | None = None
    cr_pct: float | None = None
    cr_stamp_ns: int = -1
    first_stamp_ns: int = -1  # the first fused stamp: initial_cr_pct's age is measured from it


@dataclass
class Refusal:
    """The planner refusing to plan from the vessel's start (on land beyond start_snap_cells, or
    off the map): one stay there, however many fixes it lasts. Refused once per situation — the
    cause (``code``) and the grade in force (``ra``) — not at every fix (docs/planner.md)."""

    code: str  # start_on_land | off_map: what its last counted rejection said
    ra: int  # the grade in force its last risk message carried
    message: str
    since_ns: int  # the stay's first refused fix (kept across changes of code or grade)
    risk_ns: int  # the stamp of its last risk message: repeated every replan_interval_s
    fixes: int = 1  # fused messages refused in this stay
    counted: int = 1  # rejections counted in this stay: its first fix and each change

    def details(self, now_ns: int) -> dict[str, Any]:
        return {"code": self.code, "message": self.message, "ra": self.ra,
                "since_s": self.since_ns / 1e9, "for_s": max(0, now_ns - self.since_ns) / 1e9,
                "fixes": self.fixes, "counted": self.counted}


@dataclass(frozen=True)
class Replan:
    """A replan decided at one fused message."""

    stamp_ns: int
    start: tuple[float, float]  # the vessel's cell, snapped off a quay (vessel_start)
    risk: risk.Risk
    reason: str


class State:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.vessel = Vessel()
        self.latest_path: dict | None = None
        self.risk: risk.Risk | None = None
        self.plan_id = 0
        self.plans = 0
        self.queries = 0
        self.query_errors: dict[str, int] = {}
        self.last_compute_ms = 0.0
        self.cr_stale = 0  # fused messages assessed with a stale CR (cr_max_age_s)
        self.cr_is_stale = False
        self.rebases = 0  # time base restarts (services/planner/timebase.py)
        self.refusal: Refusal | None = None  # refusing to plan from where the vessel is

    def next_id(self) -> int:
        with self.lock:
            self.plan_id += 1
            return self.plan_id


class PlannerService:
    def __init__(self, s: PlannerSettings, bus: Bus) -> None:
        self.s = s
        self.bus = bus
        self.chart = chart_mod.load(s.chart)
        self.goal = messages.default_goal(self.chart, s.goal_cell, s.goal_lat_deg, s.goal_lon_deg)
        if not 0.0 <= s.heuristic_lambda <= 1.0:
            raise ValueError("heuristic_lambda must be in [0, 1]")
        self.params = risk.RiskParams(s.a_pct, s.to_obs, s.to_cr, s.alpha_small, s.alpha_large)
        if s.alpha_small > s.alpha_large:  # allowed (a study may want it), but say so
            log.warning("planner: alpha_small %.2f > alpha_large %.2f: grade III keeps a smaller "
                        "margin than grade II (Table II means the opposite)", s.alpha_small,
                        s.alpha_large)
        self.abort = np.zeros(1, dtype=np.uint8)  # set on shutdown: every planner's march ends
        self.planner = self._new_planner()
        self.planner.cell_of(self.goal, "goal")  # a goal on land is a configuration error
        self.state = State()
        self.inbox = Inbox(10_000, "planner: inbox")
        # (arrival on the monotonic clock, query): a request that waited too long is not marched
        self.queries: queue.Queue[tuple[float, zenoh.Query]] = queue.Queue(max(1, s.query_queue))
        self._closing = False  # the query worker has stopped: plan requests get "unavailable"
        self.clock: Callable[[], float] = time.monotonic
        self._map_alpha: float | None = None
        self._pooled = constrained_map.pool_min(self.planner.distance, s.map_max_side)
        self._last_plan_ns: int | None = None
        self.hold = risk.GradeHold(s.grade_clear_s)  # the grade in force; under state.lock
        self.timebase = TimeBase({CR.name: round(s.cr_reorder_s * 1e9)},
                                 round(s.max_lead_s * 1e9), s.resync_after)
        # replies go on the concrete key: a query on a wildcard (usv/**) must not be answered
        # on that wildcard
        self._path_key = bus.key(PATH)
        self._pub_path = bus.publisher(PATH)
        self._pub_risk = bus.publisher(RISK)
        self._pub_map = bus.publisher(MAP)
        self._pub_progress = bus.publisher(PROGRESS)

    def _new_planner(self) -> Planner:
        return Planner(self.chart, self.s.normalisation, self.s.ref_distance_m,
                       self.s.simplify_tol_cells, self.s.descent_step_cells, self.abort)

    # -- inputs (Zenoh threads) -------------------------------------------------------------
    def start(self) -> None:
        self.bus.subscribe_group((FUSED, CR), self.inbox.put)  # one subscriber: keeps order
        self.bus.declare_queryable(PATH, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload
        if payload is None or len(payload.to_bytes()) == 0:
            # the latest path is a lookup: answered here, never behind queued plan requests
            try:
                self._answer_latest(query)
            except Exception as exc:  # a bug answers "internal", never kills Zenoh's thread
                log.exception("query failed")
                self._reply_error(query, PlanError("internal", repr(exc)))
            finally:
                query.drop()
            return
        if self._closing:
            self._reply_unavailable(query)
            return
        try:
            self.queries.put_nowait((self.clock(), query))
        except queue.Full:
            self._reply_error(query, PlanError("busy", "planner busy: query queue full"))
            query.drop()
            return
        if self._closing:  # the worker stopped while this was queued: nobody else will answer
            self._drain_queries()

    # -- the replan loop (main thread) -------------------------------------------------------
    def handle(self, topic: Any, msg: dict) -> bool:
        """Apply one input in order; True for an accepted fused message (a replan decision
        point)."""
        stamp = int(msg["stamp_ns"])
        verdict = self.timebase.judge(topic.name, stamp)
        if verdict in (Verdict.BEHIND, Verdict.FUTURE):
            self.bus.stats.reject(f"{topic.schema}: {verdict.value}",
                                  f"stamp {stamp / 1e9:.3f} s against the newest accepted "
                                  f"{(self.timebase.now or 0) / 1e9:.3f} s")
            return False
        if verdict is Verdict.REBASED:
            self._rebase(topic, stamp)
        v = self.state.vessel
        with self.state.lock:
            if topic is FUSED:
                x, y = msg["cell_xy"]
                v.stamp_ns, v.cell = stamp, (float(x), float(y))
                if v.first_stamp_ns < 0:
                    v.first_stamp_ns = v.stamp_ns
            else:  # the last CR in the stream is in force, a late fix's slightly older one too
                v.cr_pct, v.cr_stamp_ns = float(msg["cr_pct"]), stamp
        return topic is FUSED

    def _rebase(self, topic: Any, stamp: int) -> None:
        """The time base restarts at ``stamp``: what was timed on the old one (the replan
        interval, the grade hold, the CR's and first fix's ages) starts from it."""
        with self.state.lock:
            self.state.rebases += 1
            n = self.state.rebases
            v = self.state.vessel
            v.stamp_ns, v.cr_stamp_ns, v.first_stamp_ns = (
                min(t, stamp) for t in (v.stamp_ns, v.cr_stamp_ns, v.first_stamp_ns))
            self.hold = risk.GradeHold(self.s.grade_clear_s)
            refusal, self.state.refusal = self.state.refusal, None  # its stamps are the old base
        self._last_plan_ns = None  # the next fused message plans at once ("initial")
        if refusal is not None:  # a start still not to be left is refused anew (counted)
            log.info("planner: refusal (%s, %d fixes) ends with the time base", refusal.code,
                     refusal.fixes)
        jump_s = self.timebase.jump_ns / 1e9
        log.warning("planner: time base restarted at %.3f s on %s, %.3f s back: %d messages in "
                    "a row behind (%d so far)", stamp / 1e9, topic.schema, -jump_s,
                    self.s.resync_after, n)

    def cr_at(self, stamp_ns: int) -> tuple[float, bool]:
        """(CR in force at sensor time ``stamp_ns``, stale?). The last CR, or initial_cr_pct
        before the first; either older than cr_max_age_s counts as 0 % (no confidence)."""
        with self.state.lock:
            v = self.state.vessel
            cr, since = (v.cr_pct, v.cr_stamp_ns) if v.cr_pct is not None else (
                self.s.initial_cr_pct, v.first_stamp_ns)
        max_age = self.s.cr_max_age_s
        if max_age > 0 and since >= 0 and stamp_ns - since > max_age * 1e9:
            return 0.0, True
        return cr, False

    def vessel_start(self, planner: Planner, cell: tuple[float, float]) -> tuple[float, float]:
        """Where a plan from the vessel starts: its cell, or the nearest water cell within
        start_snap_cells of a fix on land (a quay)."""
        return planner.nearest_free(cell, self.s.start_snap_cells)

    def assess(self, cell: tuple[float, float], cr_pct: float,
               goal: tuple[float, float] | None = None) -> risk.Risk:
        """Risk at ``cell`` (min_dObs from the distance map, METHOD §3); the near/far d_safe by
        the distance to ``goal`` (a query's own), else the mission goal."""
        gx, gy = self.goal if goal is None else goal
        d_goal = math.hypot(cell[0] - gx, cell[1] - gy)
        d_safe, near = risk.d_safe_in_force(d_goal, self.s.d_safe_far_cells,
                                            self.s.d_safe_near_cells,
                                            self.s.near_goal_radius_cells)
        return risk.assess(cr_pct, self.chart.distance_at(*cell), d_safe, self.params, near)

    def decide(self) -> Replan | None:
        """At a fused message: the replan due, if any — first position, interval of sim time,
        or risk grade change. Cheap (a distance-map lookup); the plan itself is ``replan``."""
        with self.state.lock:
            stamp, cell = self.state.vessel.stamp_ns, self.state.vessel.cell
        if cell is None:
            return None
        cr, stale = self.cr_at(stamp)
        if stale != self.state.cr_is_stale:
            log.warning("planner: CR %s at %.3f s", "stale (older than cr_max_age_s): "
                        "assessed as 0 %" if stale else "fresh again", stamp / 1e9)
        with self.state.lock:
            self.state.cr_is_stale = stale
            self.state.cr_stale += stale
        # the risk where the plan starts: a fix on a quay is assessed at its snapped cell, as
        # a query from the vessel is
        start = self.vessel_start(self.planner, cell)
        raw = self.assess(start, cr)
        with self.state.lock:  # a query peeks at the hold from the worker thread
            r = self.hold.in_force(raw, stamp)
        prev = self.state.risk
        reason: str | None = None
        if self._last_plan_ns is None:
            reason = "initial"
        elif prev is not None and r.ra != prev.ra:
            reason = "grade_change"
        elif stamp - self._last_plan_ns >= self.s.replan_interval_s * 1e9:
            reason = "interval"
        refusal = self.state.refusal  # written only by this thread (details() reads it)
        if reason is None and refusal is None:
            return None
        try:  # a start no plan can leave (on land beyond the snap, off the map) is no plan: the
            # next fix decides again (a failed replan taken as made held off the grade change,
            # and the plan of the grade, until the interval, the old path's α in force). While
            # refusing, every fix is compared with the refusal, a replan due or not (_refuse)
            self.planner.cell_of(start, "start")
        except PlanError as exc:
            self._refuse(exc, r, stamp)
            return None
        if refusal is not None:
            self._end_refusal(refusal, start, stamp)
            if reason is None:  # no replan due (the last plan's grade is in force again): the
                # refusal's risk message said another grade, so say this one (the monitor's)
                if r.ra != refusal.ra:
                    self._pub_risk.put(messages.risk_msg(r, stamp))
                return None
        self._last_plan_ns = stamp
        self.state.risk = r
        return Replan(stamp, start, r, reason)

    def _refuse(self, exc: PlanError, r: risk.Risk, stamp: int) -> None:
        """A fix whose start no plan can leave. The first of a stay, and the first after its
        cause (off_map / start_on_land) or the grade in force changed, is the refusal: a risk
        message (as a replan's: the monitor's grade and alert), a counted rejection (logged).
        The same situation at the next fixes is counted only in ``Refusal.fixes``; its risk
        message is repeated every replan_interval_s (message stamps), as replans would be, so
        the recorded assessment stays as current as while planning."""
        with self.state.lock:
            ref = self.state.refusal
            same = ref is not None and (ref.code, ref.ra) == (exc.code, r.ra)
            if ref is not None and same:
                ref.fixes += 1
                repeat = stamp - ref.risk_ns >= self.s.replan_interval_s * 1e9
                if repeat:
                    ref.risk_ns = stamp
            else:
                repeat = True
                self.state.refusal = Refusal(
                    exc.code, r.ra, exc.message, stamp if ref is None else ref.since_ns, stamp,
                    1 if ref is None else ref.fixes + 1, 1 if ref is None else ref.counted + 1)
        if repeat:
            self._pub_risk.put(messages.risk_msg(r, stamp))
        if not same:
            self.bus.stats.reject(f"replan: {exc.code}", f"{exc.message} (fix at "
                                  f"{stamp / 1e9:.3f} s, RA {r.ra}): not counted again while "
                                  "this lasts")

    def _end_refusal(self, ref: Refusal, start: tuple[float, float], stamp: int) -> None:
        with self.state.lock:
            self.state.refusal = None
        log.info("planner: start (%.1f, %.1f) can be left again at %.3f s: %d fixes refused "
                 "over %.3f s (%s, %d counted)", *start, stamp / 1e9, ref.fixes,
                 (stamp - ref.since_ns) / 1e9, ref.code, ref.counted)

    def refusing(self) -> bool:
        with self.state.lock:
            return self.state.refusal is not None

    def replan(self, job: Replan) -> None:
        stamp, start, r, reason = job.stamp_ns, job.start, job.risk, job.reason
        self._pub_risk.put(messages.risk_msg(r, stamp))
        try:
            plan = self.planner.plan(start, self.goal, r.alpha, self.s.heuristic_lambda)
            msg = messages.path_msg(plan, r, self.chart.geo, free=self.planner.free,
                                    stamp_ns=stamp, plan_id=self.state.next_id(),
                                    map_id=self.chart.map_id, reason=reason)
        except PlanError as exc:
            self.bus.stats.reject(f"replan: {exc.code}", exc.message)
            return
        except Aborted:
            log.info("planner: replan at %.3f s abandoned: shutting down", stamp / 1e9)
            return
        self._pub_path.put(msg)
        with self.state.lock:
            self.state.latest_path = msg
            self.state.plans += 1
            self.state.last_compute_ms = plan.compute_ms
        if self._map_alpha != r.alpha:
            self._map_alpha = r.alpha
            self._pub_map.put(messages.map_msg(self.chart, self.planner.distance, r.alpha,
                                               self.planner.d_ref, stamp, self.s.map_max_side,
                                               self._pooled))

    def progress(self) -> None:
        """After a fused message's decision and its replan, if any: usv/plan/progress (what a
        lockstep simulation waits for)."""
        with self.state.lock:
            stamp, latest = self.state.vessel.stamp_ns, self.state.latest_path
        self._pub_progress.put(messages.progress_msg(
            stamp, None if latest is None else latest["plan_id"]))

    # -- the query worker (its own thread and workspace) --------------------------------------
    def serve_queries(self, stop: threading.Event) -> None:
        planner: list[Planner] = []  # its workspace is made at the first plan request
        while not stop.is_set():
            try:
                arrived, query = self.queries.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                waited = self.clock() - arrived
                deadline = self.s.query_deadline_s
                if 0 < deadline < waited:  # its caller has most likely given up: do not march
                    self._reply_error(query, PlanError(
                        "busy", f"planner busy: request waited {waited:.1f} s in the queue, "
                        f"longer than query_deadline_s {deadline:g} s; not planned"))
                    continue
                self._answer(planner, query)
            except Aborted:
                self._reply_error(query, PlanError("unavailable",
                                                   "planner shutting down: ask again"))
            except Exception as exc:  # a bug answers "internal", never kills the worker
                log.exception("query failed")
                self._reply_error(query, PlanError("internal", repr(exc)))
            finally:
                query.drop()
        # what is still queued would get no reply at all (the shore tool: "nobody answered"),
        # and a request arriving from now on would wait in the queue for nobody
        self._closing = True
        self._drain_queries()

    def _reply_unavailable(self, query: zenoh.Query) -> None:
        try:
            self._reply_error(query, PlanError("unavailable", "planner shutting down: ask again"))
        finally:
            query.drop()

    def _drain_queries(self) -> None:
        while True:
            try:
                _arrived, query = self.queries.get_nowait()
            except queue.Empty:
                return
            self._reply_unavailable(query)

    def _answer_latest(self, query: zenoh.Query) -> None:
        with self.state.lock:
            self.state.queries += 1
            latest = self.state.latest_path
        if latest is None:
            self._reply_error(query, PlanError("no_plan", "no path planned yet"))
        else:
            query.reply(self._path_key, encode(PATH.schema, latest))

    def _answer(self, planner: list[Planner], query: zenoh.Query) -> None:
        """A plan request (a query with a payload), on the worker thread."""
        with self.state.lock:
            self.state.queries += 1
        payload = query.payload
        try:
            req = decode(PLAN_REQUEST.schema, payload.to_bytes())
        except MessageError as exc:
            self._reply_error(query, PlanError("malformed_request", exc.reason))
            return
        if not planner:
            planner.append(self._new_planner())
        try:
            msg = self._plan_request(planner[0], req)
        except PlanError as exc:
            self._reply_error(query, exc)
            return
        query.reply(self._path_key, encode(PATH.schema, msg))

    def _plan_request(self, planner: Planner, req: dict) -> dict:
        geo = self.chart.geo
        with self.state.lock:
            cell, stamp = self.state.vessel.cell, max(self.state.vessel.stamp_ns, 0)
        if "start" in req:
            start = messages.position_cell(geo, req["start"], "start")
        elif cell is None:
            raise PlanError("no_position", "no start given and no fused position yet")
        else:  # the vessel's fix, snapped off a quay as replans do; an explicit start is not
            start = self.vessel_start(planner, cell)
        goal = messages.position_cell(geo, req["goal"], "goal")
        planner.cell_of(start, "start")  # off_map / start_on_land before the risk lookup
        r = self.assess(start, self.cr_at(stamp)[0], goal)
        if "start" not in req:  # from the vessel: the grade in force for it, as a replan's
            with self.state.lock:
                r = self.hold.peek(r, stamp)
        alpha = float(req.get("alpha", r.alpha))
        lam = float(req.get("lambda", self.s.heuristic_lambda))
        plan = planner.plan(start, goal, alpha, lam)
        return messages.path_msg(plan, r, geo, free=planner.free, stamp_ns=stamp,
                                 plan_id=self.state.next_id(), map_id=self.chart.map_id,
                                 reason="query")

    def _reply_error(self, query: zenoh.Query, err: PlanError) -> None:
        with self.state.lock:
            self.state.query_errors[err.code] = self.state.query_errors.get(err.code, 0) + 1
            stamp = max(self.state.vessel.stamp_ns, 0)
        try:
            query.reply_err(encode(PLAN_ERROR.schema, messages.error_msg(err, stamp)))
        except Exception:  # the querier may be gone
            log.exception("error reply not sent")

    def details(self) -> dict[str, Any]:
        with self.state.lock:
            r, refusal = self.state.risk, self.state.refusal
            return {"map_id": self.chart.map_id, "plans": self.state.plans,
                    "queries": self.state.queries, "query_errors": dict(self.state.query_errors),
                    "last_compute_ms": self.state.last_compute_ms,
                    "cr_stale": self.state.cr_stale, "cr_is_stale": self.state.cr_is_stale,
                    "time_rebases": self.state.rebases, "inbox_dropped": self.inbox.dropped,
                    "ra": None if r is None else r.ra, "alpha": None if r is None else r.alpha,
                    "refusing": None if refusal is None else refusal.details(
                        self.state.vessel.stamp_ns)}


def run_until_stopped(fn: Callable[[Replan], None], job: Replan, stop: threading.Event,
                      abort: np.ndarray, poll_s: float = 0.05) -> bool:
    """Run ``fn(job)`` on a daemon thread and wait for it, or for ``stop``: a 4000² replan
    takes seconds, and the compiled marcher cannot see the stop event. True if it finished
    (its exception is re-raised here); False if stopped first: then ``abort[0] = 1`` ends the
    march within milliseconds (a daemon thread still inside compiled code holds up the
    interpreter's exit until it returns) and the thread is joined for at most 1 s."""
    done = threading.Event()
    err: list[BaseException] = []

    def run() -> None:
        try:
            fn(job)
        except BaseException as exc:
            err.append(exc)
        finally:
            done.set()

    thread = threading.Thread(target=run, name="planner-replan", daemon=True)
    thread.start()
    while not done.wait(poll_s):
        if stop.is_set():
            abort[0] = 1
            thread.join(timeout=1.0)
            return False
    if err:
        raise err[0]
    return True


def _prepare(settings: PlannerSettings, bus: Bus) -> PlannerService:
    """Compile the kernels and load the chart (seconds on a cold numba cache or a 4000² chart).
    Run by ``main`` off the main thread (``call_until_stopped``), so SIGTERM during start-up
    still exits at once: the process then ends without the interpreter's exit, which waited
    for, or aborted in, this thread still inside OpenCV, SciPy or numba (SIGABRT, "terminate
    called without an active exception"; or past 2 s)."""
    t0 = time.monotonic()
    planning.warm_up()  # JIT (or numba's disk cache) before the first plan
    svc = PlannerService(settings, bus)
    log.info("planner: kernels and chart ready in %.1f s", time.monotonic() - t0)
    return svc


def main(settings: PlannerSettings, zs: ZenohSettings) -> int:
    with ServiceRuntime(NAME, zs) as rt:
        try:
            svc = call_until_stopped(lambda: _prepare(settings, rt.bus), rt.stop,
                                     "planner-prepare")
        except Stopped:  # exit_process then ends the process without waiting for the thread
            return 0
        except Exception as exc:
            log.error("planner: cannot start: %s", exc)
            return 1
        rt.details = svc.details
        worker = threading.Thread(target=svc.serve_queries, args=(rt.stop,),
                                  name="planner-queries", daemon=True)
        worker.start()
        svc.start()
        rt.ready()
        log.info("planner: chart %s (%s), goal cell (%.1f, %.1f), d_ref %.1f cells",
                 svc.chart.name, svc.chart.map_id, *svc.goal, svc.planner.d_ref)
        while not rt.stop.is_set():
            item = svc.inbox.get(timeout=0.1)
            if item is None:
                continue
            decides = svc.handle(*item)
            # refusing to plan from where the vessel is: the health says so while it lasts (a
            # re-base on any message ends a refusal, so after every message, not only fused)
            rt.state = "degraded" if svc.refusing() else "running"
            if not decides:
                continue
            rt.sim_time_ns = max(svc.state.vessel.stamp_ns, 0)
            try:  # one decision per fused message, in order: reproducible whatever the batching
                job = svc.decide()
                if job is not None and not run_until_stopped(svc.replan, job, rt.stop,
                                                            svc.abort):
                    break  # SIGTERM during a long replan: its march was aborted
            except Exception:  # a bug in one replan must not stop the service
                log.exception("replan failed")
                rt.bus.stats.reject("replan: internal", "see traceback")
            rt.state = "degraded" if svc.refusing() else "running"
            svc.progress()
        svc.abort[0] = 1  # a plan request being marched ends too
        worker.join(timeout=1.0)
    return 0
