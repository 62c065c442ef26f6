"""Exact clearance of the true static world on a lattice, solvability and the optimal path.

The *true static world* is what the robot can hit and what does not move: the map's obstacle
cells (full squares; unknown cells count as obstacles, as in the simulator) plus the scenario's
unknown boxes and circles. :class:`StaticField` holds, for every point of a regular lattice, the
exact Euclidean distance (m) from the point to that world (capped at ``r_max``):

- map squares: a separable pass in the style of Felzenszwalb & Huttenlocher, exact for squares:
  per map row the clamped horizontal distance to the nearest obstacle cell, then per lattice
  point the minimum of ``ay^2 + gx^2`` over the map rows within ``r_max``;
- boxes and circles: analytic point-to-shape distance over each shape's window.

**Solvability** (:meth:`StaticField.connected`): a disk of radius ``R`` can move from start to
goal if the lattice points with distance >= ``R`` connect them 4-connected. The check runs on a
lattice of half the map resolution (0.025 m at 0.05 m maps) with ``R = robot.radius + 0.03 m``
(:data:`CHECK_MARGIN`): the distance is 1-Lipschitz, so along a 4-connected step of length
``s = 0.025`` it dips at most ``s / 2 = 0.0125`` m below its value at the lattice points; the
chained segments therefore keep at least 0.0175 m between the true disk and every obstacle,
and the robot has a few centimetres to spare for not following a line exactly. A passage of
the narrowest width the families build, ``2 (radius + 0.05)``, leaves a 0.04 m band of centres at
distance >= R, wider than the lattice step along any direction (0.025 axis-aligned, 0.035
diagonal), so such a passage is never lost to lattice alignment.

**Optimal path** (:meth:`StaticField.shortest_path`): on a lattice at the map resolution with
``R = robot.radius`` (the disk may touch): 8-connected A* (a diagonal step needs both of its
orthogonal neighbours free), then string pulling over the A* path's nodes with exact
supercover line of sight on the lattice (greedy, then each corner moved to the best node
between its neighbours), with the true start and goal in place of their cells' centres. It is a
near-any-angle shortest path: round a corner it cuts between lattice nodes (within 2 % of the
exact tangent-and-arc length in the tests),
a pulled segment may pass within ``spacing / sqrt(2)`` of a blocked centre (a few cm shorter),
and where the 8-connected search picked another way round an obstacle than the any-angle
optimum it keeps that way (at most the 8-connected detour, <= 8 %).
Units: metres, map frame.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from agv_runtime.planning.grid_map import GridMap

CHECK_MARGIN = 0.03  # m added to robot.radius for the solvability check (see the module docstring)
_INF = np.inf


@njit(cache=True, nogil=True)
def _map_distance(mask, res, ox, oy, lx0, ly0, sp, nxl, nyl, rmax):  # pragma: no cover - compiled
    ny, nx = mask.shape
    h = 0.5 * res
    gx = np.full((ny, nxl), _INF)
    prev = np.empty(nx, np.int64)
    nxt = np.empty(nx, np.int64)
    for jm in range(ny):
        last = -1
        any_occ = False
        for im in range(nx):
            if mask[jm, im]:
                last = im
                any_occ = True
            prev[im] = last
        if not any_occ:
            continue
        last = -1
        for im in range(nx - 1, -1, -1):
            if mask[jm, im]:
                last = im
            nxt[im] = last
        for i in range(nxl):
            x = lx0 + (i + 0.5) * sp
            im = int(math.floor((x - ox) / res))
            lo = -1
            hi = -1
            if im < 0:
                hi = nxt[0]
            elif im >= nx:
                lo = prev[nx - 1]
            else:
                lo = prev[im]
                hi = nxt[im]
            best = _INF
            if lo >= 0:
                d = abs(x - (ox + (lo + 0.5) * res)) - h
                best = d if d > 0.0 else 0.0
            if hi >= 0:
                d = abs(x - (ox + (hi + 0.5) * res)) - h
                d = d if d > 0.0 else 0.0
                if d < best:
                    best = d
            gx[jm, i] = best
    r2max = rmax * rmax
    out = np.full((nyl, nxl), r2max)
    for j in range(nyl):
        y = ly0 + (j + 0.5) * sp
        j0 = int(math.floor((y - rmax - oy) / res)) - 1
        j1 = int(math.floor((y + rmax - oy) / res)) + 1
        if j0 < 0:
            j0 = 0
        if j1 > ny - 1:
            j1 = ny - 1
        for jm in range(j0, j1 + 1):
            ay = abs(y - (oy + (jm + 0.5) * res)) - h
            if ay < 0.0:
                ay = 0.0
            if ay >= rmax:
                continue
            ay2 = ay * ay
            for i in range(nxl):
                g = gx[jm, i]
                if g < rmax:
                    d2 = ay2 + g * g
                    if d2 < out[j, i]:
                        out[j, i] = d2
    return np.sqrt(out)


@njit(cache=True, nogil=True)
def _shape_distance(out, lx0, ly0, sp, boxes, circles, rmax):  # pragma: no cover - compiled
    nyl, nxl = out.shape
    for k in range(boxes.shape[0]):
        cx, cy, hw, hh, yaw = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3], boxes[k, 4]
        c, s = math.cos(yaw), math.sin(yaw)
        reach = math.hypot(hw, hh) + rmax
        i0 = max(0, int(math.floor((cx - reach - lx0) / sp)))
        i1 = min(nxl - 1, int(math.floor((cx + reach - lx0) / sp)))
        j0 = max(0, int(math.floor((cy - reach - ly0) / sp)))
        j1 = min(nyl - 1, int(math.floor((cy + reach - ly0) / sp)))
        for j in range(j0, j1 + 1):
            py = ly0 + (j + 0.5) * sp - cy
            for i in range(i0, i1 + 1):
                px = lx0 + (i + 0.5) * sp - cx
                lx = abs(c * px + s * py) - hw
                ly = abs(-s * px + c * py) - hh
                d = math.hypot(lx if lx > 0.0 else 0.0, ly if ly > 0.0 else 0.0)
                if d < out[j, i]:
                    out[j, i] = d
    for k in range(circles.shape[0]):
        cx, cy, r = circles[k, 0], circles[k, 1], circles[k, 2]
        reach = r + rmax
        i0 = max(0, int(math.floor((cx - reach - lx0) / sp)))
        i1 = min(nxl - 1, int(math.floor((cx + reach - lx0) / sp)))
        j0 = max(0, int(math.floor((cy - reach - ly0) / sp)))
        j1 = min(nyl - 1, int(math.floor((cy + reach - ly0) / sp)))
        for j in range(j0, j1 + 1):
            py = ly0 + (j + 0.5) * sp - cy
            for i in range(i0, i1 + 1):
                px = lx0 + (i + 0.5) * sp - cx
                d = math.hypot(px, py) - r
                if d < 0.0:
                    d = 0.0
                if d < out[j, i]:
                    out[j, i] = d


@njit(cache=True, nogil=True)
def _astar8(free, si, sj, gi, gj):  # pragma: no cover - compiled
    ny, nx = free.shape
    n = nx * ny
    g = np.full(n, _INF)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    s = sj * nx + si
    goal = gj * nx + gi
    g[s] = 0.0
    sq2 = math.sqrt(2.0)
    heap = [(0.0, s)]
    di = (1, -1, 0, 0, 1, 1, -1, -1)
    dj = (0, 0, 1, -1, 1, -1, 1, -1)
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == goal:
            break
        ui = u % nx
        uj = u // nx
        for k in range(8):
            vi = ui + di[k]
            vj = uj + dj[k]
            if vi < 0 or vi >= nx or vj < 0 or vj >= ny or not free[vj, vi]:
                continue
            if k >= 4:
                if not free[uj, vi] or not free[vj, ui]:
                    continue
                step = sq2
            else:
                step = 1.0
            v = vj * nx + vi
            if closed[v]:
                continue
            nd = g[u] + step
            if nd < g[v]:
                g[v] = nd
                parent[v] = u
                ax = abs(vi - gi)
                ay = abs(vj - gj)
                hcost = (ax + ay) + (sq2 - 2.0) * min(ax, ay)
                heapq.heappush(heap, (nd + hcost, v))
    if not closed[goal]:
        return np.zeros((0, 2), np.int64)
    count = 1
    u = goal
    while u != s:
        u = parent[u]
        count += 1
    path = np.empty((count, 2), np.int64)
    u = goal
    for k in range(count - 1, -1, -1):
        path[k, 0] = u % nx
        path[k, 1] = u // nx
        if k > 0:
            u = parent[u]
    return path


@njit(cache=True, nogil=True)
def _line_of_sight(free, ai, aj, bi, bj):  # pragma: no cover - compiled
    """Every lattice cell the segment between the centres of (ai, aj) and (bi, bj) touches is
    free (supercover: through a corner both side cells count)."""
    dx = float(bi - ai)
    dy = float(bj - aj)
    i = ai
    j = aj
    step_i = 1 if dx > 0 else -1
    step_j = 1 if dy > 0 else -1
    t_x = (0.5 / abs(dx)) if dx != 0 else _INF
    t_y = (0.5 / abs(dy)) if dy != 0 else _INF
    dt_x = (1.0 / abs(dx)) if dx != 0 else _INF
    dt_y = (1.0 / abs(dy)) if dy != 0 else _INF
    if not free[j, i]:
        return False
    while i != bi or j != bj:
        if abs(t_x - t_y) < 1e-12:
            if not free[j, i + step_i] or not free[j + step_j, i]:
                return False
            i += step_i
            j += step_j
            t_x += dt_x
            t_y += dt_y
        elif t_x < t_y:
            i += step_i
            t_x += dt_x
        else:
            j += step_j
            t_y += dt_y
        if i < 0 or j < 0 or i >= free.shape[1] or j >= free.shape[0] or not free[j, i]:
            return False
    return True


@njit(cache=True, nogil=True)
def _pull_string(free, path):  # pragma: no cover - compiled
    """A short polyline through a subsequence of ``path``'s nodes with line of sight along
    every segment: greedy string pulling (each corner is the last node the previous corner
    sees), then two sweeps that move every corner to the node between its neighbours that
    minimises the two segments' length while both keep their line of sight."""
    n = path.shape[0]
    idx = [0]
    a = 0
    for k in range(1, n):
        if not _line_of_sight(free, path[a, 0], path[a, 1], path[k, 0], path[k, 1]):
            a = k - 1
            idx.append(a)
    if idx[-1] != n - 1:
        idx.append(n - 1)
    for _ in range(2):
        for c in range(1, len(idx) - 1):
            p0 = idx[c - 1]
            p1 = idx[c + 1]
            best = idx[c]
            bx, by = path[best, 0], path[best, 1]
            best_len = (math.hypot(bx - path[p0, 0], by - path[p0, 1]) + math.hypot(path[p1, 0] - bx, path[p1, 1] - by))
            for q in range(p0 + 1, p1):
                qx, qy = path[q, 0], path[q, 1]
                length = math.hypot(qx - path[p0, 0], qy - path[p0, 1]) + math.hypot(path[p1, 0] - qx, path[p1, 1] - qy)
                if length < best_len - 1e-12:
                    if (_line_of_sight(free, path[p0, 0], path[p0, 1], qx, qy)
                            and _line_of_sight(free, qx, qy, path[p1, 0], path[p1, 1])):
                        best = q
                        best_len = length
            idx[c] = best
    out = np.empty((len(idx), 2), np.int64)
    for q in range(len(idx)):
        out[q] = path[idx[q]]
    return out


