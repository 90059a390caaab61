"""The planner's inputs through the service: its time base (services/planner/timebase.py) — a
clock reset re-bases it, a future stamp is refused, a late fix's slightly older CR is taken, a
pause of fusion's output costs its first message (docs/planner.md, *Time base*)."""

from __future__ import annotations

import logging
import math

import pytest

from schemas.registry import CR, FUSED
from services.planner.service import PlannerService
from services.planner.settings import PlannerSettings
from tests.conftest import fused_at
from tests.planner.test_planner_service import cr

FAR = (85.5, 85.5)  # 7 cells off the island: CR 10 % → III
OPEN = (30.5, 30.5)  # 60 cells from land: RA 0 whatever the CR


def feed(svc: PlannerService, t: float, cell: tuple[float, float] | None,
         cr_pct: float | None = None) -> tuple[float, str, int] | None:
    """A CR (if given) then a fused message at ``t``, decided and planned as the loop does."""
    if cr_pct is not None:
        svc.handle(CR, cr(t, cr_pct))
    if cell is None or not svc.handle(FUSED, fused_at(svc.chart.geo, t, cell)):
        return None
    job = svc.decide()
    if job is None:
        return None
    svc.replan(job)
    return job.stamp_ns / 1e9, job.reason, job.risk.ra


def rejected(svc: PlannerService) -> dict[str, int]:
    return svc.bus.stats.snapshot()["rejected"]


def test_a_clock_reset_rebases_after_resync_after_messages_behind(make_svc, caplog) -> None:
    svc = make_svc(replan_interval_s=2.0, grade_clear_s=5.0, resync_after=50)
    for t in range(101):  # 100 s at III
        feed(svc, t, FAR, 10.0)
    assert svc.state.risk.ra == 3
    with caplog.at_level(logging.WARNING, logger="services.planner.service"):
        plans = [feed(svc, t, OPEN, 95.0) for t in range(31)]  # fusion's "time: reset"
    # messages 1..49 behind (CR 0, fused 0, ... CR 24) are refused; the 50th, fused 24 s, is the
    # new time base: planned at once, with the grade of the new base (the old III was "assessed"
    # at 100 s: a hold not reset would keep it until 105 s), then every 2 s of the new base
    assert [p for p in plans if p] == [(24.0, "initial", 0), (26.0, "interval", 0),
                                       (28.0, "interval", 0), (30.0, "interval", 0)]
    assert rejected(svc) == {"confidence_rate: out of order": 25, "nav_fused: out of order": 24}
    assert svc.details()["time_rebases"] == 1
    assert "time base restarted at 24.000 s on nav_fused, 76.000 s back: 50 messages" in caplog.text
    assert svc.state.vessel.cell == OPEN and svc.cr_at(int(30e9)) == (95.0, False)


def test_a_fused_stamp_far_ahead_is_refused(make_svc) -> None:
    svc = make_svc(replan_interval_s=2.0)
    feed(svc, 0, OPEN, 95.0)
    assert feed(svc, 1e6, OPEN) is None  # 11 days ahead
    plans = [feed(svc, t, (30.5 + t, 30.5), 95.0) for t in range(1, 11)]
    assert rejected(svc) == {"nav_fused: future": 1}
    assert [p[0] for p in plans if p] == [2.0, 4.0, 6.0, 8.0, 10.0]
    assert svc.state.vessel.cell == (40.5, 30.5) and svc.details()["time_rebases"] == 0


def test_a_cr_stamp_far_ahead_is_refused_and_the_stale_rule_still_works(make_svc) -> None:
    svc = make_svc(replan_interval_s=2.0, cr_max_age_s=5.0)
    feed(svc, 0, FAR, 95.0)
    svc.handle(CR, cr(1e6, 95.0))
    for t in range(1, 11):
        feed(svc, t, FAR, 5.0)  # the real CR collapses
    assert rejected(svc) == {"confidence_rate: future": 1}
    assert svc.state.latest_path["risk"]["cr_pct"] == 5.0
    for t in range(11, 17):
        feed(svc, t, FAR)  # no CR for 6 s: stale at 16 s
    assert svc.cr_at(int(16e9)) == (0.0, True) and svc.state.cr_stale == 1


def test_a_late_fixs_slightly_older_cr_is_in_force_not_rejected(make_svc) -> None:
    svc = make_svc(cr_reorder_s=1.5)
    feed(svc, 0.0, FAR, 95.0)
    feed(svc, 3.0, FAR, 20.0)  # an outage CR
    svc.handle(CR, cr(2.0, 90.0))  # the late fix's own CR, stamped with the fix's time
    assert svc.cr_at(int(3e9)) == (90.0, False) and rejected(svc) == {}
    assert svc.state.vessel.cr_stamp_ns == int(2e9)  # its age counts from the fix
    svc.handle(CR, cr(1.4, 50.0))  # 1.6 s older than the newest CR: out of order
    assert rejected(svc) == {"confidence_rate: out of order": 1}
    assert svc.cr_at(int(3e9)) == (90.0, False)


