"""FM*: heuristically driven fast marching (METHOD §5; Peyré & Cohen), compiled with numba.

Pure. Propagates the arrival time T from the goal over the speed map F = min(D * gain, 1)
(constrained_map.py; evaluated lazily from the distance map D, so no speed grid is built per
plan) with the first-order upwind update, popping the trial cell of least T + lambda * H, where
H is the straight-line distance to the vessel's cell over the largest speed (1). It stops when the
vessel's cell is frozen.

Why numba: the marching loop is a heap loop over up to 16 M cells, far too slow in Python; numba
compiles it to machine code at first use (cached on disk, ``cache=True``) and ships as a wheel,
so users need no C++/Rust toolchain.

Memory: a ``Workspace`` per map holds every per-cell array (T, cell state, heap, list of touched
cells), allocated once; a march resets only the cells the previous march touched (a sequential
sweep if they were a large part of the map), so a plan costs no O(grid) allocation. The trial
set is a lazy-deletion heap of packed int64 entries (see below). A workspace is not thread-safe:
one per thread.

λ = 0 (no heuristic, e.g. a full field) runs ``_march_buckets``: the same update with an untidy
bucket queue instead of the heap (O(1) per cell; times within ~1e-9 relative of the heap's, see
below); ``_march`` with λ = 0 (the heap) is its fallback.

Abort: a march looks at ``Workspace.abort[0]`` every ``ABORT_CHECK`` frozen cells and returns
``ABORTED`` if it is set (a service shutting down; compiled code sees no Python event).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

FAR = -1  # state[]: never reached (T = inf)
TRIAL = 0  # has a tentative time and at least one heap entry
FROZEN = -2  # accepted: T final (descent.py relies on these values)

REACHED, UNREACHABLE, ABORTED = 0, 1, 2
ABORT_CHECK = 1 << 16  # frozen cells between looks at the abort flag (~10 ms of marching)


@dataclass(frozen=True)
class MarchResult:
    status: int  # REACHED, UNREACHABLE or ABORTED
    touched: int  # cells given a tentative time (trial or frozen): the paper's "cells visited"
    frozen: int  # cells accepted
    compute_ms: float


class Workspace:
    """Per-map, per-thread arrays of the marcher (21 bytes a cell, 9 of them always resident).

    ``heap_capacity`` (default: one entry a cell) is only lowered by tests, to exercise the
    compaction of a full heap.
    """

    def __init__(self, height: int, width: int, abort: np.ndarray | None = None,
                 heap_capacity: int | None = None) -> None:
        n = height * width
        # abort[0] != 0 ends a march early (ABORTED): a service stopping on SIGTERM sets it, as
        # a running compiled march sees no Python event (and holds the process's exit).
        self.abort = np.zeros(1, dtype=np.uint8) if abort is None else abort
        self.height, self.width = height, width
        self.T = np.full(n, np.inf)  # arrival time, cells / speed unit
        self.state = np.full(n, FAR, dtype=np.int8)  # FAR, TRIAL or FROZEN
        # The heap (np.empty: its pages become resident only as far as a march fills it).
        cap = n if heap_capacity is None else max(1, min(n, heap_capacity))
        self.heap = np.empty(cap, dtype=np.int64)  # entries: key T + λ·H and cell, see _entry
        self.bits = max(1, (n - 1).bit_length())  # of the cell index in an entry
        if self.bits > 32:
            raise ValueError("at most 2^32 cells")
        self.touched = np.empty(n, dtype=np.int32)
        self.n_touched = 0
        self._ring = np.empty(0, dtype=np.int64)  # bucket heads of λ = 0 marches
        self._dmin_of: np.ndarray | None = None  # the distance map _dmin belongs to
        self._dmin = math.inf

    def reset(self) -> None:
        _reset(self.T, self.state, self.touched, self.n_touched)
        self.n_touched = 0

    @property
    def T2(self) -> np.ndarray:
        """T as a (height, width) view; inf where not reached."""
        return self.T.reshape(self.height, self.width)

    @property
    def frozen2(self) -> np.ndarray:
        return (self.state == FROZEN).reshape(self.height, self.width)

    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.T, self.state, self.heap, self.touched))


@nb.njit(cache=True, nogil=True)
def _reset(T, state, touched, n):  # pragma: no cover - compiled
    if n * 16 > T.shape[0]:  # a large part of the map: a sequential sweep is ~3x faster
        T[:] = np.inf
        state[:] = FAR
        return
    for k in range(n):
        c = touched[k]
        T[c] = np.inf
        state[c] = FAR


@nb.njit(cache=True, nogil=True, inline="always")
def _speed(dist, c, g):  # pragma: no cover - compiled
    d = dist[c]
    if d <= 0.0:
        return 0.0
    f = d * g  # F = min(D̂/α, 1) with g = 1/(α·d_ref), METHOD §4
    return f if f < 1.0 else 1.0


@nb.njit(cache=True, nogil=True, inline="always")
def _key(t, lam, x, y, sx, sy):  # pragma: no cover - compiled
    """Priority T + λ·H, H = |cell − vessel| / 1 (the largest speed), METHOD §5."""
    if lam > 0.0:
        dx = x - sx
        dy = y - sy
        return t + lam * math.sqrt(dx * dx + dy * dy)
    return t


# The trial set is a 4-ary min-heap with lazy deletion: a cell whose time improves gets a new
# entry and its old ones stay behind, skipped when they reach the top (the cell is frozen by then:
# the newer entry has the smaller key). No decrease-key, so no heap position per cell to write at
# every sift level (those writes were scattered over the grid: cache misses).
# An entry is one int64: the key's float64 bits (keys are >= 0, so they order as integers) with
# the lowest ``bits`` mantissa bits replaced by the cell index. One 8-byte load per child, no
# second array; keys closer than 2^(bits - 52) relative (4e-9 at 4000²) are ordered by cell,
# which changes T by less than that (the order of two cells that close cannot matter more).

@nb.njit(cache=True, nogil=True, inline="always")
def _entry(k, c, mask):  # pragma: no cover - compiled
    return (np.float64(k).view(np.int64) & ~mask) | c


@nb.njit(cache=True, nogil=True, inline="always")
def _push(heap, size, e):  # pragma: no cover - compiled
    i = size
    while i > 0:
        p = (i - 1) >> 2  # 4-ary: half the depth of a binary heap
        pe = heap[p]
        if pe <= e:
            break
        heap[i] = pe
        i = p
    heap[i] = e
    return size + 1


@nb.njit(cache=True, nogil=True, inline="always")
def _sift_down(heap, size, i, e):  # pragma: no cover - compiled
    """Put entry e in the hole at i, moving smaller children up."""
    while True:
        first = 4 * i + 1
        if first + 3 < size:  # four children: the least without branches (they mispredict)
            a, b, c, d = heap[first], heap[first + 1], heap[first + 2], heap[first + 3]
            iab = first + 1 if b < a else first
            icd = first + 3 if d < c else first + 2
            ab, cd = min(a, b), min(c, d)
            m = icd if cd < ab else iab
            me = min(ab, cd)
        elif first < size:
            m, me = first, heap[first]
            for j in range(first + 1, size):
                if heap[j] < me:
                    m, me = j, heap[j]
        else:
            break
        if me >= e:
            break
        heap[i] = me
        i = m
    heap[i] = e


@nb.njit(cache=True, nogil=True, inline="always")
def _pop(heap, size):  # pragma: no cover - compiled
    """Drop the top entry; returns the new size."""
    size -= 1
    if size > 0:
        _sift_down(heap, size, 0, heap[size])
    return size


@nb.njit(cache=True, nogil=True)
def _compact(heap, size, T, state, width, lam, sx, sy, mask):  # pragma: no cover - compiled
    """A full heap: keep one current entry per trial cell (at most one entry a cell, so it fits
    again) and rebuild the heap. Rare: stale entries leave soon after their cell is frozen."""
    n = 0
    for i in range(size):
        e = heap[i]
        c = e & mask
        if state[c] != TRIAL:  # frozen (stale), or already kept
            continue
        y = c // width
        if e != _entry(_key(T[c], lam, c - y * width, y, sx, sy), c, mask):
            continue  # an older entry of a cell whose time has improved since
        state[c] = 1  # kept: a second entry with the same key is dropped
        heap[n] = e
        n += 1
    for i in range(n):
        state[heap[i] & mask] = TRIAL
    for i in range((n - 2) >> 2, -1, -1):  # Floyd's heap construction, O(n)
        _sift_down(heap, n, i, heap[i])
    return n


@nb.njit(cache=True, nogil=True, inline="always")
def _upwind_trial(T, state, width, height, c):  # pragma: no cover - compiled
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
            if state[nbr] == TRIAL and T[nbr] < bt:
                best, bt = nbr, T[nbr]
    return best


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _march(dist, height, width, g, goal, start, lam, T, state, heap, bits, touched,
           abort):  # pragma: no cover - compiled
    """Returns (status, n_touched, n_frozen). ``start`` < 0: march the whole field (then
    ``lam`` must be 0: H needs a target; ``march`` sees to it)."""
    sx = start % width if start >= 0 else 0
    sy = start // width if start >= 0 else 0
    cap = heap.shape[0]
    mask = np.int64((1 << bits) - 1)
    n_touched = 0
    n_frozen = 0
    T[goal] = 0.0
    state[goal] = TRIAL
    touched[n_touched] = goal
    n_touched += 1
    heap[0] = _entry(0.0, goal, mask)
    size = 1
    while size > 0:
        c = heap[0] & mask
        if state[c] == FROZEN:  # a stale entry
            size = _pop(heap, size)
            continue
        if lam > 0.0:
            # Causality repair: the heuristic order may reach c before a trial cell of its 3x3
            # neighbourhood with a smaller T (upwind of c). Freeze that one first (c's entry
            # stays on top; up's own entries go stale): an upwind diagonal cell, once frozen,
            # gives c's missing axis neighbour a time, so c is updated from both axes as plain
            # FM would. λ = 0 never needs this.
            up = _upwind_trial(T, state, width, height, c)
            if up >= 0:
                c = up
            else:
                size = _pop(heap, size)
        else:
            size = _pop(heap, size)
        state[c] = FROZEN
        n_frozen += 1
        if (n_frozen & (ABORT_CHECK - 1)) == 0 and abort[0] != 0:
            return ABORTED, n_touched, n_frozen
        if c == start:
            return REACHED, n_touched, n_frozen
        cy = c // width  # one integer division per frozen cell, none per neighbour (slow)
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
            if state[nbr] == FROZEN:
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
                if state[nbr] == FAR:
                    state[nbr] = TRIAL
                    touched[n_touched] = nbr
                    n_touched += 1
                T[nbr] = t
                if size == cap:
                    size = _compact(heap, size, T, state, width, lam, sx, sy, mask)
                    if size == cap:  # more trial cells than entries: only a test's small heap
                        raise MemoryError("FM* heap capacity too small")
                size = _push(heap, size, _entry(_key(t, lam, nx, ny, sx, sy), nbr, mask))
    return (UNREACHABLE if start >= 0 else REACHED), n_touched, n_frozen


@intrinsic
def _prefetch(typingctx, arr, idx):  # pragma: no cover - compiled
    """A hint to load arr[idx]'s cache line (llvm.prefetch; never faults, even out of range)."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()
    return types.void(arr, idx), codegen