@dataclass(frozen=True)
class Lattice:
    """Points at ``(x0 + (i + 0.5) * spacing, y0 + (j + 0.5) * spacing)``, i < nx, j < ny (m)."""

    x0: float
    y0: float
    spacing: float
    nx: int
    ny: int

    def point(self, i, j):
        return self.x0 + (np.asarray(i) + 0.5) * self.spacing, self.y0 + (np.asarray(j) + 0.5) * self.spacing

    def index(self, x: float, y: float) -> tuple[int, int]:
        return int(math.floor((x - self.x0) / self.spacing)), int(math.floor((y - self.y0) / self.spacing))

    def inside(self, i: int, j: int) -> bool:
        return 0 <= i < self.nx and 0 <= j < self.ny


def box_rows(boxes) -> np.ndarray:
    """(K, 5) [cx, cy, half_w, half_h, yaw] of BoxObstacle-like objects."""
    return np.array([[b.center[0], b.center[1], 0.5 * b.size[0], 0.5 * b.size[1], b.yaw] for b in boxes],
                    dtype=np.float64).reshape(-1, 5)


def circle_rows(circles) -> np.ndarray:
    """(M, 3) [cx, cy, r] of CircleObstacle-like objects."""
    return np.array([[c.center[0], c.center[1], c.radius] for c in circles], dtype=np.float64).reshape(-1, 3)


