"""When the planner process replans: per fused message, in publication order, at the stamps the
interval / grade-change / stale-CR / near-goal rules give — whatever the batching."""

from __future__ import annotations

import time

import pytest

from schemas.registry import CR, FUSED, HEALTH, PATH
from tests.conftest import wait_until
from tests.planner.test_planner_service import cr, fused, lagoon_chart
from usv import procs
from usv.bus import Bus
from usv.session import ZenohSettings, open_session

FAR = (85.5, 85.5)  # 7.07 cells off the island, 42 from the goal: w(Obs) 0.82 at d_safe 40
NEAR = (122.5, 100.5)  # 12 cells off the island, 3 from the goal: d_safe 10 → RA 0

# (kind, stamp s, CR % or vessel cell); the goal is (125, 100), replans every 2 s of sim time
SCRIPT: list[tuple[str, float, object]] = [
    ("cr", 0.0, 95.0), ("f", 0.0, FAR), ("f", 0.5, FAR), ("f", 1.0, FAR), ("f", 1.5, FAR),
    ("f", 2.0, FAR),
    ("cr", 2.2, 10.0), ("f", 2.5, FAR),  # w(CR) 0.87: grade II → III
    ("cr", 2.6, 95.0), ("f", 3.0, FAR),  # and back, within 0.5 s
    ("cr", 3.1, 10.0), ("cr", 3.2, 95.0),  # a change and its reversal between two fixes: none
    *[("f", t / 2, FAR) for t in range(7, 17)],  # 3.5 … 8.0; the last CR is 3.2
    ("f", 8.5, FAR),  # CR 5.3 s old > cr_max_age_s 5: stale, CR 0 → III
    ("cr", 9.0, 95.0), ("f", 9.0, FAR),  # fresh again → II
    ("f", 9.5, FAR),
    ("f", 10.0, NEAR),  # near the goal: d_safe 10 > 12 cells → RA 0
    ("f", 1.0, FAR), ("cr", 1.0, 50.0),  # out of order: rejected, counted
]
# grade_clear_s 0: the paper's instantaneous grade, every change a replan
EXPECTED = [(0.0, "initial", 2), (2.0, "interval", 2), (2.5, "grade_change", 3),
            (3.0, "grade_change", 2), (5.0, "interval", 2), (7.0, "interval", 2),
            (8.5, "grade_change", 3), (9.0, "grade_change", 2), (10.0, "grade_change", 0)]
# grade_clear_s 2: a grade stays in force until 2 s after it was last assessed. III, assessed
# at 2.5 s only, holds the 4.5 s interval plan too; at 5.0 s the highest since is II. III at
# 8.5 s still holds over II at 9.0 s and 0 near the goal at 10.0 s when the script ends.
EXPECTED_HOLD = [(0.0, "initial", 2), (2.0, "interval", 2), (2.5, "grade_change", 3),
                 (4.5, "interval", 3), (5.0, "grade_change", 2), (7.0, "interval", 2),
                 (8.5, "grade_change", 3)]


@pytest.mark.parametrize(("pace_s", "clear_s"), [(0.0, 0.0), (0.03, 0.0), (0.0, 2.0)],
                         ids=["burst", "paced", "burst-hold"])
def test_replans_at_rule_stamps(router, tmp_path, pace_s: float, clear_s: float) -> None:
    expected = EXPECTED_HOLD if clear_s else EXPECTED
    session = open_session(ZenohSettings(connect=[router]))
    bus = Bus(session)
    paths: list[dict] = []
    health: list[dict] = []
    bus.subscribe(PATH, lambda _t, m: paths.append(m))
    bus.subscribe(HEALTH, lambda _t, m: health.append(m), key=bus.key(HEALTH, service="planner"))
    pub_f, pub_c = bus.publisher(FUSED), bus.publisher(CR)
    geo = lagoon_chart(tmp_path / "lagoon.png").geo
    log = tmp_path / "planner.log"
    p = procs.spawn_service("planner", router, log=log,
                            extra=["--chart", str(tmp_path / "lagoon.png"), "--goal-cell",
                                   "125,100", "--replan-interval-s", "2",
                                   "--near-goal-radius-cells", "20", "--cr-max-age-s", "5",
                                   "--grade-clear-s", str(clear_s)])
    try:
        assert wait_until(lambda: list(session.get(PATH.key, timeout=1.0)), 60), log.read_text()
        for kind, stamp, value in SCRIPT:
            if kind == "cr":
                pub_c.put(cr(stamp, value))
            else:
                pub_f.put(fused(geo, stamp, value))
            if pace_s:
                time.sleep(pace_s)
        assert wait_until(lambda: len(paths) >= len(expected), 20), (paths, log.read_text())
        time.sleep(0.3)  # nothing more may come
        got = [(m["stamp_ns"] / 1e9, m["reason"], m["risk"]["ra"]) for m in paths]
        assert got == expected, log.read_text()
        stale = paths[6]["risk"]
        assert stale["cr_pct"] == 0.0 and stale["w_cr"] == 1.0
        if clear_s:  # held: grade III's alpha, today's CR (95 %: w(CR) below To_CR, i.e. II)
            held = paths[3]["risk"]
            assert held["alpha"] == 0.8 and held["cr_pct"] == 95.0 and held["w_cr"] < 0.5
            assert (held["ra"], held["ra_assessed"]) == (3, 2)
        else:
            near = paths[8]["risk"]
            assert near["near_goal"] and near["d_safe_cells"] == 10.0 and near["alpha"] == 0.0
            assert not paths[7]["risk"]["near_goal"] and paths[7]["risk"]["d_safe_cells"] == 40.0

        def counted() -> bool:
            h = health[-1] if health else {"rejected": {}, "details": {}}
            return (h["rejected"].get("nav_fused: out of order") == 1
                    and h["rejected"].get("confidence_rate: out of order") == 1
                    and h["details"].get("cr_stale") == 1)
        assert wait_until(counted, 5), health[-1:]
        assert health[-1]["details"]["plans"] == len(expected)
    finally:
        elapsed = procs.stop(p)
        session.close()
    assert p.returncode == 0 and elapsed < 2.0, log.read_text()