# λ = 0 marches use an untidy bucket queue (Yatziv, Bartesaghi & Sapiro 2006, "O(N)
# implementation of the fast marching algorithm") instead of the heap: trial cells go into
# buckets of width BUCKET_W of T, each bucket a LIFO list, so a push and a pop cost O(1) instead
# of a sift through the heap. Cells of one bucket freeze in any order: a time can be off by less
# than about BUCKET_W (a cell frozen before a neighbour in its own bucket that would have improved
# it); T never falls below plain FM's. Every new time lies within F's largest 1/F above the
# popped one, so BUCKET_SPAN = that / BUCKET_W + 3 buckets in a ring hold all of them.
BUCKET_W = 0.05  # cells / speed unit
RETRY = -1  # status: the entry pool was full (a test's tiny capacity): march with the heap
MAX_RING = 1 << 22  # buckets; a speed map slower than that (F < 2e-5) marches with the heap


@nb.njit(cache=True, nogil=True)
def _min_positive(dist):  # pragma: no cover - compiled
    m = np.inf
    for c in range(dist.shape[0]):
        d = dist[c]
        if 0.0 < d < m:
            m = d
    return m


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _march_buckets(dist, height, width, g, goal, start, T, state, pool, head,
                   touched, abort):  # pragma: no cover - compiled
    """λ = 0 (plain FM, METHOD §5's update) with the bucket queue above. ``pool`` holds the
    entries (next entry index << 32 | cell), ``head`` the ring of bucket list heads (-1: empty).
    Returns (status, n_touched, n_frozen); RETRY if the pool overflowed."""
    cap = pool.shape[0]
    nb_ = head.shape[0]
    low = np.int64(0xFFFFFFFF)
    head[:] = -1
    inv_w = 1.0 / BUCKET_W
    n_touched = 0
    n_frozen = 0
    T[goal] = 0.0
    state[goal] = TRIAL
    touched[n_touched] = goal
    n_touched += 1
    pool[0] = (np.int64(-1) << 32) | goal
    head[0] = 0
    top = 1  # pool slots ever used; then the free list
    free = -1
    live = 1
    cur = 0  # absolute index of the bucket being emptied
    while live > 0:
        r = cur % nb_
        e = head[r]
        if e < 0:
            cur += 1
            continue
        ent = pool[e]
        head[r] = ent >> 32
        c = ent & low
        pool[e] = (np.int64(free) << 32) | c
        free = e
        live -= 1
        if state[c] == FROZEN:  # a stale entry: the cell froze from a later push
            continue
        nxt = head[r]
        if nxt >= 0:  # the next cell's lines load while c's neighbours are updated
            nc = pool[nxt] & low
            _prefetch(T, nc - width)
            _prefetch(T, nc)
            _prefetch(T, nc + width)
            _prefetch(T, nc - 2 * width)
            _prefetch(T, nc + 2 * width)
            _prefetch(dist, nc - width)
            _prefetch(dist, nc)
            _prefetch(dist, nc + width)
            _prefetch(state, nc - width)
            _prefetch(state, nc)
            _prefetch(state, nc + width)
        state[c] = FROZEN
        n_frozen += 1
        if (n_frozen & (ABORT_CHECK - 1)) == 0 and abort[0] != 0:
            return ABORTED, n_touched, n_frozen
        if c == start:
            return REACHED, n_touched, n_frozen
        cy = c // width
        cx = c - cy * width
        for k in range(4):  # METHOD §5 update of the four neighbours, as in _march (inlined
            # by hand: a shared inline helper made both loops 20-30 % slower)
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
            if state[nbr] == FROZEN:
                continue
            f = _speed(dist, nbr, g)
            if f <= 0.0:
                continue
            ax = np.inf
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
            p = 1.0 / f
            if a2 < np.inf and p > a2 - a1:
                t = 0.5 * (a1 + a2 + math.sqrt(2.0 * p * p - (a2 - a1) ** 2))  # §5 update
            else:
                t = a1 + p
            if t < T[nbr]:
                if state[nbr] == FAR:
                    state[nbr] = TRIAL
                    touched[n_touched] = nbr
                    n_touched += 1
                T[nbr] = t
                b = np.int64(t * inv_w)
                if b < cur:  # cannot be earlier than the bucket being emptied
                    b = cur
                if free >= 0:
                    e = free
                    free = pool[e] >> 32
                elif top < cap:
                    e = top
                    top += 1
                else:
                    return RETRY, n_touched, n_frozen
                rb = b % nb_
                pool[e] = (np.int64(head[rb]) << 32) | nbr
                head[rb] = e
                live += 1
    return (UNREACHABLE if start >= 0 else REACHED), n_touched, n_frozen