def test_a_pause_of_fusions_output_costs_only_its_first_message(make_svc) -> None:
    # a GPS-only boat, 1 Hz, as fusion publishes: each fix's fused, then its CR; no fix from
    # 10 s to 20 s (fusion sends nothing then: no IMU or compass for an outage CR)
    svc = make_svc(replan_interval_s=2.0, max_lead_s=5.0)
    geo, plans = svc.chart.geo, []
    for t in [*range(10), *range(20, 26)]:
        if svc.handle(FUSED, fused_at(geo, t, (30.5 + t, 30.5))) and (job := svc.decide()):
            svc.replan(job)
            plans.append((t, job.reason))
        svc.handle(CR, cr(t, 95.0))
    # the fused of 20 s is refused, its CR confirms the new time: 21 s plans, and so on
    assert rejected(svc) == {"nav_fused: future": 1}
    assert plans == [(0, "initial"), *((t, "interval") for t in (2, 4, 6, 8, 21, 23, 25))]
    assert svc.state.vessel.cell == (55.5, 30.5) and svc.details()["time_rebases"] == 0
    assert svc.cr_at(int(25e9)) == (95.0, False)


def test_a_jump_ahead_on_one_stream_is_confirmed_by_the_next_message_of_either(make_svc) -> None:
    svc = make_svc(replan_interval_s=2.0, max_lead_s=5.0)
    for k in range(7):
        feed(svc, k / 2, OPEN, 95.0)  # a CR then a fused every 0.5 s
    # 57 s of silence, then a fused alone, then both again: the first refused, the next taken
    assert feed(svc, 60.0, OPEN) is None
    assert feed(svc, 60.5, OPEN) == (60.5, "interval", 0)
    assert rejected(svc) == {"nav_fused: future": 1}
    # an isolated bogus stamp in between is refused and confirms nothing later
    svc.handle(CR, cr(1e6, 95.0))
    assert feed(svc, 61.0, OPEN, 95.0) is None  # (planned at 60.5: the interval is 2 s)
    assert rejected(svc) == {"nav_fused: future": 1, "confidence_rate: future": 1}
    assert svc.timebase.now == int(61e9) and svc.details()["time_rebases"] == 0


@pytest.mark.parametrize(("name", "value"), [("max_lead_s", -1.0), ("max_lead_s", math.nan),
                                             ("resync_after", 0), ("resync_after", 2.5),
                                             ("cr_reorder_s", -0.1)])
