"""Disk-exact clearance checks, beyond the paper (robot frame, metres, radians).

The paper widens only obstacle *edges*, by atan(r_rob / dw). Close to an obstacle that is
narrower than the exact angle a disk needs, asin(r / rho): a corner 0.3 m away blocks
+-56 deg of headings for a 0.25 m disk, atan gives +-40 deg. Left alone, the planner then steers
along a "free" beam that the disk cannot drive, and eq. 16 (v from the centre's distance on the
heading beam) keeps it moving. Two checks close that gap; both use the disk of radius
``robot.radius + planner.local.safety_margin``:

- :func:`near_field_blocked`: beams that the disk cannot drive along because of a return
  nearer than ``planner.local.near_field_range``; they are taken out of Psi_path.
- :func:`corridor_free_distance` / :func:`clearance_speed`: how far the disk can drive straight
  ahead, and the speed that keeps it stoppable within that distance.
"""

from __future__ import annotations

import math

import numpy as np


def near_field_blocked(ranges: np.ndarray, valid: np.ndarray, angle_increment: float, radius: float,
                       near_range: float) -> np.ndarray:
    """bool per beam: some valid return with ``rho < near_range`` lies within ``radius`` of the
    ray (ahead of the robot along it), i.e. beams within ``asin(radius / rho)`` of that return's
    beam (all beams within 90 deg if ``rho <= radius``). Difference-array union: O(N + M)."""
    n = ranges.size
    near = np.flatnonzero(valid & (ranges < near_range))
    if near.size == 0:
        return np.zeros(n, dtype=bool)
    rho = ranges[near]
    half = np.arcsin(np.minimum(radius / np.maximum(rho, 1e-9), 1.0))
    width = np.floor(half / angle_increment + 1e-9).astype(np.int64)
    lo = np.maximum(near - width, 0)
    hi = np.minimum(near + width, n - 1)
    diff = np.zeros(n + 1, dtype=np.int64)
    np.add.at(diff, lo, 1)
    np.add.at(diff, hi + 1, -1)
    return np.cumsum(diff[:n]) > 0


def corridor_free_distance(x: np.ndarray, y: np.ndarray, radius: float) -> float:
    """How far (m) a disk of ``radius`` can drive straight ahead before it touches one of the
    points (x, y); ``inf`` if nothing is in its way, 0 if a point is already inside its front half."""
    ahead = (x > 0.0) & (np.abs(y) < radius)
    if not ahead.any():
        return math.inf
    xs, ys = x[ahead], y[ahead]
    return float(max(np.min(xs - np.sqrt(radius * radius - ys * ys)), 0.0))


def clearance_speed(free: float, k_v: float, acc_max: float) -> float:
    """``min(k_v * free, sqrt(2 acc_max free))`` (m/s): eq. 16's law on the disk's own free
    distance, and stoppable within it at acc_max."""
    if math.isinf(free):
        return math.inf
    return min(k_v * free, math.sqrt(2.0 * acc_max * free))
