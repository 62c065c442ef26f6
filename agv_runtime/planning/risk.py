"""C-space and the risk grid of the safe A* (paper §1.2-1.3, eq. 1).

Everything here is in **cells** (the paper's grid units), not metres, except the config's
``robot_radius`` and ``risk_cutoff`` which are metres and converted with the map resolution.

- C-space (paper §1.2): a cell is an obstacle iff the Euclidean distance between its centre and
  the nearest obstacle cell centre is <= robot radius (a Euclidean dilation, not a square one).
- Risk (eq. 1): ``R = alpha / r^2`` with r the Euclidean distance in cells from the cell to the
  nearest C-space obstacle cell. **[decision]** r in cells; R of a C-space cell is ``inf`` (never
  entered); ``risk_cutoff`` (m, optional) sets R = 0 where r * resolution > cutoff. The area
  outside the map is not an obstacle (it is simply never entered by the search).

The distance transform is an exact squared Euclidean distance transform (Felzenszwalb &
Huttenlocher's lower envelope of parabolas) compiled with numba ``nogil=True``: it gives the same
distances as ``scipy.ndimage.distance_transform_edt`` (the tests check that against scipy), in one
compiled pass that releases the GIL, so a replan with extra obstacles in a worker thread does not
stall the control loop. Squared distances are integers, so the C-space test is exact.
"""

from __future__ import annotations

import threading
import time
import weakref
from dataclasses import dataclass
from typing import Optional

import numpy as np
import numpy.typing as npt
from numba import njit

from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.planning.grid_map import GridMap

_INF = np.inf


@dataclass(frozen=True, eq=False)
class RiskMap:
    """The C-space and risk of one map for one robot radius and planner config.

    Arrays are indexed ``[j, i]`` (row = y, column = x) like :class:`GridMap.occupancy`. They
    are shared between threads and cached: treat them as read-only (they are not flagged so,
    because the compiled cores take plain C-contiguous arrays).
    """

    cspace: np.ndarray  # bool [ny, nx]: True = C-space obstacle (within robot radius of an obstacle)
    risk: np.ndarray  # float64 [ny, nx]: alpha / r^2, inf in C-space, 0 beyond risk_cutoff
    distance: np.ndarray  # float32 [ny, nx]: r, cells to the nearest C-space cell (0 in it; inf if none)
    resolution: float  # metres per cell
    robot_radius: float  # metres
    alpha: float
    risk_cutoff: Optional[float]  # metres, or None
    build_ms: float  # wall time of the build, milliseconds

    @property
    def shape(self) -> tuple[int, int]:
        ny, nx = self.risk.shape
        return ny, nx


# --------------------------------------------------------------------------- compiled core


@njit(nogil=True, cache=True)
def _edt_sq_rows(f: np.ndarray, out: np.ndarray, v: np.ndarray, z: np.ndarray, n: int) -> None:
    """1-D squared EDT of ``f`` (length n, inf = no site) into ``out`` (lower envelope)."""
    k = -1
    for q in range(n):
        fq = f[q]
        if fq == _INF:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -_INF
            z[1] = _INF
            continue
        while True:
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k]:
                k -= 1
                if k < 0:
                    break
            else:
                break
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -_INF
            z[1] = _INF
        else:
            k += 1
            v[k] = q
            z[k] = s
            z[k + 1] = _INF
    if k < 0:
        for q in range(n):
            out[q] = _INF
        return
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        d = q - p
        out[q] = d * d + f[p]