def _bucket_ring(ws: Workspace, dist: np.ndarray, g: float) -> np.ndarray | None:
    """The ring of bucket heads for speed gain g on this distance map (its size from the
    largest 1/F, i.e. the smallest positive D, found once per map); None beyond MAX_RING."""
    if ws._dmin_of is not dist:
        ws._dmin = float(_min_positive(dist.reshape(-1)))
        ws._dmin_of = dist
    f_min = min(1.0, ws._dmin * g) if math.isfinite(ws._dmin) else 1.0
    span = int(math.ceil((1.0 / f_min) / BUCKET_W)) + 3 if f_min > 0 else 3  # 3: no speed
    if span > MAX_RING:  # the heap marches instead: no ring (it was allocated all the same,
        # kept, and for a fixed_m d_ref of 1e10 m a MemoryError, "internal", at every λ = 0)
        return None
    if ws._ring.shape[0] < span:
        ws._ring = np.empty(span, dtype=np.int64)
    return ws._ring[:span]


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
    if lam == 0.0 or start < 0:  # no heuristic (H needs a target): plain FM
        status = RETRY
        ring = _bucket_ring(ws, dist, float(g))
        if ring is not None:
            status, n_touched, n_frozen = _march_buckets(dist.reshape(-1), h, w, float(g),
                                                         goal, start, ws.T, ws.state,
                                                         ws.heap, ring, ws.touched, ws.abort)
        if status == RETRY:  # the pool is the heap's array; a tiny one (tests): the heap
            ws.n_touched = n_touched if ring is not None else 0
            ws.reset()
            status, n_touched, n_frozen = _march(dist.reshape(-1), h, w, float(g), goal, start,
                                                 0.0, ws.T, ws.state, ws.heap, ws.bits,
                                                 ws.touched, ws.abort)
    else:
        status, n_touched, n_frozen = _march(dist.reshape(-1), h, w, float(g), goal, start,
                                             float(lam), ws.T, ws.state, ws.heap, ws.bits,
                                             ws.touched, ws.abort)
    ws.n_touched = n_touched
    return MarchResult(int(status), int(n_touched), int(n_frozen),
                       (time.perf_counter() - t0) * 1e3)


def warm_up() -> None:
    """Compile (or load from numba's cache) both marchers once per process, on a tiny map."""
    d = np.ones((4, 4))
    d[0, 0] = 0.0
    ws = Workspace(4, 4)
    march(ws, d, 0.5, (3, 3), (1, 1), 1.0)  # the heap (λ > 0)
    march(ws, d, 0.5, (3, 3), None, 0.0)  # the bucket queue (λ = 0, a full field)
    ws.reset()