class StaticField:
    """Exact distance (m, capped at ``r_max``) from each lattice point to the true static world:
    ``grid``'s obstacle cells (unknown cells included) plus ``boxes`` and ``circles``. The lattice
    covers the map's extent with ``spacing`` (m)."""

    def __init__(self, grid: GridMap, boxes=(), circles=(), spacing: float | None = None, r_max: float = 1.0):
        sp = float(spacing or grid.resolution)
        x0, x1, y0, y1 = grid.extent
        self.grid = grid
        self.r_max = float(r_max)
        self.lattice = Lattice(x0, y0, sp, int(round((x1 - x0) / sp)), int(round((y1 - y0) / sp)))
        L = self.lattice
        mask = np.ascontiguousarray(grid.obstacle_mask(True))
        dist = _map_distance(mask, float(grid.resolution), float(grid.origin_x), float(grid.origin_y),
                             L.x0, L.y0, L.spacing, L.nx, L.ny, self.r_max)
        _shape_distance(dist, L.x0, L.y0, L.spacing, box_rows(boxes), circle_rows(circles), self.r_max)
        self.distance = dist

    def free(self, radius: float) -> np.ndarray:
        """bool [ny, nx]: lattice points a disk of ``radius`` (m) centred there does not overlap."""
        if radius > self.r_max:
            raise ValueError(f"radius {radius} beyond the field's r_max {self.r_max}")
        return self.distance >= radius

    def connected(self, start_xy, goal_xy, radius: float) -> bool:
        """Is there a 4-connected chain of lattice points with distance >= ``radius`` from the
        lattice point holding ``start_xy`` to the one holding ``goal_xy``?"""
        free = self.free(radius)
        L = self.lattice
        si, sj = L.index(*start_xy)
        gi, gj = L.index(*goal_xy)
        if not (L.inside(si, sj) and L.inside(gi, gj)) or not free[sj, si] or not free[gj, gi]:
            return False
        labels, _ = ndimage.label(free)  # default structure: 4-connected
        return bool(labels[sj, si] == labels[gj, gi])

    def shortest_path(self, start_xy, goal_xy, radius: float) -> tuple[float, np.ndarray]:
        """(length in m, (K, 2) corner points in m) of the near-any-angle shortest path for a disk
        of ``radius`` from ``start_xy`` to ``goal_xy``; (inf, empty) when there is none."""
        free = self.free(radius)
        L = self.lattice
        si, sj = L.index(*start_xy)
        gi, gj = L.index(*goal_xy)
        if not (L.inside(si, sj) and L.inside(gi, gj)) or not free[sj, si] or not free[gj, gi]:
            return math.inf, np.zeros((0, 2))
        path = _astar8(free, si, sj, gi, gj)
        if path.shape[0] == 0:
            return math.inf, np.zeros((0, 2))
        corners = _pull_string(free, np.ascontiguousarray(path))
        # The true start and goal lie inside the first and last lattice cells: they replace
        # those cells' centres (a detour of up to a cell diagonal otherwise).
        corners = corners[1:-1]
        cx, cy = L.point(corners[:, 0], corners[:, 1])
        pts = np.vstack([[start_xy], np.stack([cx, cy], axis=1), [goal_xy]]).astype(np.float64)
        length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        return length, pts

    def distance_at(self, x: float, y: float) -> float:
        """The lattice value at the point holding (x, y) (m; 0 outside the lattice)."""
        i, j = self.lattice.index(x, y)
        return float(self.distance[j, i]) if self.lattice.inside(i, j) else 0.0
