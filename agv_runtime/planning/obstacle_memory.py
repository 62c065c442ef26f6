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
_NO_SKIP = np.zeros(0, dtype=np.bool_)
# At most this many cells are remembered at once (a full memory marks no new cell): 2 MiB of
# list, about 650 m^2 of unknown obstacles at 0.05 m cells.
MAX_CELLS = 1 << 18


@njit(nogil=True, cache=True)
def _list_add(slot: np.ndarray, cells: np.ndarray, count: int, idx: int) -> int:
    """Append linear cell ``idx`` to the occupied list (no-op when full); returns the new count."""
    if count < cells.shape[0]:
        slot[idx] = count
        cells[count] = idx
        count += 1
    return count


@njit(nogil=True, cache=True)
def _list_remove(slot: np.ndarray, cells: np.ndarray, count: int, idx: int) -> int:
    """Swap-remove linear cell ``idx`` from the occupied list; returns the new count."""
    k = slot[idx]
    if k < 0:
        return count
    last = cells[count - 1]
    cells[k] = last
    slot[last] = k
    slot[idx] = -1
    return count - 1


@njit(nogil=True, cache=True)
def _trace(evidence: np.ndarray, map_near: np.ndarray, ox: float, oy: float, angles: np.ndarray, ranges: np.ndarray,
           clear_to: np.ndarray, mark: np.ndarray, hit: int, miss: int, cap: int, occupied: int, slot: np.ndarray,
           cells: np.ndarray, count: int, since: np.ndarray, stamp: float) -> tuple[int, int]:
    """Clear along every ray up to ``clear_to[k]`` (cells, map grid units from the map origin),
    then add ``hit`` at the end cell of every beam with ``mark[k]``, keeping the list of occupied
    cells (``cells[:count]``, linear indices; ``slot`` per cell: its place in the list or -1) up
    to date. Returns (new count, cells that changed state). A full list marks no new cell."""
    ny, nx = evidence.shape
    changed = 0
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
                        ne = np.int64(0)
                    if e >= occupied and ne < occupied:
                        changed += 1
                        count = _list_remove(slot, cells, count, j * nx + i)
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
            ne = np.int64(cap)
        if e < occupied and ne >= occupied:
            if count >= cells.shape[0]:
                continue  # the list is full: the cell stays below the threshold
            changed += 1
            count = _list_add(slot, cells, count, j * nx + i)
            since[j, i] = stamp
        evidence[j, i] = ne
    return count, changed


@njit(nogil=True, cache=True)
def points_within(pts: np.ndarray, x: float, y: float, radius: float) -> np.ndarray:  # pragma: no cover - compiled
    """The rows of ``pts`` (N, 2, m) within ``radius`` (m) of (x, y), in order (a new array):
    (px - x)^2 + (py - y)^2 <= radius^2, as the numpy mask it replaces computes it."""
    n = pts.shape[0]
    r2 = radius * radius
    keep = np.empty(n, dtype=np.bool_)
    cnt = 0
    for p in range(n):
        dx = pts[p, 0] - x
        dy = pts[p, 1] - y
        k = dx * dx + dy * dy <= r2
        keep[p] = k
        cnt += k
    out = np.empty((cnt, 2))
    q = 0
    for p in range(n):
        if keep[p]:
            out[q, 0] = pts[p, 0]
            out[q, 1] = pts[p, 1]
            q += 1
    return out


@njit(nogil=True, cache=True)
def _scan_update(evidence: np.ndarray, map_near: np.ndarray, ox: float, oy: float, beam_angles: np.ndarray,
                 theta: float, ranges: np.ndarray, valid: np.ndarray, range_min: float, mark_range: float,
                 clear_stop: float, clear_invalid: bool, skip: np.ndarray, use_skip: bool, res: float, hit: int,
                 miss: int, cap: int, occupied: int, slot: np.ndarray, cells: np.ndarray,
                 count: int, since: np.ndarray, stamp: float) -> tuple[int, int]:  # pragma: no cover - compiled
    """One scan's per-beam set-up (what to clear, what to mark; map-frame angles, grid units),
    then :func:`_trace`. ``ranges`` (m) and ``beam_angles`` (rad, robot frame) per beam; ``skip``
    (bool per beam, used when ``use_skip``): beams that clear but do not mark. Same arithmetic as
    the numpy set-up it replaces, per element."""
    n = ranges.shape[0]
    angles = np.empty(n)
    r_cells = np.empty(n)
    clear_to = np.empty(n)
    mark = np.empty(n, dtype=np.bool_)
    for k in range(n):
        r = ranges[k]
        ok = valid[k] and r >= range_min
        if ok:
            c = min(r - clear_stop, mark_range)
        elif clear_invalid:
            c = mark_range
        else:
            c = 0.0
        mark[k] = ok and r < mark_range and not (use_skip and skip[k])
        angles[k] = beam_angles[k] + theta
        r_cells[k] = r / res
        clear_to[k] = c / res
    return _trace(evidence, map_near, ox, oy, angles, r_cells, clear_to, mark, hit, miss, cap, occupied, slot, cells,
                  count, since, stamp)


