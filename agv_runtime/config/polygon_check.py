"""Is a vertex list a usable safety field? (pure Python + numpy, no numba: the config loader
imports it, and loading a config must stay cheap).

A field is a simple convex polygon in the robot frame (m); :func:`polygon_problem` names what is
wrong with one, for a one-line config error.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Optional

import numpy as np

# Closer vertices count as one (m); also the tolerance of the orientation tests.
_EPS = 1e-9


def polygon_problem(vertices: Sequence[Sequence[float]] | np.ndarray) -> Optional[str]:
    """Why ``vertices`` (a closed ring, last vertex not repeated) is not a usable field: fewer
    than 3 vertices, a repeated vertex, self-crossing edges, not convex, or no area; None when
    it is a simple convex polygon (either orientation)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
    n = v.shape[0]
    if n < 3:
        return f"needs at least 3 vertices, got {n}"
    if not np.all(np.isfinite(v)):
        return "vertices must be finite numbers"
    e = np.roll(v, -1, axis=0) - v
    if np.any(np.hypot(e[:, 0], e[:, 1]) <= _EPS):
        k = int(np.flatnonzero(np.hypot(e[:, 0], e[:, 1]) <= _EPS)[0])
        return f"vertex {k} repeats vertex {(k + 1) % n}"
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # neighbours share a vertex
            if _segments_cross(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                return f"self-crossing (edge {i} crosses edge {j})"
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    area2 = float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
    if abs(area2) <= _EPS:
        return "has no area"
    sign = 1.0 if area2 > 0.0 else -1.0
    bad = np.flatnonzero(cross * sign < -_EPS)
    if bad.size:
        return f"not convex (turns the other way at vertex {(int(bad[0]) + 1) % n})"
    return None


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """Segments ab and cd intersect (touching counts)."""
    def orient(p, q, r) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    def on(p, q, r) -> bool:  # r on segment pq, given collinear
        return min(p[0], q[0]) - _EPS <= r[0] <= max(p[0], q[0]) + _EPS and \
            min(p[1], q[1]) - _EPS <= r[1] <= max(p[1], q[1]) + _EPS

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if ((o1 > _EPS and o2 < -_EPS) or (o1 < -_EPS and o2 > _EPS)) and \
            ((o3 > _EPS and o4 < -_EPS) or (o3 < -_EPS and o4 > _EPS)):
        return True
    return ((abs(o1) <= _EPS and on(a, b, c)) or (abs(o2) <= _EPS and on(a, b, d))
            or (abs(o3) <= _EPS and on(c, d, a)) or (abs(o4) <= _EPS and on(c, d, b)))
