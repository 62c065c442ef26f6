"""Safe A* on the risk grid (paper §1.4, eq. 2): compiled core and a heapq reference.

Grid units: cells. 4-connected (up, right, down, left), Manhattan H. Cell n is entered only if
its risk R(n) is finite (C-space cells carry inf) and it lies in the map.

**[decision]** Two risk modes share one search:
- ``accumulated`` (default): entering n costs ``1 + R(n)``; G is the accumulated cost, F = G + H,
  and the returned path is optimal for that cost (H is admissible and consistent since every
  step costs >= 1).
- ``paper``: eq. 2 as written, ``F(n) = G(n) + H(n) + R(n)`` with G counting steps; R only
  steers the order of expansion, so the path is valid but not optimal for any stated cost.

The returned ``cost`` is the search's own G of the goal: the sum of 1 + R over every entered cell
(``accumulated``; the start cell is not counted) or the number of steps (``paper``).

The core is numba ``@njit(nogil=True, cache=True)`` in float64 (exact sums). It is compiled for
its one signature when this module is imported (or loaded from numba's cache), so a first plan
in a worker thread never compiles while holding the GIL. Ties in F are broken towards the larger
G (deeper node), which cuts expansions on open floor without changing the optimum.
"""

from __future__ import annotations

import heapq
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

MODE_ACCUMULATED = 0
MODE_PAPER = 1
MODES = {"accumulated": MODE_ACCUMULATED, "paper": MODE_PAPER}

# Neighbour order of paper §1.4: up (+y), right (+x), down (-y), left (-x); the direction index
# d (0..3) is stored per cell to walk the path back from the goal.


@dataclass(frozen=True)
class SearchResult:
    """A* output in cells. ``path`` is empty when the goal is unreachable."""

    path: np.ndarray  # int64 [N, 2] of (i, j), start first, goal last
    cost: float  # G of the goal (see module docstring); inf when unreachable
    expanded: int  # nodes taken off the open list and closed

    @property
    def found(self) -> bool:
        return bool(self.path.shape[0] > 0)


# --------------------------------------------------------------------------- compiled core
#
# Open list: a bucketed priority queue that pops in exactly the order of one global heap on
# (F ascending, G descending). Bucket id = int(F * _INV_WIDTH), a monotone function of F, so an
# entry in a later bucket never comes before one in an earlier bucket:
# - the active bucket ``cur`` (and any entry whose id <= cur, e.g. paper mode's F going down)
#   lives in a small 4-ary heap ordered by (F, -G);
# - ids cur+1 .. cur+_N_SLOTS-1 are unsorted singly linked lists in an entry pool (O(1) push);
# - ids further out go to a 4-ary overflow heap, moved into the slots as ``cur`` advances.
# With a Manhattan H most pushes land a few buckets ahead, so they never see a heap, and the
# active heap stays tens to hundreds of entries (a single global heap had 8 000-380 000).
#
# The search runs in one GIL-free call that never allocates: when an array is about to fill it
# saves its scalars in ``st`` and returns _GROW; the wrapper enlarges the array (also GIL-free)
# and calls again to resume. Arrays are never reassigned or passed to helpers inside the hot
# loop, because each such use costs numba an atomic reference-count update (profiled: that was
# 59 % of the run time of a helper-based version).

_INV_WIDTH = 64.0  # buckets per unit of F (entering a free cell costs >= 1)
_N_SLOTS = 4096  # bucket ring size: F up to 64 above the active bucket before the overflow heap

_DONE = 0
_GROW = 1

# st[] slots (int64)
_S_HSIZE, _S_OSIZE, _S_PUSED, _S_PFREE, _S_CUR, _S_PENDING, _S_EXPANDED, _S_FOUND, _S_NEED_H, \
    _S_STARTED = range(10)


@njit("int64(float64[::1], int64, int64, int64, int64, int64, int64, int64, float64, int64, "
      "float64[::1], int8[::1], uint8[::1], float64[::1], float64[::1], int64[::1], "
      "float64[::1], float64[::1], int64[::1], int64[::1], int64[::1], "
      "float64[::1], float64[::1], int64[::1], int64[::1])", nogil=True, cache=True)
