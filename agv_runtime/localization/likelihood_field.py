"""Precomputed scan-matching fields of a GridMap: signed distance, likelihood and its pyramid.

Frames and units: map frame, metres. All arrays are float32, indexed ``[row, col]`` like
``GridMap.occupancy`` (row = y, col = x), and padded by ``pad`` cells on every side so that a
candidate pose can shift points by up to ``max_offset_cells`` without any bounds check in the
hot path (see :func:`likelihood_field_for`). Padding cells count as "far from everything".

- ``distance``: signed distance (m) from each cell centre to the nearest obstacle *surface*,
  taken as the boundary of occupied cells: positive in free/unknown space, negative inside
  obstacles, so a wall face is the zero level set. Clamped to ``[-max_distance, max_distance]``.
- ``likelihood``: ``exp(-distance^2 / (2 sigma^2))`` in [0, 1], the likelihood-field beam model
  (a point on a surface scores 1).
- ``levels[k]``: ``likelihood`` max-pooled over a ``(2 * 2**k + 1)``-cell square; level k scores
  a candidate on a translation grid of ``2**k`` cells so that it is (nearly) an upper bound of
  every finer candidate it stands for (multi-resolution correlative matching, Olson 2009).

Unknown cells (-1) are not surfaces: a LiDAR only returns from what the map marks occupied.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from agv_runtime.planning.grid_map import GridMap


@dataclass(frozen=True, eq=False)
class LikelihoodField:
    """The fields of one map for one (sigma, max_distance, levels, pad) choice."""

    grid: GridMap
    sigma: float  # m, likelihood-field standard deviation
    max_distance: float  # m, clamp of |distance|
    pad: int  # cells of padding on every side
    distance: np.ndarray  # float32 [ny + 2 pad, nx + 2 pad], signed metres
    likelihood: np.ndarray  # float32, same shape, in [0, 1]
    levels: tuple[np.ndarray, ...]  # max-pooled likelihood per level, levels[0] is likelihood

    @property
    def resolution(self) -> float:
        return self.grid.resolution

    @property
    def row_stride(self) -> int:
        """Elements per row of the padded arrays (for flat indexing)."""
        return int(self.likelihood.shape[1])

    @property
    def max_offset_cells(self) -> int:
        """Largest translation offset (cells) a candidate may add to a clipped base index."""
        return (self.pad - 1) // 2

    def padded_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map-frame metres -> (col, row) of the padded arrays, clipped so that adding any offset
        within ``max_offset_cells`` stays inside the padding (a far-away point stays "far")."""
        g = self.grid
        m = self.max_offset_cells
        col = np.floor((x - g.origin_x) / g.resolution).astype(np.int64) + self.pad
        row = np.floor((y - g.origin_y) / g.resolution).astype(np.int64) + self.pad
        np.clip(col, m, self.likelihood.shape[1] - 1 - m, out=col)
        np.clip(row, m, self.likelihood.shape[0] - 1 - m, out=row)
        return col, row

    def distance_at(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bilinear signed distance (m) at map-frame points and its gradient (d/dx, d/dy)."""
        g = self.grid
        u = (np.asarray(x) - g.origin_x) / g.resolution - 0.5 + self.pad
        v = (np.asarray(y) - g.origin_y) / g.resolution - 0.5 + self.pad
        h, w = self.distance.shape
        np.clip(u, 0.0, w - 1.001, out=u)
        np.clip(v, 0.0, h - 1.001, out=v)
        c0 = u.astype(np.int64)
        r0 = v.astype(np.int64)
        fu = u - c0
        fv = v - r0
        flat = self.distance.ravel()
        base = r0 * w + c0
        d00 = flat[base]
        d01 = flat[base + 1]
        d10 = flat[base + w]
        d11 = flat[base + w + 1]
        top = d00 + fu * (d01 - d00)
        bot = d10 + fu * (d11 - d10)
        d = top + fv * (bot - top)
        ddu = (d01 - d00) + fv * ((d11 - d10) - (d01 - d00))
        ddv = bot - top
        inv = 1.0 / g.resolution
        return d, ddu * inv, ddv * inv


def build_likelihood_field(
    grid: GridMap, sigma: float, max_distance: float, n_levels: int, pad: int
) -> LikelihoodField:
    """Compute the fields of ``grid`` (use :func:`likelihood_field_for` to get a cached one)."""
    if sigma <= 0 or max_distance <= 0 or n_levels < 1 or pad < 3:
        raise ValueError("likelihood field needs sigma > 0, max_distance > 0, n_levels >= 1, pad >= 3")
    occupied = grid.occupancy >= grid.occupied_thresh
    res = grid.resolution
    half = 0.5 * res
    if occupied.any():
        # EDT gives centre-to-centre distances; the surface lies half a cell from an occupied centre.
        outside = ndimage.distance_transform_edt(~occupied) * res - half
        inside = ndimage.distance_transform_edt(occupied) * res - half if (~occupied).any() else np.full(occupied.shape, max_distance)
        signed = np.where(occupied, -np.maximum(inside, 0.0), np.maximum(outside, 0.0))
    else:
        signed = np.full(occupied.shape, max_distance)
    signed = np.clip(signed, -max_distance, max_distance).astype(np.float32)
    distance = np.pad(signed, pad, mode="constant", constant_values=np.float32(max_distance))
    likelihood = np.exp(-(distance.astype(np.float64) ** 2) / (2.0 * sigma * sigma)).astype(np.float32)
    likelihood[distance >= max_distance] = 0.0
    levels = [likelihood]
    for k in range(1, n_levels):
        size = 2 * (2**k) + 1
        levels.append(ndimage.maximum_filter(likelihood, size=size, mode="constant", cval=0.0))
    for arr in (distance, likelihood, *levels):
        arr.setflags(write=False)
    return LikelihoodField(grid, float(sigma), float(max_distance), int(pad), distance, likelihood, tuple(levels))


_CACHE: weakref.WeakKeyDictionary[GridMap, dict[tuple[float, ...], LikelihoodField]] = weakref.WeakKeyDictionary()


def likelihood_field_for(
    grid: GridMap, sigma: float, max_distance: float, n_levels: int, max_offset_m: float
) -> LikelihoodField:
    """The fields of ``grid``, computed once per map object and parameter set.

    ``max_offset_m`` is the widest search window (m) any matcher will use on this field; the
    padding is sized so that offsets up to it need no bounds checks.
    """
    offset_cells = int(np.ceil(max_offset_m / grid.resolution)) + 2
    pad = 2 * offset_cells + 1
    key = (float(sigma), float(max_distance), int(n_levels), pad)
    per_map = _CACHE.setdefault(grid, {})
    field = per_map.get(key)
    if field is None:
        field = build_likelihood_field(grid, sigma, max_distance, n_levels, pad)
        per_map[key] = field
    return field
