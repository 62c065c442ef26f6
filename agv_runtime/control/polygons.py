"""Convex polygons as half-planes, and a vectorised point count (pure, numpy only).

A safety field is a convex polygon in the robot frame (metres, REP-103). Stored as unit outward
normals ``n_i`` and offsets ``b_i`` (one per edge), a point ``p`` is inside exactly when
``n_i . p <= b_i`` for every edge: one small matrix product per scan instead of a ray-crossing
loop, and counting K fields at once is one compiled pass over the points with an early exit per
edge (numba; the numpy form of the same test is :meth:`ConvexPolygon.contains`). The half-plane
form also makes the release hysteresis exact for any convex polygon:
moving only the edges that face forward by ``h`` lengthens a field by ``h`` without widening it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from agv_runtime.config.polygon_check import polygon_problem

__all__ = ["ConvexPolygon", "PolygonStack", "as_points", "polygon_problem"]


@dataclass(frozen=True, eq=False)
class ConvexPolygon:
    """A convex polygon: ``vertices`` (M, 2) counter-clockwise, ``normals`` (M, 2) unit outward
    normal of edge i (from vertex i to i + 1), ``offsets`` (M,) with inside = normals @ p <= offsets.
    Treat the arrays as read-only."""

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray

    @classmethod
    def from_vertices(cls, vertices: Sequence[Sequence[float]] | np.ndarray) -> ConvexPolygon:
        """Raises ValueError (the :func:`polygon_problem` text) for an unusable polygon."""
        problem = polygon_problem(vertices)
        if problem is not None:
            raise ValueError(problem)
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
        area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        if area2 < 0.0:
            v = v[::-1].copy()
        e = np.roll(v, -1, axis=0) - v
        n = np.stack([e[:, 1], -e[:, 0]], axis=1)
        n /= np.hypot(n[:, 0], n[:, 1])[:, None]
        return cls(v, n, np.einsum("ij,ij->i", n, v))

    def shifted_edges(self, dx: float) -> ConvexPolygon:
        """The polygon whose edges facing +x (``dx`` > 0) or -x (``dx`` < 0) are moved by
        ``|dx|`` along x, the others kept: lengthens a front (rear) field by |dx| without
        widening it. ``vertices`` stay the nominal ones (for drawing)."""
        nx = self.normals[:, 0]
        facing = np.maximum(nx, 0.0) if dx > 0.0 else np.maximum(-nx, 0.0)
        return ConvexPolygon(self.vertices, self.normals, self.offsets + abs(dx) * facing)

    def mirrored(self) -> ConvexPolygon:
        """Mirror image in the y axis (x -> -x): the rear field of a front one."""
        v = self.vertices * np.array([-1.0, 1.0])
        return ConvexPolygon.from_vertices(v[::-1])

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the vertices (m)."""
        v = self.vertices
        return float(v[:, 0].min()), float(v[:, 0].max()), float(v[:, 1].min()), float(v[:, 1].max())

    def contains(self, points_xy: np.ndarray) -> np.ndarray:
        """bool per point (N, 2): inside or on the boundary."""
        p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        inside: np.ndarray = np.all(self.normals @ p.T <= self.offsets[:, None], axis=0)
        return inside

    def count(self, points_xy: np.ndarray) -> int:
        """Points (N, 2) inside or on the boundary (compiled; same test as :meth:`contains`)."""
        p = as_points(points_xy)
        if p.shape[0] == 0:
            return 0
        xmin, xmax, ymin, ymax = self.box
        return int(_count_inside(p, self.normals, self.offsets, 1, self.normals.shape[0], xmin, xmax, ymin, ymax)[0])

    @property
    def box(self) -> tuple[float, float, float, float]:
        """Bounding box of the half-plane polygon (m), for a cheap first cut."""
        b = self.__dict__.get("_box")
        if b is None:
            b = _halfplane_box(self)
            object.__setattr__(self, "_box", b)
        return b


