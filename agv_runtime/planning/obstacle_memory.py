"""The obstacle memory: an evidence layer over the map, marked by returns and cleared by rays.

Nav2's obstacle layer in one map-sized overlay: every scan adds ``hit`` evidence to the cell of
each return and removes ``miss`` evidence from every cell its ray passes through before it, so an
obstacle seen once stays until the LiDAR sees through it, however long the robot looks away.
Cells near a map obstacle (``map_tolerance``) are the map's and are never marked; returns of
moving people (beams the tracker labels) clear but do not mark, so a walker leaves no trail.
All clears of a scan are applied before its marks, so a return is never erased by the grazing ray
of its neighbour beam.

Deterministic and pure in the sense the runtime needs: :meth:`ObstacleMemory.update` is a
function of the scan, the pose and the evidence so far (no clock). Frames: the pose and every
point are in the map frame (metres, REP-103); the scan is in the robot frame at that pose (beams
from the robot origin). Cells are the map's (i along x, j along y, arrays ``[j, i]``).
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from numba import njit

from agv_runtime.config.sections.planner_robust import MemoryConfig
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.risk import edt_squared
from agv_runtime.types import Pose2D, Scan

_EMPTY_XY = np.zeros((0, 2), dtype=np.float64)


@njit(nogil=True, cache=True)
def _trace(evidence, map_near, ox, oy, angles, ranges, clear_to, mark, hit, miss, cap, occupied, bbox):
    """Clear along every ray up to ``clear_to[k]`` (cells, map grid units from the map origin),
    then add ``hit`` at the end cell of every beam with ``mark[k]``. ``bbox`` [imin, imax, jmin,
    jmax] grows to cover every cell that became occupied. Returns (cells that became occupied,
    cells that stopped being occupied)."""
    ny, nx = evidence.shape
    up = 0
    down = 0
    n = angles.shape[0]
    for k in range(n):
        length = clear_to[k]
        if length <= 0.0:
            continue
        dx = math.cos(angles[k])
        dy = math.sin(angles[k])
        i = int(math.floor(ox))
        j = int(math.floor(oy))
        step_i = 1 if dx > 0.0 else -1
        step_j = 1 if dy > 0.0 else -1
        if dx != 0.0:
            next_x = (i + (1 if dx > 0.0 else 0) - ox) / dx
            delta_x = abs(1.0 / dx)
        else:
            next_x = math.inf
            delta_x = math.inf
        if dy != 0.0:
            next_y = (j + (1 if dy > 0.0 else 0) - oy) / dy
            delta_y = abs(1.0 / dy)
        else:
            next_y = math.inf
            delta_y = math.inf
        t = 0.0
        while t < length:
            if 0 <= i < nx and 0 <= j < ny:
                e = np.int64(evidence[j, i])
                if e > 0:
                    ne = e - miss
                    if ne < 0:
                        ne = 0
                    if e >= occupied and ne < occupied:
                        down += 1
                    evidence[j, i] = ne
            else:
                break
            if next_x < next_y:
                t = next_x
                next_x += delta_x
                i += step_i
            else:
                t = next_y
                next_y += delta_y
                j += step_j
    for k in range(n):
        if not mark[k]:
            continue
        ex = ox + ranges[k] * math.cos(angles[k])
        ey = oy + ranges[k] * math.sin(angles[k])
        i = int(math.floor(ex))
        j = int(math.floor(ey))
        if not (0 <= i < nx and 0 <= j < ny) or map_near[j, i]:
            continue
        e = np.int64(evidence[j, i])
        ne = e + hit
        if ne > cap:
            ne = cap
        if e < occupied and ne >= occupied:
            up += 1
            if i < bbox[0]:
                bbox[0] = i
            if i > bbox[1]:
                bbox[1] = i
            if j < bbox[2]:
                bbox[2] = j
            if j > bbox[3]:
                bbox[3] = j
        evidence[j, i] = ne
    return up, down


class ObstacleMemory:
    """Evidence per map cell (int8, 0..``max_evidence``); see the module docstring.

    ``version`` counts updates that changed the set of occupied cells, so a consumer (the
    replanner) can tell whether anything it planned around has changed.
    """

    def __init__(self, grid: GridMap, cfg: MemoryConfig, unknown_is_obstacle: bool = True):
        self.grid = grid
        self.cfg = cfg
        self.evidence = np.zeros((grid.height, grid.width), dtype=np.int8)
        res = grid.resolution
        mask = grid.obstacle_mask(unknown_is_obstacle)
        if mask.any():
            d = np.sqrt(edt_squared(np.ascontiguousarray(mask))) * res
            self.map_near = np.ascontiguousarray(d <= cfg.map_tolerance + 0.5 * res)
        else:
            self.map_near = np.zeros_like(mask)
        self.version = 0
        # Cells ever marked lie in this box [imin, imax, jmin, jmax] (empty while imin > imax).
        self._bbox = np.array([grid.width, -1, grid.height, -1], dtype=np.int64)
        self._count = 0

    # ------------------------------------------------------------------ update
    def update(self, scan: Scan, pose: Pose2D, skip: Optional[np.ndarray] = None) -> int:
        """Mark and clear with one scan taken at ``pose``; ``skip`` (bool per beam): beams that
        clear but do not mark (returns of moving people). Returns the cells that changed state."""
        cfg, g = self.cfg, self.grid
        res = g.resolution
        ok = scan.valid & (scan.ranges >= scan.range_min)
        r = scan.ranges
        in_range = ok & (r < cfg.mark_range)
        clear_m = np.where(ok, np.minimum(r - cfg.clear_stop, cfg.mark_range), 0.0)
        if cfg.clear_invalid:
            clear_m = np.where(~ok, cfg.mark_range, clear_m)
        mark = in_range if skip is None else in_range & ~np.asarray(skip, dtype=bool)
        angles = scan.angles + pose.theta
        ox = (pose.x - g.origin_x) / res
        oy = (pose.y - g.origin_y) / res
        up, down = _trace(self.evidence, self.map_near, ox, oy, angles, r / res, clear_m / res, mark,
                          int(cfg.hit), int(cfg.miss), int(cfg.max_evidence), int(cfg.occupied), self._bbox)
        self._count += up - down
        if up or down:
            self.version += 1
        return int(up + down)

    def clear_disk(self, x: float, y: float, radius: float) -> int:
        """Forget every cell whose centre is within ``radius`` (m) of (x, y); returns how many
        occupied cells that removed (used for the cells a person stood on before being tracked)."""
        g = self.grid
        i0, j0 = g.world_to_cell(x - radius, y - radius)
        i1, j1 = g.world_to_cell(x + radius, y + radius)
        i0, j0 = max(int(i0), 0), max(int(j0), 0)
        i1, j1 = min(int(i1), g.width - 1), min(int(j1), g.height - 1)
        if i1 < i0 or j1 < j0:
            return 0
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1))
        cx, cy = g.cell_to_world(ii, jj)
        inside = (cx - x) ** 2 + (cy - y) ** 2 <= radius * radius
        block = self.evidence[j0:j1 + 1, i0:i1 + 1]
        removed = int(np.count_nonzero(inside & (block >= self.cfg.occupied)))
        block[inside] = 0
        if removed:
            self.version += 1
            self._count -= removed
        return removed

    # ------------------------------------------------------------------ queries
    def occupied_mask(self) -> np.ndarray:
        """bool [ny, nx]: cells the memory holds as obstacles (a new array)."""
        return self.evidence >= self.cfg.occupied

    def occupied_cells(self) -> np.ndarray:
        """(M, 2) int64 (i, j) of the occupied cells, sorted by (j, i): deterministic."""
        imin, imax, jmin, jmax = (int(v) for v in self._bbox)
        if imin > imax:
            return np.zeros((0, 2), dtype=np.int64)
        block = self.evidence[jmin:jmax + 1, imin:imax + 1] >= self.cfg.occupied
        jj, ii = np.nonzero(block)
        return np.stack([ii + imin, jj + jmin], axis=1).astype(np.int64)

    def occupied_xy(self) -> np.ndarray:
        """(M, 2) centres (m, map frame) of the occupied cells, in :meth:`occupied_cells` order."""
        cells = self.occupied_cells()
        if cells.shape[0] == 0:
            return _EMPTY_XY
        x, y = self.grid.cell_to_world(cells[:, 0], cells[:, 1])
        return np.stack([x, y], axis=1)

    def points_near(self, x: float, y: float, radius: float) -> np.ndarray:
        """(M, 2) centres (m, map frame) of occupied cells within ``radius`` of (x, y)."""
        g = self.grid
        imin, imax, jmin, jmax = (int(v) for v in self._bbox)
        if imin > imax:
            return _EMPTY_XY
        i0, j0 = g.world_to_cell(x - radius, y - radius)
        i1, j1 = g.world_to_cell(x + radius, y + radius)
        i0, i1 = max(int(i0), imin), min(int(i1), imax)
        j0, j1 = max(int(j0), jmin), min(int(j1), jmax)
        if i1 < i0 or j1 < j0:
            return _EMPTY_XY
        jj, ii = np.nonzero(self.evidence[j0:j1 + 1, i0:i1 + 1] >= self.cfg.occupied)
        if ii.size == 0:
            return _EMPTY_XY
        px, py = g.cell_to_world(ii + i0, jj + j0)
        near = (px - x) ** 2 + (py - y) ** 2 <= radius * radius
        return np.stack([px[near], py[near]], axis=1)

    def explained(self, points_xy: np.ndarray) -> np.ndarray:
        """bool (M,): the point lies in an occupied memory cell (a static-structure explainer)."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        i, j = self.grid.world_to_cell(pts[:, 0], pts[:, 1])
        inside = self.grid.in_bounds(i, j)
        out = np.zeros(pts.shape[0], dtype=bool)
        out[inside] = self.evidence[j[inside], i[inside]] >= self.cfg.occupied
        return out

    @property
    def occupied_count(self) -> int:
        """How many cells the memory holds as obstacles (kept up to date by every update)."""
        return self._count
