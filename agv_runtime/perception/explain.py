"""Static explainers: which map-frame points static structure accounts for.

The tracker clusters only the returns no explainer claims. The map is one explainer
(:class:`MapExplainer`); the obstacle memory implements the same :class:`StaticExplainer`
protocol, and the tracker takes a sequence of them. Pure: an explainer answers from its own
state; it reads no clock and does no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numba import njit
from scipy import ndimage

from agv_runtime.planning.grid_map import GridMap


class StaticExplainer(Protocol):
    def explains(self, points_xy: np.ndarray) -> np.ndarray:
        """bool (N,): True where map-frame point ``points_xy[i]`` (m, (N, 2) float64) lies on
        static structure this explainer knows of."""


class MapExplainer:
    """The map's obstacle cells, widened by ``tolerance`` (m).

    A point is explained when the centre of the cell it falls in lies within ``tolerance`` of
    the centre of a map obstacle cell (exact Euclidean distance transform, computed once).
    Points outside the map are not explained: the map knows nothing there.
    ``unknown_is_obstacle``: unknown cells count as obstacles (as for planning).
    """

    def __init__(self, grid: GridMap, tolerance: float, unknown_is_obstacle: bool = True):
        self.grid = grid
        self.tolerance = float(tolerance)
        mask = grid.obstacle_mask(unknown_is_obstacle)
        if mask.any():
            dist = ndimage.distance_transform_edt(~mask, sampling=grid.resolution)
            # A hair over the tolerance so a cell exactly at it counts despite rounding.
            near = dist <= self.tolerance + 1e-9
        else:
            near = np.zeros(mask.shape, dtype=bool)
        self._near = np.ascontiguousarray(near).reshape(-1)
        self._nx, self._ny = grid.width, grid.height
        self._inv_res = 1.0 / grid.resolution

    def explains(self, points_xy: np.ndarray) -> np.ndarray:
        g = self.grid
        return _lookup(self._near, self._nx, self._ny, float(g.origin_x), float(g.origin_y), self._inv_res,
                       np.ascontiguousarray(points_xy, dtype=np.float64))


@njit("boolean[::1](boolean[::1], int64, int64, float64, float64, float64, float64[:, ::1])", nogil=True, cache=True)
def _lookup(near: np.ndarray, nx: int, ny: int, ox: float, oy: float, inv_res: float,
            xy: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    out = np.zeros(xy.shape[0], dtype=np.bool_)
    for q in range(xy.shape[0]):
        i = int(math.floor((xy[q, 0] - ox) * inv_res))
        j = int(math.floor((xy[q, 1] - oy) * inv_res))
        if 0 <= i < nx and 0 <= j < ny:
            out[q] = near[j * nx + i]
    return out


def explained(explainers: Sequence[StaticExplainer], points_xy: np.ndarray) -> np.ndarray:
    """bool (N,): True where any of ``explainers`` explains the point."""
    out = np.zeros(points_xy.shape[0], dtype=bool)
    for n, e in enumerate(explainers):
        if n == 0:
            out = np.asarray(e.explains(points_xy), dtype=bool).copy()
            continue
        rest = np.flatnonzero(~out)
        if rest.size == 0:
            break
        # Later explainers are only asked about what the earlier ones left.
        out[rest] = np.asarray(e.explains(points_xy[rest]), dtype=bool)
    return out
