"""Constant-velocity Kalman filter on one row of the tracker's state table (numba, in place).

State ``[x, y, vx, vy]`` (m, m/s, map frame) at ``row[X:X + 4]``, covariance (4, 4) row-major at
``row[P:P + 16]``. The motion model is constant velocity driven by white-noise acceleration of
spectral density ``q`` (m^2/s^3) per axis: over dt, Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]].
Measurements are centre positions with isotropic noise ``sigma`` (m). Compiled helpers, called
from the tracker's kernels (:mod:`agv_runtime.perception.tracker`); plain numpy references for
the tests are :func:`predict_reference` and :func:`update_reference`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

X = 1  # column of x in a state row (column 0 is the id)
P = 5  # first column of the covariance


@njit(nogil=True, cache=True, inline="always")
def predict_row(row: np.ndarray, dt: float, q: float) -> None:  # pragma: no cover - compiled
    """Advance one state row by ``dt`` (s, > 0)."""
    row[X] += dt * row[X + 2]
    row[X + 1] += dt * row[X + 3]
    for j in range(4):  # F P
        row[P + j] += dt * row[P + 8 + j]
        row[P + 4 + j] += dt * row[P + 12 + j]
    for i in range(4):  # (F P) F'
        row[P + 4 * i] += dt * row[P + 4 * i + 2]
        row[P + 4 * i + 1] += dt * row[P + 4 * i + 3]
    a = q * dt * dt * dt / 3.0
    b = q * dt * dt / 2.0
    c = q * dt
    row[P + 0] += a
    row[P + 5] += a
    row[P + 2] += b
    row[P + 8] += b
    row[P + 7] += b
    row[P + 13] += b
    row[P + 10] += c
    row[P + 15] += c


@njit(nogil=True, cache=True, inline="always")
def innovation_row(row: np.ndarray, sigma: float) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    """(s_xx, s_xy, s_yy) of S = H P H' + R, and its determinant."""
    sxx = row[P + 0] + sigma * sigma
    sxy = row[P + 1]
    syy = row[P + 5] + sigma * sigma
    return sxx, sxy, syy, sxx * syy - sxy * sxy


@njit(nogil=True, cache=True, inline="always")
def update_row(row: np.ndarray, zx: float, zy: float, sigma: float) -> None:  # pragma: no cover - compiled
    """Fuse one centre measurement (zx, zy) (m) with noise ``sigma`` (m)."""
    sxx, sxy, syy, det = innovation_row(row, sigma)
    ixx = syy / det
    ixy = -sxy / det
    iyy = sxx / det
    k = np.empty((4, 2))
    for i in range(4):
        p0 = row[P + 4 * i]
        p1 = row[P + 4 * i + 1]
        k[i, 0] = p0 * ixx + p1 * ixy
        k[i, 1] = p0 * ixy + p1 * iyy
    ex = zx - row[X]
    ey = zy - row[X + 1]
    for i in range(4):
        row[X + i] += k[i, 0] * ex + k[i, 1] * ey
    top = np.empty((2, 4))  # H P: the first two rows of P, before the update
    for j in range(4):
        top[0, j] = row[P + j]
        top[1, j] = row[P + 4 + j]
    for i in range(4):
        for j in range(4):
            row[P + 4 * i + j] -= k[i, 0] * top[0, j] + k[i, 1] * top[1, j]
    for i in range(4):  # symmetric against round-off
        for j in range(i + 1, 4):
            m = 0.5 * (row[P + 4 * i + j] + row[P + 4 * j + i])
            row[P + 4 * i + j] = m
            row[P + 4 * j + i] = m


def predict_reference(x: np.ndarray, p: np.ndarray, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Textbook x' = F x, P' = F P F' + Q (numpy), for the tests."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    a, b, c = q * dt ** 3 / 3.0, q * dt ** 2 / 2.0, q * dt
    qm = np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]], dtype=float)
    return f @ x, f @ p @ f.T + qm


def update_reference(x: np.ndarray, p: np.ndarray, z: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Textbook K = P H' (H P H' + R)^-1 update (numpy), for the tests."""
    h = np.zeros((2, 4))
    h[0, 0] = h[1, 1] = 1.0
    s = h @ p @ h.T + sigma * sigma * np.eye(2)
    k = p @ h.T @ np.linalg.inv(s)
    return x + k @ (z - h @ x), (np.eye(4) - k @ h) @ p