@dataclass(frozen=True, eq=False)
class PolygonStack:
    """K convex polygons tested together: one (K * M, 2) product for every point. Polygons with
    fewer than M edges repeat their last half-plane (which changes nothing)."""

    normals: np.ndarray  # (K * M, 2)
    offsets: np.ndarray  # (K * M,)
    k: int
    m: int
    box: tuple[float, float, float, float]  # bounding box of all of them

    @classmethod
    def of(cls, polygons: Sequence[ConvexPolygon]) -> PolygonStack:
        m = max(p.normals.shape[0] for p in polygons)
        normals, offsets = [], []
        xmin = ymin = math.inf
        xmax = ymax = -math.inf
        for p in polygons:
            pad = m - p.normals.shape[0]
            normals.append(np.vstack([p.normals, np.repeat(p.normals[-1:], pad, axis=0)]))
            offsets.append(np.concatenate([p.offsets, np.repeat(p.offsets[-1:], pad)]))
            a, b, c, d = _halfplane_box(p)
            xmin, xmax, ymin, ymax = min(xmin, a), max(xmax, b), min(ymin, c), max(ymax, d)
        return cls(np.ascontiguousarray(np.vstack(normals)), np.concatenate(offsets), len(polygons), m,
                   (xmin, xmax, ymin, ymax))

    def counts(self, points_xy: np.ndarray) -> np.ndarray:
        """int (K,): points (N, 2) inside each polygon. Points outside the stack's bounding box
        are dropped first (most of a scan, in practice), so the product is small."""
        p = as_points(points_xy)
        xmin, xmax, ymin, ymax = self.box
        return _count_inside(p, self.normals, self.offsets, self.k, self.m, xmin, xmax, ymin, ymax)


_NO_POINTS = np.zeros((0, 2), dtype=np.float64)


def as_points(points_xy: npt.ArrayLike | None) -> np.ndarray:
    """(N, 2) C-contiguous float64 view or copy of ``points_xy`` (None: no points)."""
    if points_xy is None:
        return _NO_POINTS
    p = np.ascontiguousarray(points_xy, dtype=np.float64)
    return p.reshape(-1, 2) if p.size else _NO_POINTS


@njit("int64[::1](float64[:, ::1], float64[:, ::1], float64[::1], int64, int64, float64, float64, float64, float64)",
      nogil=True, cache=True)
def _count_inside(pts: np.ndarray, normals: np.ndarray, offsets: np.ndarray, k: int, m: int, xmin: float,
                  xmax: float, ymin: float, ymax: float) -> np.ndarray:  # pragma: no cover - compiled
    counts = np.zeros(k, dtype=np.int64)
    for i in range(pts.shape[0]):
        x = pts[i, 0]
        y = pts[i, 1]
        if x < xmin or x > xmax or y < ymin or y > ymax:
            continue
        for j in range(k):
            base = j * m
            inside = True
            for e in range(m):
                if normals[base + e, 0] * x + normals[base + e, 1] * y > offsets[base + e]:
                    inside = False
                    break
            if inside:
                counts[j] += 1
    return counts


def _halfplane_box(p: ConvexPolygon) -> tuple[float, float, float, float]:
    """Bounding box of the half-plane intersection (larger than the nominal vertices after
    :meth:`ConvexPolygon.shifted_edges`): from every pairwise edge-line intersection that lies
    inside all half-planes. Build time only (M <= a few dozen)."""
    n, b = p.normals, p.offsets
    corners = [p.vertices]
    for i in range(n.shape[0]):
        for j in range(i + 1, n.shape[0]):
            det = n[i, 0] * n[j, 1] - n[i, 1] * n[j, 0]
            if abs(det) < 1e-12:
                continue
            x = (b[i] * n[j, 1] - n[i, 1] * b[j]) / det
            y = (n[i, 0] * b[j] - b[i] * n[j, 0]) / det
            if np.all(n @ np.array([x, y]) <= b + 1e-9):
                corners.append(np.array([[x, y]]))
    c = np.vstack(corners)
    return float(c[:, 0].min()), float(c[:, 0].max()), float(c[:, 1].min()), float(c[:, 1].max())