def _search(flat: np.ndarray, nx: int, ny: int, si: int, sj: int, gi: int, gj: int, mode: int, invw: float,
            nslots: int, g: np.ndarray, came: np.ndarray, closed: np.ndarray, hf: np.ndarray, hg: np.ndarray,
            hn: np.ndarray, pf: np.ndarray, pg: np.ndarray, pn: np.ndarray, pnext: np.ndarray, head: np.ndarray,
            of: np.ndarray, og: np.ndarray, on: np.ndarray, st: np.ndarray) -> int:
    """Resumable A* over ``flat`` (risk, row-major [ny, nx]); returns _DONE or _GROW (see above)."""
    hcap = hf.shape[0]
    pcap = pf.shape[0]
    ocap = of.shape[0]
    goal = gj * nx + gi
    if st[_S_STARTED] == 0:
        for k in range(nx * ny):
            g[k] = np.inf
            closed[k] = 0
        for k in range(nslots):
            head[k] = -1
        h0 = float(abs(si - gi) + abs(sj - gj))
        g[sj * nx + si] = 0.0
        hf[0] = h0
        hg[0] = 0.0
        hn[0] = (sj << 32) | si
        st[_S_HSIZE] = 1
        st[_S_OSIZE] = 0
        st[_S_PUSED] = 0
        st[_S_PFREE] = -1
        st[_S_CUR] = np.int64(h0 * invw)
        st[_S_PENDING] = 0
        st[_S_EXPANDED] = 0
        st[_S_FOUND] = 0
        st[_S_STARTED] = 1
    hsize = st[_S_HSIZE]
    osize = st[_S_OSIZE]
    pused = st[_S_PUSED]
    pfree = st[_S_PFREE]
    cur = st[_S_CUR]
    pending = st[_S_PENDING]
    expanded = st[_S_EXPANDED]
    status = _DONE
    while True:
        if hsize == 0:
            # Active bucket used up: advance to the next non-empty one.
            if pending == 0:
                k = cur + 1
                while k < cur + nslots and head[k % nslots] < 0:
                    k += 1
                if k == cur + nslots:
                    if osize == 0:
                        break  # open list empty: unreachable
                    k = int(of[0] * invw)  # truncates like np.int64() (k is int64 in the kernel)
                cur = k
                pending = 1
            # Overflow entries now within the ring go to their slots.
            while osize > 0 and np.int64(of[0] * invw) < cur + nslots:
                if pfree < 0 and pused >= pcap:
                    status = _GROW
                    break
                f0 = of[0]
                g0 = og[0]
                n0 = on[0]
                osize -= 1
                if osize > 0:  # 4-ary heap pop: sift the last entry down from the root
                    lf = of[osize]
                    lg = og[osize]
                    ln = on[osize]
                    pos = 0
                    while True:
                        c = 4 * pos + 1
                        if c >= osize:
                            break
                        b = c
                        bf = of[c]
                        bg = og[c]
                        e = min(c + 4, osize)
                        for q in range(c + 1, e):
                            if of[q] < bf or (of[q] == bf and og[q] > bg):
                                b = q
                                bf = of[q]
                                bg = og[q]
                        if bf < lf or (bf == lf and bg > lg):
                            of[pos] = bf
                            og[pos] = bg
                            on[pos] = on[b]
                            pos = b
                        else:
                            break
                    of[pos] = lf
                    og[pos] = lg
                    on[pos] = ln
                s = np.int64(f0 * invw) % nslots
                if pfree >= 0:
                    e = pfree
                    pfree = pnext[e]
                else:
                    e = pused
                    pused += 1
                pf[e] = f0
                pg[e] = g0
                pn[e] = n0
                pnext[e] = head[s]
                head[s] = e
            if status == _GROW:
                break
            s = cur % nslots
            length = 0
            e = head[s]
            while e >= 0:
                length += 1
                e = pnext[e]
            if length > hcap:
                st[_S_NEED_H] = length
                status = _GROW
                break
            e = head[s]
            head[s] = -1
            while e >= 0:  # 4-ary heap push of each entry of the bucket
                f0 = pf[e]
                g0 = pg[e]
                pos = hsize
                while pos > 0:
                    parent = (pos - 1) >> 2
                    if f0 < hf[parent] or (f0 == hf[parent] and g0 > hg[parent]):
                        hf[pos] = hf[parent]
                        hg[pos] = hg[parent]
                        hn[pos] = hn[parent]
                        pos = parent
                    else:
                        break
                hf[pos] = f0
                hg[pos] = g0
                hn[pos] = pn[e]
                hsize += 1
                nxt = pnext[e]
                pnext[e] = pfree
                pfree = e
                e = nxt
            pending = 0
            continue
        # Room for the up to 4 pushes of this expansion (the free list may hold fewer).
        if hsize + 4 > hcap or pused + 4 > pcap or osize + 4 > ocap:
            st[_S_NEED_H] = 4
            status = _GROW
            break
        packed = hn[0]
        gnode = hg[0]
        hsize -= 1
        if hsize > 0:  # 4-ary heap pop
            lf = hf[hsize]
            lg = hg[hsize]
            ln = hn[hsize]
            pos = 0
            while True:
                c = 4 * pos + 1
                if c >= hsize:
                    break
                b = c
                bf = hf[c]
                bg = hg[c]
                e = min(c + 4, hsize)
                for q in range(c + 1, e):
                    if hf[q] < bf or (hf[q] == bf and hg[q] > bg):
                        b = q
                        bf = hf[q]
                        bg = hg[q]
                if bf < lf or (bf == lf and bg > lg):
                    hf[pos] = bf
                    hg[pos] = bg
                    hn[pos] = hn[b]
                    pos = b
                else:
                    break
            hf[pos] = lf
            hg[pos] = lg
            hn[pos] = ln
        ci = packed & 0xFFFFFFFF
        cj = packed >> 32
        node = cj * nx + ci
        if closed[node] or gnode > g[node]:
            continue  # stale entry (lazy deletion)
        closed[node] = 1
        expanded += 1
        if node == goal:
            st[_S_FOUND] = 1
            break
        for d in range(4):
            if d == 0:
                if cj + 1 >= ny:
                    continue
                ni = ci
                nj = cj + 1
                nb = node + nx
            elif d == 1:
                if ci + 1 >= nx:
                    continue
                ni = ci + 1
                nj = cj
                nb = node + 1
            elif d == 2:
                if cj == 0:
                    continue
                ni = ci
                nj = cj - 1
                nb = node - nx
            else:
                if ci == 0:
                    continue
                ni = ci - 1
                nj = cj
                nb = node - 1
            if closed[nb]:
                continue
            r = flat[nb]
            if r == np.inf:
                continue
            h = float(abs(ni - gi) + abs(nj - gj))
            if mode == 0:
                gn = gnode + 1.0 + r
                fn = gn + h
            else:
                gn = gnode + 1.0
                fn = gn + h + r
            if gn < g[nb]:
                g[nb] = gn
                came[nb] = d
                pk = (nj << 32) | ni
                bid = np.int64(fn * invw)
                if bid <= cur:  # active bucket: 4-ary heap push
                    pos = hsize
                    while pos > 0:
                        parent = (pos - 1) >> 2
                        if fn < hf[parent] or (fn == hf[parent] and gn > hg[parent]):
                            hf[pos] = hf[parent]
                            hg[pos] = hg[parent]
                            hn[pos] = hn[parent]
                            pos = parent
                        else:
                            break
                    hf[pos] = fn
                    hg[pos] = gn
                    hn[pos] = pk
                    hsize += 1
                elif bid < cur + nslots:  # a later bucket: O(1) push onto its list
                    s = bid % nslots
                    if pfree >= 0:
                        e = pfree
                        pfree = pnext[e]
                    else:
                        e = pused
                        pused += 1
                    pf[e] = fn
                    pg[e] = gn
                    pn[e] = pk
                    pnext[e] = head[s]
                    head[s] = e
                else:  # beyond the ring: overflow heap push
                    pos = osize
                    while pos > 0:
                        parent = (pos - 1) >> 2
                        if fn < of[parent] or (fn == of[parent] and gn > og[parent]):
                            of[pos] = of[parent]
                            og[pos] = og[parent]
                            on[pos] = on[parent]
                            pos = parent
                        else:
                            break
                    of[pos] = fn
                    og[pos] = gn
                    on[pos] = pk
                    osize += 1
    st[_S_HSIZE] = hsize
    st[_S_OSIZE] = osize
    st[_S_PUSED] = pused
    st[_S_PFREE] = pfree
    st[_S_CUR] = cur
    st[_S_PENDING] = pending
    st[_S_EXPANDED] = expanded
    return status


