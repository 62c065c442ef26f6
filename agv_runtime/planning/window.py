"""The planning window of the adaptive-window local planner (paper §3.2 and §3.5, eq. 8, 18-23).

All functions are pure and vectorised over the beams. Frames: robot frame, REP-103, beam angles
``angle_min + k * angle_increment`` (rad, CCW, 0 = heading, so Phi_rob = 0); distances in
metres. ``angle_increment`` must be positive (beams ordered clockwise-to-counter-clockwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numba import njit

# Beam counting in the widening tolerates this much rounding in theta / dPhi.
_BEAM_EPS = 1e-9


@dataclass(frozen=True, eq=False)
class WindowView:
    """The window of one period.

    ``dw``: widened window distance per beam (m, <= r_win). ``free``: beam is in Psi_path
    (``dw == r_win``). ``starts`` / ``ends``: first and last beam index (inclusive) of each
    travelable run Psi_path1, Psi_path2, ... in increasing angle order. ``blocked``: beams taken
    out of Psi_path by the near-field disk check (beyond the paper, None when not applied).
    """

    dw: np.ndarray
    free: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    r_win: float
    blocked: Optional[np.ndarray] = None

    @property
    def region_count(self) -> int:
        return int(self.starts.size)


def effective_ranges(ranges: np.ndarray, valid: np.ndarray, range_min: float, range_max: float,
                     invalid_beams: str = "free") -> np.ndarray:
    """Ranges with invalid beams replaced.

    **[decision]** (paper §3) returns flagged invalid or below the minimum range count as d_max
    (no echo) with ``invalid_beams="free"``; with ``"obstacle"`` they count as an obstacle at
    ``range_min``.
    """
    ok = valid & (ranges >= range_min)
    fill = range_max if invalid_beams == "free" else range_min
    return np.where(ok, ranges, fill)


def clip_to_window(ranges: np.ndarray, r_win: float) -> np.ndarray:
    """§3.2 step 1: ``dw_i = min(d_i, r_win)``."""
    clipped: np.ndarray = np.minimum(ranges, r_win)
    return clipped


def widen_obstacles(dw: np.ndarray, r_win: float, r_rob: float, angle_increment: float) -> np.ndarray:
    """§3.2 step 2: widen obstacle edges by the robot radius.

    For an obstacle beam j (``dw_j < r_win``) whose neighbour j+1 is free, every beam in
    ``[Phi_j, Phi_j + atan(r_rob / dw_j)]`` gets dw_j; likewise toward j-1 on the other side.
    **[decision]** "gets dw_j" means ``dw = min(dw, dw_j)``: widening never moves a nearer
    obstacle farther away. Edges are found on the un-widened distances.
    """
    dw = np.asarray(dw, dtype=np.float64)
    j, direction = _edges(dw, float(r_win))
    if j.size == 0:
        return dw.copy()
    dj = dw[j]
    theta = np.arctan2(r_rob, dj)  # atan(r_rob / dw_j), also defined for dw_j = 0 (numpy's, to the bit)
    return _widen(dw, j, direction, dj, theta, float(angle_increment))


@njit(nogil=True, cache=True)
def _edges(dw: np.ndarray, r_win: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Obstacle edge beams of :func:`widen_obstacles`: (beam j, direction +1 toward +angle where
    j+1 is free, -1 toward -angle where j-1 is free); the +1 edges first, each in beam order."""
    n = dw.shape[0]
    j = np.empty(2 * n, dtype=np.int64)
    direction = np.empty(2 * n, dtype=np.int64)
    m = 0
    for k in range(n - 1):
        if dw[k] < r_win and not dw[k + 1] < r_win:
            j[m] = k
            direction[m] = 1
            m += 1
    for k in range(n - 1):
        if not dw[k] < r_win and dw[k + 1] < r_win:
            j[m] = k + 1
            direction[m] = -1
            m += 1
    return j[:m], direction[:m]


@njit(nogil=True, cache=True)
def _widen(dw: np.ndarray, j: np.ndarray, direction: np.ndarray, dj: np.ndarray, theta: np.ndarray,
           angle_increment: float) -> np.ndarray:  # pragma: no cover - compiled
    """``dw`` with every edge's distance ``dj`` spread over floor(theta / dPhi) beams its way
    (min with what is there; see :func:`widen_obstacles`)."""
    n = dw.shape[0]
    out = dw.copy()
    for e in range(j.shape[0]):
        count = min(int(math.floor(theta[e] / angle_increment + _BEAM_EPS)), n)
        d = dj[e]
        for o in range(count + 1):
            i = j[e] + direction[e] * o
            if i < 0 or i >= n:
                continue
            o = out[i]
            if not (o < d or o != o):  # np.minimum(o, d): the second of equals, NaN kept
                out[i] = d
    return out


def travelable_runs(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 8 split: (starts, ends) inclusive beam indices of the contiguous runs of ``free``."""
    return _runs(np.asarray(free, dtype=np.bool_))


@njit(nogil=True, cache=True)
def _runs(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    n = free.shape[0]
    starts = np.empty(n, dtype=np.int64)
    ends = np.empty(n, dtype=np.int64)
    m = 0
    for k in range(n):
        if free[k]:
            if k == 0 or not free[k - 1]:
                starts[m] = k
            if k == n - 1 or not free[k + 1]:
                ends[m] = k
                m += 1
    return starts[:m].copy(), ends[:m].copy()


def build_window(ranges: np.ndarray, r_win: float, r_rob: float, angle_increment: float) -> WindowView:
    """Steps 1-3 of §3.2 on effective ranges (see :func:`effective_ranges`)."""
    dw = widen_obstacles(clip_to_window(ranges, r_win), r_win, r_rob, angle_increment)
    free = dw == r_win  # exact: dw is min(d, r_win), so open beams hold r_win itself (eq. 8)
    starts, ends = travelable_runs(free)
    return WindowView(dw=dw, free=free, starts=starts, ends=ends, r_win=float(r_win))


def psi_measure(angles: np.ndarray, free: np.ndarray, k_psi: float) -> float:
    """Eq. 18: ``|Psi|_t = sum_{i in Psi_path} k_Psi cos(min(|Phi_i - Phi_rob|, pi/2))``, Phi_rob = 0."""
    a = np.minimum(np.abs(angles[free]), 0.5 * np.pi)
    return float(k_psi * np.sum(np.cos(a)))


def window_change(psi: float, psi_1: float, psi_2: float, dr_min: float, dr_max: float) -> float:
    """Eq. 21-23: dr_min below |Psi|_1, dr_max above |Psi|_2, the line through both in between."""
    if psi < psi_1:
        return dr_min
    if psi > psi_2:
        return dr_max
    return (dr_max - dr_min) / (psi_2 - psi_1) * (psi - psi_2) + dr_max


def window_bounds(r_win_min: float, r_win_max: float, r_rob: float, d_max: float) -> tuple[float, float]:
    """Eq. 20 bounds: [r_win_min, r_win_max] narrowed to lie strictly inside (r_rob, d_max).

    If the scanner's d_max is below r_win_min, hi < lo and :func:`next_window` lets d_max win.
    """
    lo = max(r_win_min, math.nextafter(r_rob, math.inf))
    hi = min(r_win_max, math.nextafter(d_max, -math.inf))
    return lo, hi


def next_window(r_win: float, dr: float, lo: float, hi: float) -> float:
    """Eq. 19-20: ``r_win(t+1) = r_win(t) + dr`` kept inside [lo, hi] (see :func:`window_bounds`)."""
    return float(min(max(r_win + dr, lo), hi))
