"""The planner's queryable in process, with stand-in queries: which queries are answered at once,
which are planned, what comes back and on which key. (test_planner_service.py drives the same
code through a real process and real Zenoh gets.)"""

from __future__ import annotations

import logging
import threading

import msgpack
import zenoh

from schemas.registry import ALL_KEYS, CR, FUSED, PATH, PLAN_ERROR, example, family
from services.planner.planning import Aborted
from services.planner.service import PlannerService
from tests.conftest import fused_at, wait_until
from tests.planner.test_planner_service import cr, request
from usv.codec import decode


class FakeQuery:
    """What the planner uses of a zenoh.Query; records the replies."""

    def __init__(self, payload: bytes | None, key: str = PATH.key) -> None:
        self.payload = None if payload is None else zenoh.ZBytes(payload)
        self.key_expr = zenoh.KeyExpr(key)
        self.replies: list[tuple[str, str | None, bytes]] = []  # (ok | err, key, payload)
        self.dropped = False

    def reply(self, key: zenoh.KeyExpr | str, payload: bytes) -> None:
        self.replies.append(("ok", str(key), bytes(payload)))

    def reply_err(self, payload: bytes) -> None:
        self.replies.append(("err", None, bytes(payload)))

    def drop(self) -> None:
        self.dropped = True

    def result(self) -> tuple[str, dict]:
        assert len(self.replies) == 1, self.replies
        kind, _key, body = self.replies[0]
        return kind, decode(PATH.schema if kind == "ok" else PLAN_ERROR.schema, body)


def run_worker(svc: PlannerService, queries: list[FakeQuery]) -> None:
    """Run the query worker until every query in ``queries`` has its reply."""
    stop = threading.Event()
    t = threading.Thread(target=svc.serve_queries, args=(stop,), daemon=True)
    t.start()
    try:
        assert wait_until(lambda: all(q.replies for q in queries), 30), [q.replies for q in queries]
    finally:
        stop.set()
        t.join(5)


def test_latest_path_is_answered_at_once_not_behind_plan_requests(make_svc) -> None:
    svc = make_svc()
    latest = example("plan_path")
    svc.state.latest_path = latest
    svc.state.vessel.cell = (20.5, 20.5)
    waiting = [FakeQuery(request({"cell": [180, 180]})) for _ in range(3)]
    for q in waiting:
        svc._on_query(q)  # queued: no worker is running
    q = FakeQuery(None)
    svc._on_query(q)
    assert q.result() == ("ok", latest) and q.dropped
    assert not any(w.replies for w in waiting)
    run_worker(svc, waiting)  # the plan requests are still planned
    assert all(w.result()[0] == "ok" and w.dropped for w in waiting)


def test_request_older_than_the_deadline_is_not_planned(make_svc) -> None:
    svc = make_svc(query_deadline_s=10.0)
    now = [1000.0]
    svc.clock = lambda: now[0]  # the queue's clock, so no test waits on the wall clock
    svc.state.vessel.cell = (20.5, 20.5)
    old, fresh = (FakeQuery(request({"cell": [180, 180]})) for _ in range(2))
    svc._on_query(old)
    now[0] += 10.5
    svc._on_query(fresh)
    run_worker(svc, [old, fresh])
    kind, err = old.result()
    assert (kind, err["code"]) == ("err", "busy") and "query_deadline_s" in err["message"]
    assert fresh.result()[0] == "ok"
    assert svc.state.query_errors == {"busy": 1}


def test_a_query_cut_short_by_shutdown_replies_unavailable(make_svc, monkeypatch) -> None:
    # a shore tool must tell "ask again" from a bug: Aborted is what the march raises once the
    # service's abort flag is set (a march checks it every 65,536 cells: more than this chart)
    svc = make_svc()
    svc.state.vessel.cell = (20.5, 20.5)

    def aborted(*_args) -> None:
        raise Aborted("march aborted after 65536 cells")

    monkeypatch.setattr(svc, "_answer", aborted)
    q = FakeQuery(request({"cell": [180, 180]}))
    svc._on_query(q)
    run_worker(svc, [q])
    kind, err = q.result()
    assert (kind, err["code"]) == ("err", "unavailable") and "shutting down" in err["message"]
    assert q.dropped