@njit("Tuple((int64[:, ::1], float64))(float64[::1], int8[::1], int64, int64, int64, int64, int64)",
      nogil=True, cache=True)
def _trace_path(g: np.ndarray, came: np.ndarray, nx: int, si: int, sj: int, gi: int, gj: int) -> tuple[np.ndarray, float]:
    """Walk ``came`` back from the goal; returns the path (i, j) start first and G of the goal."""
    start = sj * nx + si
    goal = gj * nx + gi
    length = 1
    node = goal
    while node != start:
        d = came[node]
        if d == 0:
            node -= nx
        elif d == 1:
            node -= 1
        elif d == 2:
            node += nx
        else:
            node += 1
        length += 1
    path = np.empty((length, 2), dtype=np.int64)
    node = goal
    k = length - 1
    while True:
        path[k, 0] = node % nx
        path[k, 1] = node // nx
        if node == start:
            break
        d = came[node]
        if d == 0:
            node -= nx
        elif d == 1:
            node -= 1
        elif d == 2:
            node += nx
        else:
            node += 1
        k -= 1
    return path, g[goal]


@njit("float64[::1](float64[::1], int64, int64)", nogil=True, cache=True)
def _grown_f8(a: np.ndarray, used: int, cap: int) -> np.ndarray:
    out = np.empty(cap, dtype=np.float64)
    out[:used] = a[:used]
    return out


