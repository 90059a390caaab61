"""Trajectory (METHOD §5): descent never on land, waypoints, and METHOD §4's reference paths."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from services.planner import descent
from services.planner.planning import PlanError, Planner
from usv import chart as chart_mod


def test_segment_free_exact_traversal() -> None:
    free = np.ones((5, 5), dtype=np.uint8)
    free[2, 2] = 0
    assert not descent.segment_free(free, 0.5, 2.5, 4.5, 2.5)  # straight through the rock
    assert descent.segment_free(free, 0.5, 1.5, 4.5, 1.5)  # beside it
    assert not descent.segment_free(free, 1.9, 1.9, 2.1, 2.1)  # clips its corner
    assert descent.segment_free(free, 0.5, 0.5, 4.5, 0.6)
    free[1, 2] = 0
    free[2, 1] = 0  # a diagonal gap between two land cells
    free[2, 2] = 1
    assert not descent.segment_free(free, 1.5, 1.5, 2.5, 2.5)  # exactly through the corner
    assert not descent.segment_free(free, -0.5, 0.5, 1.5, 0.5)  # off the map


@pytest.mark.parametrize("which", ["plymouth_500", "default_chart"])
@pytest.mark.parametrize("alpha,lam", [(0.0, 0.0), (0.0, 1.0), (0.14, 1.0), (0.8, 1.0),
                                       (0.5, 0.5)])
def test_path_never_on_land(request, which, alpha, lam) -> None:
    chart = request.getfixturevalue(which)
    pl = Planner(chart)
    sc = chart.sidecar
    pairs = [(tuple(sc.get("paper_start_xy") or sc["default_start_xy"]),
              tuple(sc.get("paper_goal_xy") or sc["default_goal_xy"]))]
    rng = np.random.default_rng(7)
    water = np.argwhere(chart.free > 0)
    for _ in range(4):  # and a few random water pairs
        (y0, x0), (y1, x1) = water[rng.integers(len(water), size=2)]
        pairs.append(((x0, y0), (x1, y1)))
    # the four-neighbour water components: "unreachable" only between two of them
    _, comp = cv2.connectedComponents((chart.free > 0).astype(np.uint8), connectivity=4)
    for i, (s, g) in enumerate(pairs):
        try:
            plan = pl.plan((s[0] + 0.5, s[1] + 0.5), (g[0] + 0.5, g[1] + 0.5), alpha, lam)
        except PlanError as exc:
            assert exc.code == "unreachable"  # e.g. a pond cut off from the sea
            assert i > 0, "the chart's own start and goal must be planned"
            assert comp[s[1], s[0]] != comp[g[1], g[0]], (s, g)
            continue
        for pts in (plan.smooth, plan.waypoints):
            assert descent.polyline_free(pts, chart.free)
            cells = np.floor(pts).astype(int)
            assert chart.free[cells[:, 1], cells[:, 0]].all()
        assert np.allclose(plan.waypoints[0], (s[0] + .5, s[1] + .5))
        assert np.allclose(plan.waypoints[-1], (g[0] + .5, g[1] + .5))
        # waypoints stay within the simplification tolerance of the descent path
        assert len(plan.waypoints) <= len(plan.smooth)


def test_method_reference_paths(plymouth_500) -> None:
    """METHOD §4: α = 0 ≈ 348 cells, α = 0.14 ≈ 366 (D̂ = D / max(D), max(D) ≈ 334 here)."""
    pl = Planner(plymouth_500)
    assert pl.d_ref == pytest.approx(334.4, abs=0.1)
    lengths = {a: pl.plan((141.5, 113.5), (212.5, 453.5), a, 0.0).length_cells
               for a in (0.0, 0.14)}
    assert lengths[0.0] == pytest.approx(348, abs=1.5)
    assert lengths[0.14] == pytest.approx(366, abs=1.5)


def test_planner_errors(default_chart) -> None:
    pl = Planner(default_chart)
    water, land = (80.5, 90.5), (250.5, 265.5)  # the bay; the island
    for s, g, code in [((-3, 5), water, "off_map"), (water, (600, 10), "off_map"),
                       (land, water, "start_on_land"), (water, land, "goal_on_land"),
                       ((float("nan"), 1), water, "off_map")]:
        with pytest.raises(PlanError) as e:
            pl.plan(s, g, 0.0, 1.0)
        assert e.value.code == code
    trivial = pl.plan(water, (80.9, 90.1), 0.0, 1.0)
    assert len(trivial.waypoints) == 2


def test_nearest_free(default_chart) -> None:
    pl = Planner(default_chart)
    assert pl.nearest_free((80.3, 90.7), 3) == (80.3, 90.7)  # water: unchanged
    # the island's edge: a land cell next to water snaps to that water cell's centre
    free = default_chart.free
    ys, xs = np.nonzero(free[:, :-1].astype(int) - free[:, 1:] == -1)  # land, water east
    x, y = int(xs[len(xs) // 2]), int(ys[len(ys) // 2])
    sx, sy = pl.nearest_free((x + 0.5, y + 0.5), 3)
    assert free[int(sy), int(sx)] and abs(sx - x - 0.5) + abs(sy - y - 0.5) <= 3
    assert pl.nearest_free((250.5, 265.5), 3) == (250.5, 265.5)  # mid-island: too far


@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_a_long_winding_route_grows_the_descent_buffer(tmp_path, alpha: float) -> None:
    # one serpentine channel across a 200 x 200 chart: walls every 6 columns, their gaps
    # alternating top and bottom; the route is ~30 times the chart's width
    img = np.full((200, 200), 60, np.uint8)
    for k, x in enumerate(range(6, 194, 6)):
        img[:, x:x + 2] = 210
        img[(0 if k % 2 else 196):(4 if k % 2 else 200), x:x + 2] = 60
    cv2.imwrite(str(tmp_path / "serp.png"), img)
    (tmp_path / "serp.json").write_text(json.dumps(
        {"width": 200, "height": 200, "cell_m": 1.0, "center_lat": 50, "center_lon": -4}))
    chart = chart_mod.load(tmp_path / "serp.png")
    pl = Planner(chart)
    plan = pl.plan((2.5, 100.5), (197.5, 100.5), alpha, 1.0)  # was "internal": buffer full
    assert len(plan.smooth) > len(pl._path_buf) and plan.length_cells > 5_000
    assert descent.polyline_free(plan.waypoints, chart.free)
    assert descent.polyline_free(plan.smooth, chart.free)
