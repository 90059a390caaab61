"""FM*: heuristically driven fast marching (METHOD §5; Peyré & Cohen), compiled with numba.

Pure. Propagates the arrival time T from the goal over the speed map F = min(D * gain, 1)
(constrained_map.py; evaluated lazily from the distance map D, so no speed grid is built per
plan) with the first-order upwind update, popping the trial cell of least T + lambda * H, where
H is the straight-line distance to the vessel's cell over the largest speed (1). It stops when the
vessel's cell is frozen.

Why numba: the marching loop is a heap loop over up to 16 M cells, far too slow in Python; numba
compiles it to machine code at first use (cached on disk, ``cache=True``) and ships as a wheel,
so users need no C++/Rust toolchain.

Memory: a ``Workspace`` per map holds every per-cell array (T, heap position/state, heap, list of
touched cells), allocated once; a march resets only the cells the previous march touched, so a
plan costs no O(grid) allocation or clearing. A workspace is not thread-safe: one per thread.

Abort: a march looks at ``Workspace.abort[0]`` every ``ABORT_CHECK`` frozen cells and returns
``ABORTED`` if it is set (a service shutting down; compiled code sees no Python event).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

FAR = -1  # pos[] value: never reached
FROZEN = -2  # pos[] value: accepted (T final); pos >= 0: trial, index in the heap

REACHED, UNREACHABLE, ABORTED = 0, 1, 2
ABORT_CHECK = 1 << 16  # pops between looks at the abort flag (~10 ms of marching)


@dataclass(frozen=True)
class MarchResult:
    status: int  # REACHED, UNREACHABLE or ABORTED
    touched: int  # cells given a tentative time (trial or frozen): the paper's "cells visited"
    frozen: int  # cells accepted
    compute_ms: float


class Workspace:
    """Per-map, per-thread arrays of the marcher (28 bytes a cell)."""

    def __init__(self, height: int, width: int, abort: np.ndarray | None = None) -> None:
        n = height * width
        # abort[0] != 0 ends a march early (ABORTED): a service stopping on SIGTERM sets it, as
        # a running compiled march sees no Python event (and holds the process's exit).
        self.abort = np.zeros(1, dtype=np.uint8) if abort is None else abort
        self.height, self.width = height, width
        self.T = np.full(n, np.inf)  # arrival time, cells / speed unit
        self.pos = np.full(n, FAR, dtype=np.int32)  # heap slot, FAR or FROZEN
        self.heap_cell = np.empty(n, dtype=np.int32)
        self.heap_key = np.empty(n, dtype=np.float64)  # T + lambda * H
        self.touched = np.empty(n, dtype=np.int32)
        self.n_touched = 0

    def reset(self) -> None:
        _reset(self.T, self.pos, self.touched, self.n_touched)
        self.n_touched = 0

    @property
    def T2(self) -> np.ndarray:
        """T as a (height, width) view; inf where not reached."""
        return self.T.reshape(self.height, self.width)

    @property
    def frozen2(self) -> np.ndarray:
        return (self.pos == FROZEN).reshape(self.height, self.width)

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.T, self.pos, self.heap_cell, self.heap_key,
                                      self.touched))


@nb.njit(cache=True, nogil=True)
def _reset(T, pos, touched, n):  # pragma: no cover - compiled
    for k in range(n):
        c = touched[k]
        T[c] = np.inf
        pos[c] = FAR


@nb.njit(cache=True, nogil=True, inline="always")
def _speed(dist, c, g):  # pragma: no cover - compiled
    d = dist[c]
    if d <= 0.0:
        return 0.0
    f = d * g  # F = min(D̂/α, 1) with g = 1/(α·d_ref), METHOD §4
    return f if f < 1.0 else 1.0


@nb.njit(cache=True, nogil=True, inline="always")
def _sift_up(heap_cell, heap_key, pos, i):  # pragma: no cover - compiled
    c, k = heap_cell[i], heap_key[i]
    while i > 0:
        p = (i - 1) >> 2  # 4-ary heap: half the depth of a binary one
        if heap_key[p] <= k:
            break
        heap_cell[i] = heap_cell[p]
        heap_key[i] = heap_key[p]
        pos[heap_cell[i]] = i
        i = p
    heap_cell[i] = c
    heap_key[i] = k
    pos[c] = i


@nb.njit(cache=True, nogil=True, inline="always")
def _pop(heap_cell, heap_key, pos, size):  # pragma: no cover - compiled
    top = heap_cell[0]
    size -= 1
    if size > 0:
        c, k = heap_cell[size], heap_key[size]
        i = 0
        while True:
            first = 4 * i + 1
            if first >= size:
                break
            m = first
            mk = heap_key[first]
            last = min(first + 4, size)
            for j in range(first + 1, last):
                if heap_key[j] < mk:
                    m, mk = j, heap_key[j]
            if mk >= k:
                break
            heap_cell[i] = heap_cell[m]
            heap_key[i] = mk
            pos[heap_cell[i]] = i
            i = m
        heap_cell[i] = c
        heap_key[i] = k
        pos[c] = i
    return top, size


@nb.njit(cache=True, nogil=True, inline="always")
def _upwind_trial(T, pos, width, height, c):  # pragma: no cover - compiled
    """A trial cell of c's 3x3 neighbourhood with a smaller time than c's, or -1 (the least)."""
    t = T[c]
    cy = c // width
    cx = c - cy * width
    best, bt = -1, t
    for dy in range(-1, 2):
        y = cy + dy
        if y < 0 or y >= height:
            continue
        for dx in range(-1, 2):
            x = cx + dx
            if x < 0 or x >= width or (dx == 0 and dy == 0):
                continue
            nbr = y * width + x
            if pos[nbr] >= 0 and T[nbr] < bt:
                best, bt = nbr, T[nbr]
    return best


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _march(dist, height, width, g, goal, start, lam, T, pos, heap_cell, heap_key,
           touched, abort):  # pragma: no cover - compiled
    """Returns (status, n_touched, n_frozen). ``start`` < 0: march the whole field."""
    sx = start % width if start >= 0 else 0
    sy = start // width if start >= 0 else 0
    lam_eff = lam if start >= 0 else 0.0  # H needs a target; without one, plain FM
    n_touched = 0
    n_frozen = 0
    size = 0
    T[goal] = 0.0
    touched[n_touched] = goal
    n_touched += 1
    heap_cell[0] = goal
    heap_key[0] = 0.0
    pos[goal] = 0
    size = 1
    while size > 0:
        c = heap_cell[0]
        if lam_eff > 0.0:
            # Causality repair: the heuristic order may reach c before a trial cell of its 3x3
            # neighbourhood with a smaller T (upwind of c). Freeze that one first (give it c's
            # priority): an upwind diagonal cell, once frozen, gives c's missing axis neighbour a
            # time, so c is updated from both axes as plain FM would. λ = 0 never needs this.
            up = _upwind_trial(T, pos, width, height, c)
            if up >= 0:
                heap_key[pos[up]] = heap_key[0]
                _sift_up(heap_cell, heap_key, pos, pos[up])
                if heap_cell[0] != up:  # equal keys: make sure up is on top
                    i = pos[up]
                    heap_cell[i], heap_cell[0] = heap_cell[0], up
                    pos[heap_cell[i]] = i
                    pos[up] = 0
                c = up
        c, size = _pop(heap_cell, heap_key, pos, size)
        pos[c] = FROZEN
        n_frozen += 1
        if n_frozen % ABORT_CHECK == 0 and abort[0] != 0:
            return ABORTED, n_touched, n_frozen
        if c == start:
            return REACHED, n_touched, n_frozen
        cy = c // width  # one integer division per pop, none per neighbour (they are slow)
        cx = c - cy * width
        for k in range(4):
            if k == 0:
                if cx == 0:
                    continue
                nbr, nx, ny = c - 1, cx - 1, cy
            elif k == 1:
                if cx == width - 1:
                    continue
                nbr, nx, ny = c + 1, cx + 1, cy
            elif k == 2:
                if cy == 0:
                    continue
                nbr, nx, ny = c - width, cx, cy - 1
            else:
                if cy == height - 1:
                    continue
                nbr, nx, ny = c + width, cx, cy + 1
            if pos[nbr] == FROZEN:
                continue
            f = _speed(dist, nbr, g)
            if f <= 0.0:
                continue
            ax = np.inf  # least neighbour time along x (inf: never reached; trial times count)
            if nx > 0:
                ax = T[nbr - 1]
            if nx < width - 1:
                ax = min(ax, T[nbr + 1])
            ay = np.inf
            if ny > 0:
                ay = T[nbr - width]
            if ny < height - 1:
                ay = min(ay, T[nbr + width])
            a1 = min(ax, ay)
            a2 = max(ax, ay)
            p = 1.0 / f  # P = h / F with h = 1 cell
            if a2 < np.inf and p > a2 - a1:
                t = 0.5 * (a1 + a2 + math.sqrt(2.0 * p * p - (a2 - a1) ** 2))  # §5 update
            else:
                t = a1 + p
            if t < T[nbr]:
                if pos[nbr] == FAR:
                    touched[n_touched] = nbr
                    n_touched += 1
                    pos[nbr] = size
                    heap_cell[size] = nbr
                    size += 1
                T[nbr] = t
                key = t
                if lam_eff > 0.0:
                    dx = nx - sx
                    dy = ny - sy
                    key += lam_eff * math.sqrt(dx * dx + dy * dy)  # λ·H, H = |c − vessel| / 1
                heap_key[pos[nbr]] = key
                _sift_up(heap_cell, heap_key, pos, pos[nbr])
    return (UNREACHABLE if start >= 0 else REACHED), n_touched, n_frozen


def march(ws: Workspace, dist: np.ndarray, g: float, goal_xy: tuple[int, int],
          start_xy: tuple[int, int] | None, lam: float) -> MarchResult:
    """March from ``goal_xy`` until ``start_xy``'s cell is frozen (None: the whole field).

    ``dist`` is the (height, width) float64 distance map (0 on obstacles), ``g`` the gain of
    F = min(D * g, 1) (inf: speed 1 on every free cell). Leaves T in ``ws``.
    """
    if not 0.0 <= lam <= 1.0:
        raise ValueError("lambda must be in [0, 1]")
    h, w = ws.height, ws.width
    if dist.shape != (h, w) or dist.dtype != np.float64 or not dist.flags.c_contiguous:
        raise ValueError("dist must be a C-contiguous float64 array of the workspace's shape")
    t0 = time.perf_counter()
    ws.reset()
    goal = goal_xy[1] * w + goal_xy[0]
    start = -1 if start_xy is None else start_xy[1] * w + start_xy[0]
    status, n_touched, n_frozen = _march(dist.reshape(-1), h, w, float(g), goal, start,
                                         float(lam), ws.T, ws.pos, ws.heap_cell, ws.heap_key,
                                         ws.touched, ws.abort)
    ws.n_touched = n_touched
    return MarchResult(int(status), int(n_touched), int(n_frozen),
                       (time.perf_counter() - t0) * 1e3)


def warm_up() -> None:
    """Compile (or load from numba's cache) the marcher once per process, on a tiny map."""
    d = np.ones((4, 4))
    d[0, 0] = 0.0
    ws = Workspace(4, 4)
    march(ws, d, 0.5, (3, 3), (1, 1), 1.0)
    ws.reset()