@njit(nogil=True, cache=True)
def _clear_box(evidence: np.ndarray, occupied: np.int8, slot: np.ndarray, cells: np.ndarray, count: int, i0: int, i1: int,
               j0: int, j1: int, ox: float, oy: float, res: float, x: float, y: float, r2: float) -> tuple[int, int]:
    """Zero every cell of the box whose centre is within sqrt(r2) of (x, y); returns (count,
    occupied cells removed)."""
    nx = evidence.shape[1]
    removed = 0
    for j in range(j0, j1 + 1):
        cy = oy + (j + 0.5) * res
        for i in range(i0, i1 + 1):
            cx = ox + (i + 0.5) * res
            if (cx - x) ** 2 + (cy - y) ** 2 <= r2:
                if evidence[j, i] >= occupied:
                    removed += 1
                    count = _list_remove(slot, cells, count, j * nx + i)
                evidence[j, i] = 0
    return count, removed


@njit(nogil=True, cache=True)
def _explains(evidence: np.ndarray, since: np.ndarray, occupied: int, before: float, reach: int, ox: float, oy: float,
              inv_res: float, xy: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """bool per point: a cell within ``reach`` cells (square) of the point's is occupied and
    became so no later than ``before`` (s)."""
    ny, nx = evidence.shape
    out = np.zeros(xy.shape[0], dtype=np.bool_)
    for q in range(xy.shape[0]):
        i = int(math.floor((xy[q, 0] - ox) * inv_res))
        j = int(math.floor((xy[q, 1] - oy) * inv_res))
        if not (0 <= i < nx and 0 <= j < ny):
            continue
        for jj in range(max(j - reach, 0), min(j + reach, ny - 1) + 1):
            for ii in range(max(i - reach, 0), min(i + reach, nx - 1) + 1):
                if evidence[jj, ii] >= occupied and since[jj, ii] <= before:
                    out[q] = True
                    break
            if out[q]:
                break
    return out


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
        # The occupied cells as a list of linear indices (j * width + i), kept by every update, so
        # queries cost what the memory holds, not what the map measures.
        self._slot = np.full(grid.height * grid.width, -1, dtype=np.int32)
        self._cells = np.zeros(min(grid.height * grid.width, MAX_CELLS), dtype=np.int64)
        self._count = 0
        # When each cell last became occupied (scan stamp, s), and the last update's stamp: how
        # long the memory has held a cell (see explains).
        self._since = np.zeros((grid.height, grid.width), dtype=np.float64)
        self._stamp = -math.inf
        self._xy_version = -1
        self._xy = _EMPTY_XY

    # ------------------------------------------------------------------ update
    def update(self, scan: Scan, pose: Pose2D, skip: Optional[np.ndarray] = None) -> int:
        """Mark and clear with one scan taken at ``pose``; ``skip`` (bool per beam): beams that
        clear but do not mark (returns of moving people). Returns the cells that changed state."""
        cfg, g = self.cfg, self.grid
        res = g.resolution
        ox = (pose.x - g.origin_x) / res
        oy = (pose.y - g.origin_y) / res
        skip_arr = _NO_SKIP if skip is None else np.asarray(skip, dtype=bool)
        self._count, changed = _scan_update(
            self.evidence, self.map_near, ox, oy, scan.angles, float(pose.theta), scan.ranges, scan.valid,
            float(scan.range_min), float(cfg.mark_range), float(cfg.clear_stop), bool(cfg.clear_invalid), skip_arr,
            skip is not None, float(res), int(cfg.hit), int(cfg.miss), int(cfg.max_evidence), int(cfg.occupied),
            self._slot, self._cells, self._count, self._since, float(scan.stamp))
        self._stamp = float(scan.stamp)
        if changed:
            self.version += 1
        return int(changed)

    def clear_disk(self, x: float, y: float, radius: float) -> int:
        """Forget every cell whose centre is within ``radius`` (m) of (x, y); returns how many
        occupied cells that removed (used for the cells a person stood on before being tracked)."""
        g = self.grid
        lo_i, lo_j = g.world_to_cell(x - radius, y - radius)
        hi_i, hi_j = g.world_to_cell(x + radius, y + radius)
        i0, j0 = max(int(lo_i), 0), max(int(lo_j), 0)
        i1, j1 = min(int(hi_i), g.width - 1), min(int(hi_j), g.height - 1)
        if i1 < i0 or j1 < j0:
            return 0
        self._count, removed = _clear_box(self.evidence, np.int8(self.cfg.occupied), self._slot, self._cells,
                                          self._count, i0, i1, j0, j1, g.origin_x, g.origin_y, g.resolution,
                                          float(x), float(y), float(radius) ** 2)
        if removed:
            self.version += 1
        return int(removed)

    # ------------------------------------------------------------------ queries
    def occupied_mask(self) -> np.ndarray:
        """bool [ny, nx]: cells the memory holds as obstacles (a new array)."""
        return self.evidence >= self.cfg.occupied

    def occupied_cells(self) -> np.ndarray:
        """(M, 2) int64 (i, j) of the occupied cells, sorted by (j, i): deterministic."""
        idx = np.sort(self._cells[:self._count])
        w = self.grid.width
        return np.stack([idx % w, idx // w], axis=1).astype(np.int64)

    def occupied_xy(self) -> np.ndarray:
        """(M, 2) centres (m, map frame) of the occupied cells, in :meth:`occupied_cells` order
        (cached until the memory changes; treat it as read-only)."""
        if self._xy_version != self.version:
            cells = self.occupied_cells()
            if cells.shape[0] == 0:
                self._xy = _EMPTY_XY
            else:
                x, y = self.grid.cell_to_world(cells[:, 0], cells[:, 1])
                self._xy = np.stack([x, y], axis=1)
            self._xy_version = self.version
        return self._xy

    def points_near(self, x: float, y: float, radius: float) -> np.ndarray:
        """(M, 2) centres (m, map frame) of occupied cells within ``radius`` of (x, y)."""
        pts = self.occupied_xy()
        if pts.shape[0] == 0:
            return _EMPTY_XY
        return points_within(pts, float(x), float(y), float(radius))

    def explained(self, points_xy: np.ndarray) -> np.ndarray:
        """bool (M,): the point lies in an occupied memory cell, however new (the tracker's
        explainer is :meth:`explains`, which asks for cells held a while)."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        i, j = self.grid.world_to_cell(pts[:, 0], pts[:, 1])
        inside = self.grid.in_bounds(i, j)
        out = np.zeros(pts.shape[0], dtype=bool)
        out[inside] = self.evidence[j[inside], i[inside]] >= self.cfg.occupied
        return out

    def explains(self, points_xy: np.ndarray) -> np.ndarray:
        """bool (M,): a cell the memory has held occupied for at least ``cfg.explain_age`` s up
        to its last update lies within ``cfg.explain_radius`` of the point's cell (rounded up to
        whole cells, a square). The tracker's cluster explainer (StaticExplainer protocol): a post
        seen for a while is static structure; a walker holds no cell that long, and the cells of
        a moving track are cleared. All False when explain_age is 0."""
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(pts.shape[0], dtype=bool)
        age = self.cfg.explain_age
        if age <= 0.0 or self._count == 0 or pts.shape[0] == 0:
            return out
        g = self.grid
        reach = int(math.ceil(self.cfg.explain_radius / g.resolution - 1e-9))
        return _explains(self.evidence, self._since, int(self.cfg.occupied), self._stamp - age, reach,
                         float(g.origin_x), float(g.origin_y), 1.0 / float(g.resolution),
                         np.ascontiguousarray(pts))

    @property
    def occupied_count(self) -> int:
        """How many cells the memory holds as obstacles (kept up to date by every update)."""
        return self._count