def test_full_queue_replies_busy(make_svc) -> None:
    svc = make_svc(query_queue=1)
    first, second = (FakeQuery(request({"cell": [180, 180]})) for _ in range(2))
    svc._on_query(first)
    svc._on_query(second)
    assert not first.replies
    kind, err = second.result()
    assert (kind, err["code"]) == ("err", "busy") and second.dropped


def answer(svc: PlannerService, payload: bytes) -> tuple[str, dict]:
    """A plan request answered on this thread, as the worker would."""
    q = FakeQuery(payload)
    svc._answer([], q)
    return q.result()


def test_vessel_start_on_a_quay_is_snapped_an_explicit_one_is_not(make_svc) -> None:
    svc = make_svc(start_snap_cells=3.0)
    svc.state.vessel.cell = (90.2, 100.5)  # a fix just onto the island's west shore (x 90…110)
    kind, path = answer(svc, request({"cell": [180, 180]}))
    assert kind == "ok", path
    assert path["start_cell"] == [89.5, 100.5]  # the nearest water cell's centre
    kind, err = answer(svc, request({"cell": [180, 180]}, {"cell": [90, 100]}))
    assert (kind, err["code"]) == ("err", "start_on_land")


def test_a_replan_and_a_query_assess_a_snapped_start_alike(make_svc) -> None:
    svc = make_svc(start_snap_cells=3.0)
    svc.handle(CR, cr(0.0, 95.0))
    assert svc.handle(FUSED, fused_at(svc.chart.geo, 0.0, (90.3, 100.5)))  # onto the island
    job = svc.decide()
    svc.replan(job)
    published = svc.state.latest_path
    kind, queried = answer(svc, request({"cell": [int(svc.goal[0]), int(svc.goal[1])]}))
    assert kind == "ok" and queried["start_cell"] == published["start_cell"] == [89.5, 100.5]
    # both from the water cell planned from (before, the replan's risk was the land cell's:
    # min_dobs 0, w_obs 1)
    assert published["risk"] == queried["risk"] and published["risk"]["min_dobs_cells"] == 1.0


def test_query_near_its_own_goal_uses_the_near_d_safe(make_svc) -> None:
    # the mission goal is (180, 180), far away; the query's goal is 15 cells from its start,
    # which is 15 cells off the island: d_safe near 10 → RA 0, far 40 would give RA ≥ 1
    svc = make_svc(near_goal_radius_cells=20.0)
    kind, path = answer(svc, request({"cell": [60, 100]}, {"cell": [75, 100]}))
    assert kind == "ok", path
    r = path["risk"]
    assert r["near_goal"] and r["d_safe_cells"] == 10.0 and r["ra"] == 0, r


def test_alpha_above_one_is_a_malformed_request(make_svc) -> None:
    svc = make_svc()

    def raw(alpha: float) -> bytes:  # packed by hand: encode() would refuse it
        return msgpack.packb({"stamp_ns": 0, "source": "test", "goal": {"cell": [180, 180]},
                              "start": {"cell": [20, 20]}, "alpha": alpha})

    # α = 1e308 made the gain underflow to 0 (every speed 0): "unreachable" on an open route
    kind, err = answer(svc, raw(1e308))
    assert (kind, err["code"]) == ("err", "malformed_request"), err
    assert "alpha" in err["message"]
    assert answer(svc, raw(1.5))[1]["code"] == "malformed_request"
    kind, path = answer(svc, raw(1.0))
    assert kind == "ok" and path["risk"]["alpha"] == 1.0, path


def test_replies_are_on_the_concrete_namespaced_path_key(make_svc) -> None:
    svc = make_svc("boat1")
    svc.state.latest_path = example("plan_path")
    svc.state.vessel.cell = (20.5, 20.5)
    latest = FakeQuery(None, svc.bus.key(ALL_KEYS))  # boat1/usv/**
    svc._on_query(latest)
    plan = FakeQuery(request({"cell": [180, 180]}), svc.bus.key(family(PATH.key)))
    svc._answer([], plan)
    want = svc.bus.key(PATH)
    assert want.startswith("boat1/") and "*" not in want
    for q in (latest, plan):
        assert [(k, key) for k, key, _ in q.replies] == [("ok", want)]


