"""FM* (METHOD §5) against scikit-fmm, and λ = 1 against λ = 0."""

from __future__ import annotations

import numpy as np
import pytest
import skfmm

from services.planner import constrained_map as cm
from services.planner import descent, fmstar

GOAL = (212, 453)  # paper's start/goal on plymouth_500 (Table III)
START = (141, 113)


def _skfmm_times(free: np.ndarray, speed: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    phi = np.ones(free.shape)
    phi[goal[1], goal[0]] = -1.0
    phi = np.ma.MaskedArray(phi, mask=free == 0)
    t = skfmm.travel_time(phi, np.where(free > 0, speed, 1.0), dx=1.0, order=1)
    return np.ma.filled(t, np.inf)


@pytest.mark.parametrize("alpha", [0.0, 0.14, 0.5])
def test_lambda0_matches_scikit_fmm(plymouth_500, alpha) -> None:
    D, free = plymouth_500.distance, plymouth_500.free
    d_ref = D.max()
    ws = fmstar.Workspace(*free.shape)
    res = fmstar.march(ws, D, cm.gain(alpha, d_ref), GOAL, None, 0.0)
    ours = ws.T2
    ref = _skfmm_times(free, cm.speed_map(D, alpha, d_ref), GOAL)
    assert np.array_equal(np.isfinite(ours), np.isfinite(ref))  # same reachable water
    assert res.frozen == np.isfinite(ref).sum()
    # scikit-fmm's front starts on φ's zero contour, half a cell from the goal's centre; ours at
    # the centre: the same field up to that 0.5 / F(goal) offset
    shifted = ref + 0.5 / cm.speed_map(D, alpha, d_ref)[GOAL[1], GOAL[0]]
    yy, xx = np.nonzero(np.isfinite(ref))
    away = np.hypot(xx - GOAL[0], yy - GOAL[1]) >= 10
    rel = np.abs(ours[yy[away], xx[away]] - shifted[yy[away], xx[away]]) / shifted[
        yy[away], xx[away]]
    assert rel.max() < 0.01
    # and without the offset correction, within 1 % once 0.5 / T < 1 % (beyond 60 cells)
    far = ours[yy, xx] > 60
    assert (np.abs(ours[yy, xx][far] - ref[yy, xx][far]) / ref[yy, xx][far]).max() < 0.01


def _path(ws, chart, alpha, lam, start, goal):
    D, free = chart.distance, chart.free
    res = fmstar.march(ws, D, cm.gain(alpha, D.max()), goal, start, lam)
    assert res.status == fmstar.REACHED
    p = descent.descend(ws.T, ws.state, free, (start[0] + .5, start[1] + .5),
                        (goal[0] + .5, goal[1] + .5))
    assert p is not None
    return res, descent.simplify(p, free, 1.0)


@pytest.mark.parametrize("which", ["plymouth_500", "default_chart"])
@pytest.mark.parametrize("alpha", [0.0, 0.14])
def test_lambda1_path_within_half_percent(request, which, alpha) -> None:
    chart = request.getfixturevalue(which)
    sc = chart.sidecar
    start = tuple(sc.get("paper_start_xy") or sc["default_start_xy"])
    goal = tuple(sc.get("paper_goal_xy") or sc["default_goal_xy"])
    ws = fmstar.Workspace(*chart.free.shape)
    r0, p0 = _path(ws, chart, alpha, 0.0, start, goal)
    r1, p1 = _path(ws, chart, alpha, 1.0, start, goal)
    assert abs(descent.length(p1) / descent.length(p0) - 1) <= 0.005
    assert r1.touched < 0.4 * r0.touched  # the heuristic's point: far fewer cells


def test_workspace_reuse_resets_only_what_it_touched(plymouth_500) -> None:
    D = plymouth_500.distance
    ws = fmstar.Workspace(*D.shape)
    arrays = [ws.T, ws.state, ws.heap, ws.touched]
    fmstar.march(ws, D, cm.gain(0.3, D.max()), GOAL, None, 0.0)
    a = fmstar.march(ws, D, np.inf, GOAL, START, 1.0)
    t_a = ws.T.copy()
    fresh = fmstar.Workspace(*D.shape)
    b = fmstar.march(fresh, D, np.inf, GOAL, START, 1.0)
    assert (a.touched, a.frozen) == (b.touched, b.frozen)
    assert np.array_equal(t_a, fresh.T)
    assert all(x is y for x, y in zip(arrays, [ws.T, ws.state, ws.heap, ws.touched],
                                      strict=True))  # no reallocation
    ws.reset()
    assert np.isinf(ws.T).all() and (ws.state == fmstar.FAR).all()


def test_full_heap_is_compacted(plymouth_500) -> None:
    """A heap too small for the stale entries is compacted, not overrun: the same march."""
    lam = 1.0  # λ = 1 leaves the most stale entries (causality repair)
    D = plymouth_500.distance
    gain = cm.gain(0.14, D.max())
    ws = fmstar.Workspace(*D.shape)
    a = fmstar.march(ws, D, gain, GOAL, START, lam)
    small = fmstar.Workspace(*D.shape, heap_capacity=1000)  # compacted 10 times
    b = fmstar.march(small, D, gain, GOAL, START, lam)
    assert (a.status, a.touched, a.frozen) == (b.status, b.touched, b.frozen)
    assert np.array_equal(ws.T, small.T) and np.array_equal(ws.state, small.state)


def test_unreachable_and_trivial() -> None:
    free = np.ones((20, 20), dtype=np.uint8)
    free[:, 10] = 0  # a wall splits the map
    from usv.chart import distance_map

    D = distance_map(free)
    ws = fmstar.Workspace(20, 20)
    assert fmstar.march(ws, D, np.inf, (15, 5), (2, 5), 1.0).status == fmstar.UNREACHABLE
    assert fmstar.march(ws, D, np.inf, (8, 5), (2, 5), 1.0).status == fmstar.REACHED
    with pytest.raises(ValueError):
        fmstar.march(ws, D, np.inf, (8, 5), (2, 5), 1.5)


def test_free_space_times_are_near_euclidean() -> None:
    free = np.ones((101, 101), dtype=np.uint8)
    D = np.full((101, 101), 1e9)  # no obstacle: F = 1 everywhere
    ws = fmstar.Workspace(101, 101)
    fmstar.march(ws, D, np.inf, (50, 50), None, 0.0)
    yy, xx = np.mgrid[0:101, 0:101]
    r = np.hypot(xx - 50, yy - 50)
    m = r > 20
    assert np.allclose(ws.T2[m], r[m], rtol=0.05)
    assert (ws.T2[m] >= r[m] - 1e-9).all()  # first order overestimates: H is admissible
    assert free.all()


def test_abort_flag_ends_a_march() -> None:
    n = 600  # 360 000 cells: more than ABORT_CHECK pops before the far corner
    D = np.full((n, n), 1e9)
    abort = np.zeros(1, dtype=np.uint8)
    ws = fmstar.Workspace(n, n, abort)
    abort[0] = 1
    res = fmstar.march(ws, D, np.inf, (0, 0), (n - 1, n - 1), 0.0)
    assert res.status == fmstar.ABORTED and res.frozen == fmstar.ABORT_CHECK
    abort[0] = 0  # the same workspace marches normally afterwards
    res = fmstar.march(ws, D, np.inf, (0, 0), (n - 1, n - 1), 0.0)
    assert res.status == fmstar.REACHED and res.frozen > fmstar.ABORT_CHECK


def _heap_march(ws, D, gain):
    """The heap loop on its own, as the reference of the bucket queue."""
    ws.reset()
    st, nt, nf = fmstar._march(D.reshape(-1), ws.height, ws.width, float(gain),
                               GOAL[1] * ws.width + GOAL[0], -1, 0.0, ws.T, ws.state, ws.heap,
                               ws.bits, ws.touched, ws.abort)
    ws.n_touched = nt
    return st, nt, nf


@pytest.mark.parametrize("alpha", [0.0, 0.14, 0.5])
def test_bucket_queue_matches_the_heap(plymouth_500, alpha) -> None:
    """λ = 0 marches use the untidy bucket queue: times within 1e-6 of the heap's, never below;
    a pool too small for it is reported (RETRY), and the heap loop is tried."""
    D = plymouth_500.distance
    gain = cm.gain(alpha, D.max())
    ws = fmstar.Workspace(*D.shape)
    res = fmstar.march(ws, D, gain, GOAL, None, 0.0)
    heap = fmstar.Workspace(*D.shape)
    st, nt, nf = _heap_march(heap, D, gain)
    assert (res.status, res.touched, res.frozen) == (st, nt, nf)
    ref = heap.T
    fin = np.isfinite(ref)
    assert np.array_equal(fin, np.isfinite(ws.T))
    assert (ws.T[fin] >= ref[fin] - 1e-9).all()
    assert (np.abs(ws.T[fin] - ref[fin]) / np.maximum(ref[fin], 1.0)).max() < 1e-6
    small = fmstar.Workspace(*D.shape, heap_capacity=300)  # the pool overflows: RETRY
    ring = fmstar._bucket_ring(small, D, gain)
    assert fmstar._march_buckets(D.reshape(-1), small.height, small.width, float(gain),
                                 GOAL[1] * small.width + GOAL[0], -1, small.T, small.state,
                                 small.heap, ring, small.touched, small.abort)[0] == fmstar.RETRY
    small.n_touched = int((small.state != fmstar.FAR).sum())
    with pytest.raises(MemoryError):  # then the heap loop, too small as well: a clear error
        fmstar.march(small, D, gain, GOAL, None, 0.0)


def test_warm_up_compiles_every_kernel() -> None:
    """In a fresh process, warm_up leaves no kernel to compile at the first plan (loading the
    λ = 0 marcher from numba's cache took ~0.6 s inside the first full field)."""
    import subprocess
    import sys

    code = ("from services.planner import descent, fmstar, planning\n"
            "planning.warm_up()\n"
            "kernels = [fmstar._march, fmstar._march_buckets, fmstar._min_positive,"
            " fmstar._reset, descent._descend, descent._simplify]\n"
            "missing = [k.py_func.__name__ for k in kernels if not k.signatures]\n"
            "assert not missing, missing\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)



def test_a_speed_map_too_slow_for_buckets_allocates_no_ring() -> None:
    # F < 2e-5 (e.g. normalisation fixed_m with a huge ref_distance_m, alpha 1) marches with the
    # heap; its bucket ring was allocated all the same and kept: 4 GB (virtual) at a d_ref of
    # 1e8 m, a MemoryError ("internal") at every λ = 0 plan beyond
    from usv.chart import distance_map

    free = np.ones((40, 40), dtype=np.uint8)
    free[20, 5:35] = 0  # a wall between start and goal
    D = np.ascontiguousarray(distance_map(free), dtype=np.float64)
    ws = fmstar.Workspace(*free.shape)
    slow = fmstar.march(ws, D, 1e-12, (20, 35), (20, 5), 0.0)
    assert slow.status == fmstar.REACHED and ws._ring.nbytes < 1024