@njit("int64[::1](int64[::1], int64, int64)", nogil=True, cache=True)
def _grown_i8(a: np.ndarray, used: int, cap: int) -> np.ndarray:
    out = np.empty(cap, dtype=np.int64)
    out[:used] = a[:used]
    return out


class _Workspace:
    """Per-search scratch arrays, reused across searches so that a plan does not page-fault in
    fresh grid-sized arrays every time (g alone is 32 MB at 2000², 128 MB at 4000²)."""

    def __init__(self, heap_cap: int = 4096, pool_cap: int = 16384, overflow_cap: int = 256):
        self.cells = 0
        self.g = np.empty(0, dtype=np.float64)
        self.came = np.empty(0, dtype=np.int8)
        self.closed = np.empty(0, dtype=np.uint8)
        self.hf = np.empty(heap_cap, dtype=np.float64)
        self.hg = np.empty(heap_cap, dtype=np.float64)
        self.hn = np.empty(heap_cap, dtype=np.int64)
        self.pf = np.empty(pool_cap, dtype=np.float64)
        self.pg = np.empty(pool_cap, dtype=np.float64)
        self.pn = np.empty(pool_cap, dtype=np.int64)
        self.pnext = np.empty(pool_cap, dtype=np.int64)
        self.head = np.empty(_N_SLOTS, dtype=np.int64)
        self.of = np.empty(overflow_cap, dtype=np.float64)
        self.og = np.empty(overflow_cap, dtype=np.float64)
        self.on = np.empty(overflow_cap, dtype=np.int64)
        self.st = np.zeros(10, dtype=np.int64)

    def fit(self, cells: int) -> None:
        if cells > self.cells:
            # np.empty maps memory without touching it; the search fills it (GIL released).
            self.g = np.empty(cells, dtype=np.float64)
            self.came = np.empty(cells, dtype=np.int8)
            self.closed = np.empty(cells, dtype=np.uint8)
            self.cells = cells

    def grow(self) -> None:
        """Enlarge whichever queue array the search said is (nearly) full."""
        st = self.st
        hsize, osize, pused = int(st[_S_HSIZE]), int(st[_S_OSIZE]), int(st[_S_PUSED])
        need = hsize + max(4, int(st[_S_NEED_H]))
        if need > self.hf.shape[0]:
            cap = max(2 * self.hf.shape[0], need)
            self.hf = _grown_f8(self.hf, hsize, cap)
            self.hg = _grown_f8(self.hg, hsize, cap)
            self.hn = _grown_i8(self.hn, hsize, cap)
        if pused + 4 > self.pf.shape[0]:
            cap = 2 * self.pf.shape[0]
            self.pf = _grown_f8(self.pf, pused, cap)
            self.pg = _grown_f8(self.pg, pused, cap)
            self.pn = _grown_i8(self.pn, pused, cap)
            self.pnext = _grown_i8(self.pnext, pused, cap)
        if osize + 4 > self.of.shape[0]:
            cap = 2 * self.of.shape[0]
            self.of = _grown_f8(self.of, osize, cap)
            self.og = _grown_f8(self.og, osize, cap)
            self.on = _grown_i8(self.on, osize, cap)


class _WorkspacePool:
    """Workspaces handed out one per running search (thread-safe); at most ``keep`` are kept
    idle, so memory is bounded by the number of concurrent searches."""

    def __init__(self, keep: int = 2):
        self._lock = threading.Lock()
        self._idle: list[_Workspace] = []
        self._keep = keep

    def acquire(self) -> _Workspace:
        with self._lock:
            return self._idle.pop() if self._idle else _Workspace()

    def release(self, ws: _Workspace) -> None:
        with self._lock:
            if len(self._idle) < self._keep:
                self._idle.append(ws)

    def clear(self) -> None:
        with self._lock:
            self._idle.clear()


_pool = _WorkspacePool()