@njit(nogil=True, cache=True)
def edt_squared(sites: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance (cells) from every cell to the nearest True cell of ``sites``.

    ``sites`` bool [ny, nx]. Returns float64 [ny, nx]; 0 on sites, inf when there is no site.
    Exact: the values are integers (as float64).
    """
    ny, nx = sites.shape
    col = np.empty((ny, nx), dtype=np.float64)
    # Pass 1 along y (per column), swept row by row so memory access stays contiguous.
    for i in range(nx):
        col[0, i] = 0.0 if sites[0, i] else _INF
    for j in range(1, ny):
        for i in range(nx):
            if sites[j, i]:
                col[j, i] = 0.0
            else:
                col[j, i] = col[j - 1, i] + 1.0
    for j in range(ny - 2, -1, -1):
        for i in range(nx):
            c = col[j + 1, i] + 1.0
            if c < col[j, i]:
                col[j, i] = c
    for j in range(ny):
        for i in range(nx):
            c = col[j, i]
            col[j, i] = c * c  # inf stays inf
    # Pass 2 along x (per row): lower envelope of parabolas.
    out = np.empty((ny, nx), dtype=np.float64)
    v = np.empty(nx, dtype=np.int64)
    z = np.empty(nx + 1, dtype=np.float64)
    for j in range(ny):
        _edt_sq_rows(col[j], out[j], v, z, nx)
    return out


@njit(nogil=True, cache=True)
def _obstacles(occupancy: np.ndarray, occupied_thresh: int, unknown_is_obstacle: bool,
               extra_i: np.ndarray, extra_j: np.ndarray) -> np.ndarray:
    ny, nx = occupancy.shape
    obs = np.empty((ny, nx), dtype=np.bool_)
    for j in range(ny):
        for i in range(nx):
            o = occupancy[j, i]
            obs[j, i] = (o >= occupied_thresh) or (unknown_is_obstacle and o < 0)
    for k in range(extra_i.shape[0]):
        i = extra_i[k]
        j = extra_j[k]
        if 0 <= i < nx and 0 <= j < ny:
            obs[j, i] = True
    return obs


@njit("Tuple((boolean[:, ::1], float64[:, ::1], float32[:, ::1]))(int8[:, ::1], int64, boolean, "
      "int64[::1], int64[::1], float64, float64, float64)", nogil=True, cache=True)
def _risk_core(occupancy: np.ndarray, occupied_thresh: int, unknown_is_obstacle: bool, extra_i: np.ndarray,
               extra_j: np.ndarray, radius_sq_cells: float, alpha: float,
               cutoff_sq_cells: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Obstacles -> C-space -> risk, in one GIL-free call. ``cutoff_sq_cells < 0`` = no cutoff."""
    obs = _obstacles(occupancy, occupied_thresh, unknown_is_obstacle, extra_i, extra_j)
    d2 = edt_squared(obs)
    ny, nx = obs.shape
    cspace = obs  # reuse the buffer: obstacles are a subset of the C-space
    for j in range(ny):
        for i in range(nx):
            cspace[j, i] = d2[j, i] <= radius_sq_cells
    r2 = edt_squared(cspace)
    risk = d2  # reuse the buffer
    dist = np.empty((ny, nx), dtype=np.float32)
    for j in range(ny):
        for i in range(nx):
            q = r2[j, i]
            dist[j, i] = np.sqrt(q)
            if q == 0.0:
                risk[j, i] = _INF
            elif q == _INF or (cutoff_sq_cells >= 0.0 and q > cutoff_sq_cells):
                risk[j, i] = 0.0
            else:
                risk[j, i] = alpha / q
    return cspace, risk, dist


# --------------------------------------------------------------------------- public API


def _radius_sq_cells(robot_radius: float, resolution: float) -> float:
    rc = robot_radius / resolution
    # Squared cell distances are integers; the tolerance keeps e.g. 0.35 m / 0.05 m = 6.9999999
    # from excluding the cells at exactly 7 cells.
    return rc * rc * (1.0 + 1e-9) + 1e-9


def build_risk_map(grid: GridMap, robot_radius: float, cfg_global: GlobalPlannerConfig,
                   extra_obstacle_cells: npt.ArrayLike | None = None,
                   use_cache: bool = True) -> RiskMap:
    """C-space and risk of ``grid`` for a robot of ``robot_radius`` metres (paper §1.2-1.3).

    ``cfg_global`` is a :class:`GlobalPlannerConfig` (risk_alpha, unknown_is_obstacle,
    risk_cutoff). ``extra_obstacle_cells`` (M, 2) int (i, j): cells stamped as obstacles before
    the C-space inflation (cells outside the map are ignored); such maps are not cached.
    Without extras the result is cached per (map object, radius, alpha, cutoff, unknown rule).
    The work runs in one compiled call that releases the GIL.
    """
    alpha = float(cfg_global.risk_alpha)
    cutoff = cfg_global.risk_cutoff
    unknown = bool(cfg_global.unknown_is_obstacle)
    key = (float(robot_radius), alpha, None if cutoff is None else float(cutoff), unknown)
    extra = None if extra_obstacle_cells is None else np.asarray(extra_obstacle_cells, dtype=np.int64)
    cacheable = use_cache and (extra is None or extra.size == 0)
    if cacheable:
        with _cache_lock:
            per_map = _cache.get(grid)
            if per_map is not None and key in per_map:
                return per_map[key]
    if extra is None or extra.size == 0:
        ei = np.zeros(0, dtype=np.int64)
        ej = np.zeros(0, dtype=np.int64)
    else:
        cells = extra.reshape(-1, 2)
        ei = np.ascontiguousarray(cells[:, 0])
        ej = np.ascontiguousarray(cells[:, 1])
    res = float(grid.resolution)
    cutoff_sq = -1.0 if cutoff is None else (float(cutoff) / res) ** 2
    t0 = time.perf_counter()
    cspace, risk, dist = _risk_core(grid.occupancy, int(grid.occupied_thresh), unknown, ei, ej,
                                    _radius_sq_cells(robot_radius, res), alpha, cutoff_sq)
    build_ms = (time.perf_counter() - t0) * 1e3
    rm = RiskMap(cspace=cspace, risk=risk, distance=dist, resolution=res,
                 robot_radius=float(robot_radius), alpha=alpha,
                 risk_cutoff=None if cutoff is None else float(cutoff), build_ms=build_ms)
    if cacheable:
        with _cache_lock:
            _cache.setdefault(grid, {})[key] = rm
    return rm


def clear_cache() -> None:
    """Drop every cached risk map (they are also dropped when their GridMap is collected)."""
    with _cache_lock:
        _cache.clear()


_cache: weakref.WeakKeyDictionary[GridMap, dict[tuple[float, float, float | None, bool], RiskMap]] = (
    weakref.WeakKeyDictionary())
_cache_lock = threading.Lock()