def test_time_base_settings_are_checked_at_start(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        PlannerSettings(**{name: value})


def test_inbox_overflow_is_counted_in_health_and_logged_when_it_starts(make_svc, caplog) -> None:
    svc = make_svc()
    msg = fused_at(svc.chart.geo, 0.0, OPEN)

    def put(n: int) -> None:
        for _ in range(n):
            svc.inbox.put(FUSED, msg)

    def get(n: int) -> None:
        for _ in range(n):
            svc.inbox.get(0.0)

    with caplog.at_level(logging.WARNING, logger="usv.bus"):
        put(12_000)  # a burst while the loop is busy in a replan: 10 000 queued
        assert svc.details()["inbox_dropped"] == 2_000
        assert caplog.text.count("planner: inbox full (10000 messages)") == 1
        get(4_999)  # drained to just above half, full again: the same overflow
        put(5_000)
        assert caplog.text.count("inbox full") == 1
        get(5_001)  # drained to half: the next overflow is a new one, logged
        put(5_002)
    assert svc.details()["inbox_dropped"] == 2_002
    assert caplog.text.count("inbox full") == 2


def test_a_fix_on_land_or_off_the_map_is_no_decision_the_next_fix_in_water_plans(
        make_svc) -> None:
    # a fix in the island's middle (beyond start_snap_cells) at II: its replan failed with
    # start_on_land but was taken as made, so the fix back in water 5 cells off the island, II
    # too, was no grade change: the RA 0, α 0 path hugging the island stayed until the interval
    svc = make_svc(replan_interval_s=5.0, grade_clear_s=0.0, cr_max_age_s=0.0)
    assert feed(svc, 0.0, (20.5, 20.5), 95.0) == (0.0, "initial", 0)
    assert feed(svc, 1.0, (100.5, 100.5)) is None  # on land: refused, counted
    assert feed(svc, 1.2, (900.5, 10.5)) is None  # off the map: the same
    assert rejected(svc) == {"replan: start_on_land": 1, "replan: off_map": 1}
    assert svc.state.latest_path["risk"]["ra"] == 0 and svc.state.risk.ra == 0
    assert feed(svc, 1.5, (85.5, 100.5)) == (1.5, "grade_change", 2)
    assert svc.state.latest_path["risk"]["alpha"] == 0.5
    # the interval counts from that plan, not from the refused fixes
    assert feed(svc, 6.0, (85.5, 100.5)) is None
    assert feed(svc, 6.5, (85.5, 100.5)) == (6.5, "interval", 2)


ISLAND = (100.5, 100.5)  # the island's middle: 10 cells from water, beyond start_snap_cells
BESIDE = (85.5, 100.5)  # 5 cells off the island: II at CR 95 %, III at 10 %


def risks(svc: PlannerService) -> list[dict]:
    """The risk messages ``svc`` publishes from now on (still published)."""
    sent: list[dict] = []
    put = svc._pub_risk.put

    def keep(msg: dict) -> None:
        sent.append(msg)
        put(msg)

    svc._pub_risk.put = keep  # type: ignore[method-assign]
    return sent


def test_a_stay_on_land_is_refused_once_not_at_every_fix(make_svc, caplog) -> None:
    # 12 s at 10 Hz on the island: one refusal (risk message, counted rejection), not 120; its
    # risk message repeated every replan_interval_s, as replans would be; health says refusing
    svc = make_svc(replan_interval_s=5.0, grade_clear_s=0.0, cr_max_age_s=0.0)
    assert [p for t in range(6) if (p := feed(svc, t, OPEN, 95.0))] == [
        (0.0, "initial", 0), (5.0, "interval", 0)]
    sent = risks(svc)
    with caplog.at_level(logging.INFO, logger="services.planner.service"):
        for k in range(60, 180):
            assert feed(svc, k / 10, ISLAND) is None
        assert rejected(svc) == {"replan: start_on_land": 1}
        assert [(m["stamp_ns"] / 1e9, m["ra"]) for m in sent] == [(6.0, 2), (11.0, 2), (16.0, 2)]
        refusing = svc.details()["refusing"]
        assert refusing == {"code": "start_on_land", "message": "start cell (100, 100) is land",
                            "ra": 2, "since_s": 6.0, "for_s": refusing["for_s"], "fixes": 120,
                            "counted": 1}
        assert refusing["for_s"] == pytest.approx(11.9)
        assert caplog.text.count("rejected replan: start_on_land") == 1
        # back in water: the replan due since 6 s at once, the refusal over
        assert feed(svc, 18.0, OPEN) == (18.0, "interval", 0)
    assert svc.details()["refusing"] is None and svc.details()["plans"] == 3
    assert "can be left again at 18.000 s: 120 fixes refused over 12.000 s" in caplog.text
    # a new stay is a new refusal (II on land against the last plan's 0: a grade change due)
    assert feed(svc, 19.0, ISLAND) is None and feed(svc, 19.1, ISLAND) is None
    assert rejected(svc) == {"replan: start_on_land": 2}
    assert svc.details()["refusing"]["since_s"] == 19.0


def test_while_refusing_the_monitor_sees_the_grade_in_force_at_every_fix(make_svc) -> None:
    # the monitor's risk_grade_change rule, fed the planner's risk messages, holds the grade in
    # force after each fix: a grade change on land is a new refusal (counted), and leaving the
    # land with no replan due says the grade again if the refusal's last message said another
    from services.monitor.alerts import AlertConfig, AlertRules

    svc = make_svc(replan_interval_s=5.0, grade_clear_s=0.0, cr_max_age_s=0.0)
    sent, rules, alerts = risks(svc), AlertRules(AlertConfig(), 0.0), []
    # (stamp s, cell, CR %, the grade in force there)
    script = [(0.0, BESIDE, 95.0, 2),  # the initial plan
              (1.0, ISLAND, 95.0, 2),  # on land, no replan due: nothing to refuse
              (1.5, ISLAND, 10.0, 3),  # a grade change due: refused
              *((t, ISLAND, None, 3) for t in (1.6, 1.7, 1.8, 1.9, 2.0)),  # the same: quiet
              (2.5, ISLAND, 95.0, 2),  # the last plan's grade again, on land: a new situation
              (3.0, ISLAND, 10.0, 3),  # and III again
              (3.5, BESIDE, 95.0, 2),  # water, no replan due (II is the last plan's grade)
              (4.0, BESIDE, 95.0, 2)]
    for t, cell, cr_pct, ra in script:
        feed(svc, t, cell, cr_pct)
        while sent:
            m = sent.pop(0)
            alerts += rules.on_risk(m["stamp_ns"], m["ra"])
        assert rules.ra == ra, t
    assert [(a.stamp_ns / 1e9, a.values["ra_from"], a.values["ra_to"]) for a in alerts] == [
        (0.0, 0, 2), (1.5, 2, 3), (2.5, 3, 2), (3.0, 2, 3), (3.5, 3, 2)]
    assert rejected(svc) == {"replan: start_on_land": 3}
    assert svc.details()["refusing"] is None and svc.details()["plans"] == 1


def test_a_refusal_ends_with_the_time_base(make_svc) -> None:
    # a clock reset while refusing: the first fix of the new base is a first decision
    # ("initial"), refused and counted anew; its "since" is on the new base
    svc = make_svc(replan_interval_s=5.0, resync_after=5, cr_max_age_s=0.0)
    for t in range(10):
        feed(svc, t, OPEN, 95.0)
    for t in range(10, 20):
        feed(svc, t, ISLAND)
    assert rejected(svc) == {"replan: start_on_land": 1}
    for t in range(5):  # fused only: the 5th behind is the new base
        feed(svc, t, ISLAND)
    assert rejected(svc) == {"replan: start_on_land": 2, "nav_fused: out of order": 4}
    assert svc.details()["refusing"]["since_s"] == 4.0
    assert svc.details()["refusing"]["fixes"] == 1