def _decide(svc: PlannerService, t: float, cell: tuple[float, float],
            cr_pct: float | None = None) -> tuple[float, str, int, float] | None:
    if cr_pct is not None:
        svc.handle(CR, cr(t, cr_pct))
    assert svc.handle(FUSED, fused_at(svc.chart.geo, t, cell))
    job = svc.decide()
    return None if job is None else (t, job.reason, job.risk.ra, job.risk.alpha)


FAR = (85.5, 85.5)  # 7 cells off the island: with CR 10 %, III
EDGE_IN, EDGE_OUT = (51.5, 100.5), (49.5, 100.5)  # 39 / 41 cells off, d_safe 40: II / 0


def test_a_held_grade_drops_to_the_highest_since_not_a_momentary_one(make_svc) -> None:
    # a reviewer's case: III, then II at every fix for 5 s but one fix just outside d_safe
    svc = make_svc(grade_clear_s=5.0, replan_interval_s=100.0)
    plans = [_decide(svc, 0.0, FAR, 10.0), *[_decide(svc, i / 2, EDGE_IN) for i in range(1, 11)],
             _decide(svc, 5.5, EDGE_OUT), _decide(svc, 6.0, EDGE_IN)]
    assert [p for p in plans if p] == [(0.0, "initial", 3, 0.8), (5.5, "grade_change", 2, 0.5)]


def test_a_query_from_the_vessel_plans_with_the_grade_in_force(make_svc) -> None:
    svc = make_svc(grade_clear_s=5.0, replan_interval_s=100.0)
    _decide(svc, 0.0, FAR, 10.0)  # III
    _decide(svc, 1.0, FAR, 95.0)  # II assessed, III in force
    assert (svc.state.risk.ra, svc.state.risk.alpha) == (3, 0.8)
    kind, path = answer(svc, request({"cell": [180, 180]}))  # no start: from the vessel
    r = path["risk"]
    assert kind == "ok" and (r["ra"], r["alpha"], r["ra_assessed"]) == (3, 0.8, 2), r
    kind, path = answer(svc, request({"cell": [180, 180]}, {"cell": [85, 85]}))  # a what-if
    r = path["risk"]
    assert kind == "ok" and (r["ra"], r["alpha"], r["ra_assessed"]) == (2, 0.5, 2), r
    assert svc.hold.in_force(svc.assess(FAR, 95.0), int(2e9)).ra == 3  # the query kept nothing


def test_swapped_alphas_are_allowed_with_a_warning(make_svc, caplog) -> None:
    with caplog.at_level(logging.WARNING, logger="services.planner.service"):
        svc = make_svc(alpha_small=0.9, alpha_large=0.3)
    assert "alpha_small 0.90 > alpha_large 0.30" in caplog.text
    assert (svc.params.alpha_small, svc.params.alpha_large) == (0.9, 0.3)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="services.planner.service"):
        make_svc()
    assert "alpha_small" not in caplog.text


def test_requests_still_queued_at_shutdown_and_after_it_reply_unavailable(make_svc) -> None:
    # they got no reply at all: the querier (usv plan) saw "nobody answered", as with no
    # planner running, not "shutting down: ask again"
    svc = make_svc()
    svc.state.vessel.cell = (20.5, 20.5)
    queued = [FakeQuery(request({"cell": [180, 180]})) for _ in range(3)]
    for q in queued:
        svc._on_query(q)
    stop = threading.Event()
    stop.set()  # SIGTERM before the worker took any of them
    svc.serve_queries(stop)
    late = FakeQuery(request({"cell": [180, 180]}))
    svc._on_query(late)
    for q in (*queued, late):
        kind, err = q.result()
        assert (kind, err["code"]) == ("err", "unavailable") and q.dropped, err
    assert svc.queries.empty() and svc.state.query_errors == {"unavailable": 4}
    latest = FakeQuery(None)  # the latest path is still a lookup
    svc._on_query(latest)
    assert latest.result()[1]["code"] == "no_plan"
