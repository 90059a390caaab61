"""The simulated vessel: LOS path following, arrival at the goal, hold and loiter, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.sensors.settings import SensorsSettings
from services.sensors.sim.engine import Simulation
from services.sensors.sim.guidance import Guidance, GuidanceParams
from services.sensors.sim.offline import run


def _truth(s: SensorsSettings, duration_s: float, **kw) -> list[dict]:
    return [m for t, m in run(s, duration_s, **kw) if t.name == "truth"]


def _cross_track(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    return abs((p[0] - a[0]) * ay - (p[1] - a[1]) * ax) / math.hypot(ax, ay)


def test_follows_a_dogleg_and_stops_at_its_goal() -> None:
    s = SensorsSettings(seed=1)
    sim = Simulation(s)
    e, n = sim.vessel.east_m, sim.vessel.north_m
    path = [(e, n), (e + 300.0, n - 100.0), (e + 300.0, n - 400.0)]
    tr = _truth(s, 700.0, path_en=path)
    states = [m["state"] for m in tr]
    assert states[0] == "following" and states[-1] == "arrived"
    end = tr[-1]
    assert math.dist((end["east_m"], end["north_m"]), path[-1]) <= s.goal_radius_m
    assert end["speed_mps"] < 0.05
    # on the straight parts, after the turn has settled, LOS keeps the vessel near the line
    leg2 = [(m["east_m"], m["north_m"]) for m in tr
            if m["north_m"] < n - 200.0 and m["state"] == "following"]
    assert max(_cross_track(p, path[1], path[2]) for p in leg2) < 3.0
    cruise = [m["speed_mps"] for m in tr[:1500]]
    assert max(cruise) <= s.speed_mps + 1e-9 and np.median(cruise) > 0.99 * s.speed_mps
    assert max(abs(m["yaw_rate_dps"]) for m in tr) <= s.max_turn_rate_dps + 1e-9


def test_goal_alone_is_a_straight_line_from_the_start() -> None:
    s = SensorsSettings(seed=1)
    sim = Simulation(s)
    goal = (sim.vessel.east_m + 100.0, sim.vessel.north_m)
    tr = _truth(s, 200.0, goal_en=goal)
    assert tr[-1]["state"] == "arrived"


def test_starts_under_way_at_table_iii_then_holds_without_a_plan() -> None:
    # Table III: 1.5 m/s, heading 60 degrees at t = 0; "hold" brings it to a stop at the
    # acceleration limit (1.5 / 0.15 = 10 s, u^2 / 2a = 7.5 m along the start heading)
    s = SensorsSettings(seed=1)
    tr = _truth(s, 60.0)
    assert tr[0]["speed_mps"] == 1.5 and tr[0]["heading_deg"] == pytest.approx(60.0, abs=1e-9)
    assert {m["state"] for m in tr} == {"holding"}
    t = np.array([m["stamp_ns"] / 1e9 for m in tr])
    u = np.array([m["speed_mps"] for m in tr])
    assert np.all(np.diff(u) <= 1e-12) and np.all(np.diff(u) / np.diff(t) >= -0.15 - 1e-9)
    assert u[t < 9.9].min() > 0 and set(u[t >= 10.0 + 1e-6]) == {0.0}
    e0, n0 = tr[0]["east_m"], tr[0]["north_m"]
    rest = {(m["east_m"], m["north_m"]) for m in tr if m["stamp_ns"] >= 10.1e9}
    assert len(rest) == 1
    (e1, n1), = rest
    assert math.hypot(e1 - e0, n1 - n0) == pytest.approx(1.5**2 / (2 * 0.15), abs=0.05)
    assert math.degrees(math.atan2(e1 - e0, n1 - n0)) == pytest.approx(60.0, abs=1e-6)
    assert all(abs(m["heading_deg"] - 60.0) < 1e-9 for m in tr)


def test_the_same_start_state_live_and_offline() -> None:
    # the offline generator is the live engine: its first state is the live one's, path or not
    for s in (SensorsSettings(seed=1), SensorsSettings(seed=1, start_speed_mps=0.4)):
        live = Simulation(s).vessel
        first = _truth(s, 0.0)[0]
        assert first["speed_mps"] == live.speed_mps
        assert first["heading_deg"] == pytest.approx(60.0, abs=1e-9)
        goal = (live.east_m + 50.0, live.north_m)
        assert _truth(s, 0.0, goal_en=goal)[0]["speed_mps"] == live.speed_mps
    assert Simulation(SensorsSettings(start_speed_mps=0.4)).vessel.speed_mps == 0.4


def test_stays_at_the_start_when_started_at_rest() -> None:
    s = SensorsSettings(seed=1, start_speed_mps=0.0)
    tr = _truth(s, 60.0)
    assert {m["state"] for m in tr} == {"holding"}
    assert {(m["east_m"], m["north_m"]) for m in tr} == {(tr[0]["east_m"], tr[0]["north_m"])}
    assert tr[0]["heading_deg"] == 60.0 or abs(tr[0]["heading_deg"] - 60.0) < 1e-9
    with pytest.raises(ValueError, match="start_speed_mps"):
        Simulation(SensorsSettings(start_speed_mps=-1.0))


def test_loiters_on_its_circle_without_a_plan() -> None:
    s = SensorsSettings(seed=1, no_plan="loiter", loiter_radius_m=30.0)
    tr = _truth(s, 600.0)
    home = (tr[0]["east_m"], tr[0]["north_m"])
    r = [math.dist(home, (m["east_m"], m["north_m"])) for m in tr[3000:]]
    assert abs(np.mean(r) - 30.0) < 3.0 and max(r) < 40.0


def test_a_new_path_is_followed_from_its_nearest_segment() -> None:
    g = Guidance(GuidanceParams(), home=(0.0, 0.0))
    g.set_path([(0, 0), (100, 0), (200, 0), (300, 0)], (150.0, 5.0))
    assert g.k == 1 and g.state == "following"
    g.set_path([], (0.0, 0.0))  # an empty path is ignored
    assert g.k == 1
    cmd = g.command((150.0, 5.0), math.radians(90), 1.5)
    assert 90 < math.degrees(cmd.heading_rad) < 180  # east, turning back down to the line


@pytest.mark.parametrize("offset_m", [0.0, 2.0])  # at the goal; inside goal_radius_m (4 m)
def test_a_goal_already_reached_is_arrived_at_without_a_crash(offset_m: float) -> None:
    # was ZeroDivisionError: a one-point path at the vessel's position is a zero-length segment
    g = Guidance(GuidanceParams(), home=(0.0, 0.0))
    g.set_path([(10.0 + offset_m, 20.0)], (10.0, 20.0))  # a live one-point path
    assert g.command((10.0, 20.0), 0.0, 1.5).speed_mps == 0.0 and g.state == "arrived"
    s = SensorsSettings(seed=1)
    v = Simulation(s).vessel
    tr = _truth(s, 1.0, goal_en=(v.east_m + offset_m, v.north_m))  # offline, goal = start
    assert tr[-1]["state"] == "arrived"