def release_workspaces() -> None:
    """Free the cached search arrays (about 13 bytes per map cell per idle workspace)."""
    _pool.clear()


def astar_core(risk: np.ndarray, si: int, sj: int, gi: int, gj: int, mode: int, *,
               workspace: _Workspace | None = None,
               search: Callable[..., int] | None = None) -> tuple[np.ndarray, float, int]:
    """A* on ``risk`` float64 [ny, nx] C-contiguous (inf = never entered); returns
    (path, cost, expanded).

    Every step runs in compiled code with the GIL released (the Python glue between the calls is
    microseconds). The caller checks that start and goal are in the map and enterable.
    ``workspace`` / ``search`` are for tests and the benchmark (a given workspace, e.g. with tiny
    capacities to exercise the resume path; a variant of ``_search`` compiled without nogil).
    """
    ny, nx = risk.shape
    flat = risk.reshape(-1)
    search = _search if search is None else search
    ws = _pool.acquire() if workspace is None else workspace
    try:
        ws.fit(nx * ny)
        ws.st[:] = 0
        args = (flat, nx, ny, si, sj, gi, gj, mode, _INV_WIDTH, _N_SLOTS)
        while search(*args, ws.g, ws.came, ws.closed, ws.hf, ws.hg, ws.hn, ws.pf, ws.pg, ws.pn,
                      ws.pnext, ws.head, ws.of, ws.og, ws.on, ws.st) == _GROW:
            ws.grow()
        expanded = int(ws.st[_S_EXPANDED])
        if not ws.st[_S_FOUND]:
            return np.empty((0, 2), dtype=np.int64), np.inf, expanded
        path, cost = _trace_path(ws.g, ws.came, nx, si, sj, gi, gj)
        return path, cost, expanded
    finally:
        if workspace is None:
            _pool.release(ws)


def astar(risk: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
          mode: str = "accumulated") -> SearchResult:
    """Compiled safe A* from cell ``start`` (i, j) to ``goal`` (i, j) on ``risk`` [ny, nx].

    Releases the GIL for the whole search. Start and goal must be in the map with finite risk
    (the :class:`GlobalPlanner` checks that and raises the specific errors).
    """
    r = np.ascontiguousarray(risk, dtype=np.float64)
    path, cost, expanded = astar_core(r, int(start[0]), int(start[1]), int(goal[0]), int(goal[1]),
                                      MODES[mode])
    return SearchResult(path=path, cost=float(cost), expanded=int(expanded))


def astar_reference(risk: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
                    mode: str = "accumulated") -> SearchResult:
    """Plain-Python heapq A* with the same semantics: the test reference and the bench baseline.

    Holds the GIL; never use it in the runtime.
    """
    ny, nx = risk.shape
    flat = np.ascontiguousarray(risk, dtype=np.float64).ravel().tolist()
    paper = MODES[mode] == MODE_PAPER
    si, sj = int(start[0]), int(start[1])
    gi, gj = int(goal[0]), int(goal[1])
    s = sj * nx + si
    t = gj * nx + gi
    inf = float("inf")
    g = {s: 0.0}
    came: dict[int, int] = {}
    closed = set()
    heap = [(float(abs(si - gi) + abs(sj - gj)), -0.0, s)]
    expanded = 0
    while heap:
        _f, neg_g, node = heapq.heappop(heap)
        gnode = -neg_g
        if node in closed or gnode > g.get(node, inf):
            continue
        closed.add(node)
        expanded += 1
        if node == t:
            break
        ci, cj = node % nx, node // nx
        for ni, nj in ((ci, cj + 1), (ci + 1, cj), (ci, cj - 1), (ci - 1, cj)):
            if ni < 0 or ni >= nx or nj < 0 or nj >= ny:
                continue
            nb = nj * nx + ni
            if nb in closed:
                continue
            r = flat[nb]
            if r == inf:
                continue
            h = abs(ni - gi) + abs(nj - gj)
            if paper:
                gn = gnode + 1.0
                fn = gn + h + r
            else:
                gn = gnode + 1.0 + r
                fn = gn + h
            if gn < g.get(nb, inf):
                g[nb] = gn
                came[nb] = node
                heapq.heappush(heap, (fn, -gn, nb))
    if t not in closed:
        return SearchResult(np.empty((0, 2), dtype=np.int64), inf, expanded)
    cells = [t]
    while cells[-1] != s:
        cells.append(came[cells[-1]])
    cells.reverse()
    path = np.array([(c % nx, c // nx) for c in cells], dtype=np.int64)
    return SearchResult(path=path, cost=g[t], expanded=expanded)
