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
        return self.path.shape[0] > 0


@njit(nogil=True, cache=True)
def _before(fa, ga, fb, gb):
    # Heap order: smaller F first; on equal F, larger G first.
    return fa < fb or (fa == fb and ga > gb)


@njit(nogil=True, cache=True)
def _sift_up(hf, hg, hn, pos):
    f = hf[pos]
    g = hg[pos]
    n = hn[pos]
    while pos > 0:
        parent = (pos - 1) >> 1
        if _before(f, g, hf[parent], hg[parent]):
            hf[pos] = hf[parent]
            hg[pos] = hg[parent]
            hn[pos] = hn[parent]
            pos = parent
        else:
            break
    hf[pos] = f
    hg[pos] = g
    hn[pos] = n


@njit(nogil=True, cache=True)
def _sift_down(hf, hg, hn, size):
    f = hf[0]
    g = hg[0]
    n = hn[0]
    pos = 0
    while True:
        c = 2 * pos + 1
        if c >= size:
            break
        if c + 1 < size and _before(hf[c + 1], hg[c + 1], hf[c], hg[c]):
            c += 1
        if _before(hf[c], hg[c], f, g):
            hf[pos] = hf[c]
            hg[pos] = hg[c]
            hn[pos] = hn[c]
            pos = c
        else:
            break
    hf[pos] = f
    hg[pos] = g
    hn[pos] = n


@njit("Tuple((int64[:, ::1], float64, int64))(float64[:, ::1], int64, int64, int64, int64, int64)",
      nogil=True, cache=True)
def astar_core(risk, si, sj, gi, gj, mode):
    """Compiled A*. ``risk`` float64 [ny, nx] (inf = never entered); returns (path, cost, expanded).

    The caller checks that start and goal are in the map and enterable.
    """
    ny, nx = risk.shape
    n_cells = nx * ny
    flat = risk.ravel()
    g = np.full(n_cells, np.inf)
    closed = np.zeros(n_cells, dtype=np.uint8)
    came = np.full(n_cells, -1, dtype=np.int8)  # direction index of the step that entered the cell
    cap = 4096
    hf = np.empty(cap, dtype=np.float64)
    hg = np.empty(cap, dtype=np.float64)
    hn = np.empty(cap, dtype=np.int64)
    start = sj * nx + si
    goal = gj * nx + gi
    g[start] = 0.0
    hf[0] = float(abs(si - gi) + abs(sj - gj))
    hg[0] = 0.0
    hn[0] = start
    size = 1
    expanded = 0
    found = False
    while size > 0:
        node = hn[0]
        gnode = hg[0]
        size -= 1
        if size > 0:
            hf[0] = hf[size]
            hg[0] = hg[size]
            hn[0] = hn[size]
            _sift_down(hf, hg, hn, size)
        if closed[node] or gnode > g[node]:
            continue  # stale entry (lazy deletion)
        closed[node] = 1
        expanded += 1
        if node == goal:
            found = True
            break
        ci = node % nx
        cj = node // nx
        for d in range(4):
            if d == 0:
                ni = ci
                nj = cj + 1
            elif d == 1:
                ni = ci + 1
                nj = cj
            elif d == 2:
                ni = ci
                nj = cj - 1
            else:
                ni = ci - 1
                nj = cj
            if ni < 0 or ni >= nx or nj < 0 or nj >= ny:
                continue
            nb = nj * nx + ni
            if closed[nb]:
                continue
            r = flat[nb]
            if r == np.inf:
                continue
            if mode == 0:
                gn = gnode + 1.0 + r
                fn = gn + float(abs(ni - gi) + abs(nj - gj))
            else:
                gn = gnode + 1.0
                fn = gn + float(abs(ni - gi) + abs(nj - gj)) + r
            if gn < g[nb]:
                g[nb] = gn
                came[nb] = d
                if size == cap:
                    cap *= 2
                    nf = np.empty(cap, dtype=np.float64)
                    ng = np.empty(cap, dtype=np.float64)
                    nn = np.empty(cap, dtype=np.int64)
                    nf[:size] = hf[:size]
                    ng[:size] = hg[:size]
                    nn[:size] = hn[:size]
                    hf = nf
                    hg = ng
                    hn = nn
                hf[size] = fn
                hg[size] = gn
                hn[size] = nb
                _sift_up(hf, hg, hn, size)
                size += 1
    if not found:
        return np.empty((0, 2), dtype=np.int64), np.inf, expanded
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
    return path, g[goal], expanded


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
