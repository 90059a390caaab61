"""The trajectory (METHOD §5): gradient descent on the arrival times T from the vessel to the
goal, then simplification to waypoints. Pure, compiled with numba like the marcher.

Coordinates are continuous grid cells: x column, y row, cell (i, j)'s centre at (i + 0.5,
j + 0.5). Frozen and trial cells' times are used (trial times are upper bounds, close at the
front; at λ > 0 FM* freezes a narrow band along the route and leaves the cells beside it trial);
a cell never reached is unknown (inf). Each descent step is half a cell along −∇T (bilinear
blend of the four nearest cells' upwind gradients); a step that would enter an obstacle cell,
cross a corner of one, or climb T is replaced by a move to the centre of the 8-neighbour with
the least T. Every segment of the result, before and after simplification, is checked against
the grid by exact cell traversal, so the path never enters an obstacle cell.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

FAR = -1  # as fmstar.FAR (state of a cell never reached)
FULL = -2  # _descend: the buffer filled before the goal was reached


@nb.njit(cache=True, nogil=True)
def segment_free(free, x0, y0, x1, y1):  # pragma: no cover - compiled
    """True if the segment (x0, y0)–(x1, y1) crosses only free cells (exact traversal; passing
    exactly through a cell corner needs both cells beside it free)."""
    h, w = free.shape
    ix, iy = int(math.floor(x0)), int(math.floor(y0))
    ex, ey = int(math.floor(x1)), int(math.floor(y1))
    if ix < 0 or iy < 0 or ix >= w or iy >= h or free[iy, ix] == 0:
        return False
    dx, dy = x1 - x0, y1 - y0
    stx = 1 if dx > 0 else -1
    sty = 1 if dy > 0 else -1
    tdx = abs(1.0 / dx) if dx != 0 else np.inf
    tdy = abs(1.0 / dy) if dy != 0 else np.inf
    tmx = ((ix + 1 - x0) if dx > 0 else (x0 - ix)) * tdx if dx != 0 else np.inf
    tmy = ((iy + 1 - y0) if dy > 0 else (y0 - iy)) * tdy if dy != 0 else np.inf
    n = abs(ex - ix) + abs(ey - iy)
    for _ in range(n):
        if abs(tmx - tmy) < 1e-12:  # through a corner: both side cells must be free
            if not (0 <= ix + stx < w and 0 <= iy + sty < h):
                return False
            if free[iy, ix + stx] == 0 or free[iy + sty, ix] == 0:
                return False
            ix += stx
            iy += sty
            tmx += tdx
            tmy += tdy
        elif tmx < tmy:
            ix += stx
            tmx += tdx
        else:
            iy += sty
            tmy += tdy
        if ix < 0 or iy < 0 or ix >= w or iy >= h or free[iy, ix] == 0:
            return False
        if ix == ex and iy == ey:
            break
    return True


@nb.njit(cache=True, nogil=True, inline="always")
def _t(T, state, h, w, x, y):  # pragma: no cover - compiled
    if x < 0 or y < 0 or x >= w or y >= h:
        return np.inf
    c = y * w + x
    return T[c] if state[c] != FAR else np.inf  # trial times are upper bounds, close at the front


@nb.njit(cache=True, nogil=True)
def _cell_grad(T, state, h, w, x, y):  # pragma: no cover - compiled
    t0 = _t(T, state, h, w, x, y)
    if t0 == np.inf:
        return 0.0, 0.0, False
    tl, tr = _t(T, state, h, w, x - 1, y), _t(T, state, h, w, x + 1, y)
    tu, td = _t(T, state, h, w, x, y - 1), _t(T, state, h, w, x, y + 1)
    # upwind: the downhill side's one-sided difference (first-order, like the update)
    gx = 0.0
    if tl < t0 or tr < t0:
        gx = (t0 - tl) if tl <= tr else (tr - t0)
    gy = 0.0
    if tu < t0 or td < t0:
        gy = (t0 - tu) if tu <= td else (td - t0)
    return gx, gy, True


@nb.njit(cache=True, nogil=True)
def _descend(T, state, free, sx, sy, gx, gy, step, out):  # pragma: no cover - compiled
    """Fill ``out`` with points from (sx, sy) to (gx, gy); return their count, −1 (stuck in a
    local minimum) or FULL."""
    h, w = free.shape
    cap = out.shape[0]
    px, py = sx, sy
    out[0, 0], out[0, 1] = px, py
    n = 1
    same_cell = 0
    last_cx, last_cy = -1, -1
    while n < cap - 1:
        if (px - gx) ** 2 + (py - gy) ** 2 <= 1.0 and segment_free(free, px, py, gx, gy):
            out[n, 0], out[n, 1] = gx, gy
            return n + 1
        cx, cy = int(math.floor(px)), int(math.floor(py))
        tc = _t(T, state, h, w, cx, cy)
        if cx == last_cx and cy == last_cy:
            same_cell += 1
        else:
            same_cell = 0
        last_cx, last_cy = cx, cy
        moved = False
        if same_cell < 4:
            # bilinear blend of the 4 nearest cells' gradients
            bx, by = int(math.floor(px - 0.5)), int(math.floor(py - 0.5))
            fx, fy = px - 0.5 - bx, py - 0.5 - by
            vx, vy, wsum = 0.0, 0.0, 0.0
            for j in range(2):
                for i in range(2):
                    ggx, ggy, ok = _cell_grad(T, state, h, w, bx + i, by + j)
                    if ok:
                        wt = (fx if i else 1.0 - fx) * (fy if j else 1.0 - fy)
                        vx += wt * ggx
                        vy += wt * ggy
                        wsum += wt
            norm = math.sqrt(vx * vx + vy * vy)
            if wsum > 0.0 and norm > 1e-12:
                qx, qy = px - step * vx / norm, py - step * vy / norm
                qcx, qcy = int(math.floor(qx)), int(math.floor(qy))
                tq = _t(T, state, h, w, qcx, qcy)
                if tq <= tc and segment_free(free, px, py, qx, qy):
                    px, py = qx, qy
                    moved = True
        if not moved:  # discrete fallback: the least-T 8-neighbour
            best, bi, bj = tc, 0, 0
            for j in range(-1, 2):
                for i in range(-1, 2):
                    if i == 0 and j == 0:
                        continue
                    tn = _t(T, state, h, w, cx + i, cy + j)
                    if tn < best and segment_free(free, px, py, cx + i + 0.5, cy + j + 0.5):
                        best, bi, bj = tn, i, j
            if bi == 0 and bj == 0:
                return -1  # a local minimum that is not the goal: should not happen
            px, py = cx + bi + 0.5, cy + bj + 0.5
            same_cell = 0
        out[n, 0], out[n, 1] = px, py
        n += 1
    return FULL


@nb.njit(cache=True, nogil=True)
def _simplify(pts, n, free, tol, keep):  # pragma: no cover - compiled
    """Douglas–Peucker on pts[:n] that also requires every kept segment to be free; marks
    ``keep``; returns the count kept."""
    for i in range(n):
        keep[i] = False
    keep[0] = True
    keep[n - 1] = True
    stack = np.empty((2 * n + 2, 2), dtype=np.int64)
    top = 0
    stack[0, 0], stack[0, 1] = 0, n - 1
    top = 1
    while top > 0:
        top -= 1
        a, b = stack[top, 0], stack[top, 1]
        if b - a < 2:
            continue
        ax, ay, bx, by = pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1]
        dx, dy = bx - ax, by - ay
        ln = math.sqrt(dx * dx + dy * dy)
        worst, wi = -1.0, a + 1
        for i in range(a + 1, b):
            if ln > 0:
                d = abs(dy * (pts[i, 0] - ax) - dx * (pts[i, 1] - ay)) / ln
            else:
                d = math.sqrt((pts[i, 0] - ax) ** 2 + (pts[i, 1] - ay) ** 2)
            if d > worst:
                worst, wi = d, i
        if worst > tol or not segment_free(free, ax, ay, bx, by):
            keep[wi] = True
            stack[top, 0], stack[top, 1] = a, wi
            stack[top + 1, 0], stack[top + 1, 1] = wi, b
            top += 2
    k = 0
    for i in range(n):
        if keep[i]:
            k += 1
    return k


def descend(T: np.ndarray, state: np.ndarray, free: np.ndarray, start: tuple[float, float],
            goal: tuple[float, float], step: float = 0.5,
            out: np.ndarray | None = None) -> np.ndarray | None:
    """The descent path (N, 2) from ``start`` to ``goal`` in continuous cells, or None.

    ``T`` and ``state`` are the marcher's flat arrays (fmstar.Workspace); ``free`` the uint8 grid.
    ``out`` is an optional preallocated (capacity, 2) buffer. A buffer that fills before the goal
    (a long winding channel) is replaced by one twice as large and the descent run again, up to
    ``max_points``.
    """
    h, w = free.shape
    if out is None:
        out = np.empty((path_capacity(h, w), 2))
    sx, sy, gx, gy = float(start[0]), float(start[1]), float(goal[0]), float(goal[1])
    limit = max_points(T, state, w, start, step)
    while True:
        n = _descend(T, state, free, sx, sy, gx, gy, float(step), out)
        if n != FULL or len(out) >= limit:
            break
        out = np.empty((min(2 * len(out), limit), 2))
    return None if n < 0 else out[:n].copy()


def path_capacity(h: int, w: int) -> int:
    """Descent buffer size to start with: 16 half-cell steps per map side, enough for all but
    long winding routes (those grow it, ``descend``)."""
    return 16 * (h + w) + 16


def max_points(T: np.ndarray, state: np.ndarray, w: int, start: tuple[float, float],
               step: float) -> int:
    """The most points a descent from ``start`` may take: twice the arrival time there, in
    steps. Speeds are at most 1, so T(start) is at least the route's length: a descent that
    long is not following T (0 if the start was never reached)."""
    c = int(math.floor(start[1])) * w + int(math.floor(start[0]))
    if state[c] == FAR or not math.isfinite(T[c]):
        return 0
    return int(math.ceil(2.0 * T[c] / step)) + 16


def simplify(points: np.ndarray, free: np.ndarray, tol: float = 1.0) -> np.ndarray:
    """Waypoints: the fewest points of ``points`` within ``tol`` cells of it, segments free."""
    n = len(points)
    if n <= 2:
        return points.copy()
    keep = np.empty(n, dtype=np.bool_)
    _simplify(np.ascontiguousarray(points), n, free, float(tol), keep)
    return points[keep]


def length(points: np.ndarray) -> float:
    """Polyline length, cells."""
    return float(np.hypot(*np.diff(points, axis=0).T).sum()) if len(points) > 1 else 0.0


def polyline_free(points: np.ndarray, free: np.ndarray) -> bool:
    return all(segment_free(free, *points[i], *points[i + 1]) for i in range(len(points) - 1))
