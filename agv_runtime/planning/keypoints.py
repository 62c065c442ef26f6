"""Key path points (paper §2): greedy extraction and the eq. 5-7 segment rasterisation.

Grid units: cells (i, j) = (x, y) indices. ``KPath = {S, KP1, ..., KPm, G}`` is a subset of the
A* path. The segment test O->N looks at the cells of eq. 5-7 strictly between O and N (the end
points are path cells, already safe) and fails if one has ``R >= eps`` (C-space = inf fails).

**[decision]** (paper §2.5) When N reaches G, the segment O->G is tested as well; if it fails,
M (the cell before G) becomes a key point, so every consecutive pair of key points is joined by
a segment whose cells all have R < eps.

Eq. 5-7 use ``floor(d' * i + 0.5)`` with ``d' = |dy/dx|`` (or |dx/dy|); it is evaluated in exact
integer arithmetic, ``(2*|dy|*i + |dx|) // (2*|dx|)``, so exact halves round up as the equation
says instead of depending on float rounding.

Compiled with numba ``nogil=True`` (the extraction runs inside a worker-thread replan).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit("int64[:, ::1](int64, int64, int64, int64)", nogil=True, cache=True)
def segment_cells(ox: int, oy: int, nx_: int, ny_: int) -> np.ndarray:
    """Cells (x_i, y_i), i = 1..s, of eq. 5-7 between O = (ox, oy) and N = (nx_, ny_), ends excluded.

    Returns int64 [s, 2]; s = max(|dx|, |dy|) - 1 (0 rows for neighbours or O == N).
    """
    dx = nx_ - ox
    dy = ny_ - oy
    adx = abs(dx)
    ady = abs(dy)
    sx = 1 if dx > 0 else (-1 if dx < 0 else 0)
    sy = 1 if dy > 0 else (-1 if dy < 0 else 0)
    if adx >= ady:
        s = adx - 1
    else:
        s = ady - 1
    if s < 0:
        s = 0
    out = np.empty((s, 2), dtype=np.int64)
    for k in range(s):
        i = k + 1
        if adx >= ady:
            out[k, 0] = ox + sx * i
            out[k, 1] = oy + sy * ((2 * ady * i + adx) // (2 * adx))
        else:
            out[k, 0] = ox + sx * ((2 * adx * i + ady) // (2 * ady))
            out[k, 1] = oy + sy * i
    return out


@njit("boolean(float64[:, ::1], int64, int64, int64, int64, float64)", nogil=True, cache=True)
def segment_is_safe(risk: np.ndarray, ox: int, oy: int, nx_: int, ny_: int, eps: float) -> bool:
    """True iff every eq. 5-7 cell strictly between O and N has R < eps (cells in the map)."""
    cells = segment_cells(ox, oy, nx_, ny_)
    ny, nx = risk.shape
    for k in range(cells.shape[0]):
        x = cells[k, 0]
        y = cells[k, 1]
        if x < 0 or x >= nx or y < 0 or y >= ny:
            return False
        if not (risk[y, x] < eps):  # inf (C-space) and NaN fail
            return False
    return True


@njit("int64[::1](int64[:, ::1], float64[:, ::1], float64)", nogil=True, cache=True)
def _extract(path: np.ndarray, risk: np.ndarray, eps: float) -> np.ndarray:
    n = path.shape[0]
    keys = np.empty(max(n, 1), dtype=np.int64)
    if n == 0:
        return keys[:0]
    keys[0] = 0
    k = 1
    if n == 1:
        return keys[:1]
    last = n - 1
    o = 0  # step 1: O = S
    m = o + 1  # step 2
    while True:
        if m == last:
            break  # step 2: M is G
        nn = m + 1  # step 3
        # With nn == G this is the [decision]'s extra test of O->G.
        if not segment_is_safe(risk, path[o, 0], path[o, 1], path[nn, 0], path[nn, 1], eps):
            keys[k] = m  # step 4: M becomes a key point, O = M, back to step 2
            k += 1
            o = m
            m = o + 1
        else:
            m = nn  # step 4: advance M along the path
    keys[k] = last  # step 5
    k += 1
    return keys[:k].copy()


def extract_key_points(path_cells: np.ndarray, risk: np.ndarray, eps: float) -> np.ndarray:
    """Indices into ``path_cells`` (int [N, 2] of (i, j)) of the key points; first 0, last N-1.

    ``risk`` float64 [ny, nx] (indexed [j, i]). Greedy extraction of paper §2 with the safety
    [decision] in the module docstring. Releases the GIL.
    """
    p = np.ascontiguousarray(path_cells, dtype=np.int64).reshape(-1, 2)
    r = np.ascontiguousarray(risk, dtype=np.float64)
    return _extract(p, r, float(eps))


@njit("int64[::1](int64[:, ::1], int64[::1], float64[:, ::1], float64)", nogil=True, cache=True)
def _thin(path: np.ndarray, keys: np.ndarray, risk: np.ndarray, min_cells_sq: float) -> np.ndarray:
    n = keys.shape[0]
    out = np.empty(n, dtype=np.int64)
    if n == 0:
        return out
    out[0] = keys[0]
    k = 1
    for a in range(1, n - 1):
        prev = path[out[k - 1]]
        here = path[keys[a]]
        d2 = (here[0] - prev[0]) ** 2 + (here[1] - prev[1]) ** 2
        nxt = path[keys[a + 1]]
        if d2 < min_cells_sq and segment_is_safe(risk, prev[0], prev[1], nxt[0], nxt[1], np.inf):
            continue  # the line past it is out of the C-space: the near key point adds nothing
        out[k] = keys[a]
        k += 1
    if n > 1:
        out[k] = keys[n - 1]
        k += 1
    return out[:k].copy()


def thin_key_points(path_cells: np.ndarray, keys: np.ndarray, risk: np.ndarray, min_spacing_cells: float) -> np.ndarray:
    """Drop key points nearer than ``min_spacing_cells`` (cells) to the previous kept one when the
    straight segment from that one to the next key point crosses no C-space cell (R < inf).
    First and last are kept. Beyond the paper (robust profile): key points pile up where the
    greedy test fails every few cells, e.g. at a robot that replans in a tight spot."""
    if min_spacing_cells <= 0.0 or keys.shape[0] < 3:
        return keys
    p = np.ascontiguousarray(path_cells, dtype=np.int64).reshape(-1, 2)
    return _thin(p, np.ascontiguousarray(keys, dtype=np.int64), np.ascontiguousarray(risk, dtype=np.float64),
                 float(min_spacing_cells) ** 2)
