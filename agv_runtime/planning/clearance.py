"""Disk-exact clearance checks, beyond the paper (robot frame, metres, radians).

The paper widens only obstacle *edges*, by atan(r_rob / dw). Close to an obstacle that is
narrower than the exact angle a disk needs, asin(r / rho): a corner 0.3 m away blocks
+-56 deg of headings for a 0.25 m disk, atan gives +-40 deg. Left alone, the planner then steers
along a "free" beam that the disk cannot drive, and eq. 16 (v from the centre's distance on the
heading beam) keeps it moving. Two checks close that gap; both use the disk of
:class:`ClearanceMargins` (see :func:`clearance_margins`):

- :func:`near_field_blocked`: beams that the disk cannot drive along because of a return
  nearer than ``planner.local.near_field_range``; they are taken out of Psi_path.
- :func:`corridor_free_distance` / :func:`clearance_speed`: how far the disk can drive straight
  ahead, and the speed that brings it to rest ``standoff`` short of that distance.

The margins derive from the safety supervisor's stop zone (``safety.lateral_margin``,
``safety.stop_distance``, see :func:`agv_runtime.control.safety.stop_zone_gap`) so that the
planner, not the protective stop, keeps the robot clear: a planner whose disk is no wider than
the stop zone and whose speed reaches 0 only at contact drives into the zone whenever it passes
an obstacle closely, and the supervisor stops it there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class ClearanceMargins:
    """The local planner's clearance disk and stand-off (m).

    ``radius``: disk radius of the near-field check and of the free straight-ahead distance;
    ``standoff``: free straight-ahead distance of that disk at which the clearance limit
    commands v = 0 (0: only at contact).
    """

    radius: float
    standoff: float


def clearance_margins(robot_radius: float, safety_margin: float, lateral_margin: float, stop_distance: float,
                      respect_stop_zone: bool = True) -> ClearanceMargins:
    """Beyond the paper: the planner's margins derived from the safety stop zone.

    With ``respect_stop_zone`` (config ``planner.local.respect_stop_zone``): radius =
    ``robot_radius + lateral_margin + safety_margin`` and standoff = ``stop_distance +
    safety_margin``, i.e. the planner keeps ``safety_margin`` outside the zone of
    ``safety.lateral_margin`` and ``safety.stop_distance`` sideways and ahead. Because this disk
    is at least as wide as the stop zone's, its free distance never exceeds the zone's gap, so a
    command with v > 0 always has more than ``stop_distance + safety_margin`` of zone gap ahead.
    Without it: radius = ``robot_radius + safety_margin``, standoff 0 (the margins as they were
    before they were tied to the zone).
    """
    if respect_stop_zone:
        return ClearanceMargins(robot_radius + lateral_margin + safety_margin, stop_distance + safety_margin)
    return ClearanceMargins(robot_radius + safety_margin, 0.0)


def near_field_blocked(ranges: np.ndarray, valid: np.ndarray, angle_increment: float, radius: float,
                       near_range: float) -> np.ndarray:
    """bool per beam: some valid return with ``rho < near_range`` lies within ``radius`` of the
    ray (ahead of the robot along it), i.e. beams within ``asin(radius / rho)`` of that return's
    beam (all beams within 90 deg if ``rho <= radius``). Difference-array union: O(N + M)."""
    ranges = np.asarray(ranges, dtype=np.float64)
    near, ratio = _near_returns(ranges, np.asarray(valid, dtype=np.bool_), float(near_range), float(radius))
    if near.size == 0:
        return np.zeros(ranges.size, dtype=bool)
    half = np.arcsin(ratio)  # numpy's arcsin, to the bit (numba's asin can differ in the last bit)
    return _mark_spans(ranges.size, near, half, float(angle_increment))


@njit(nogil=True, cache=True)
def _near_returns(ranges: np.ndarray, valid: np.ndarray, near_range: float,
                  radius: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Beams of valid returns nearer than ``near_range`` and min(radius / rho, 1) for each."""
    n = ranges.shape[0]
    near = np.empty(n, dtype=np.int64)
    ratio = np.empty(n)
    m = 0
    for k in range(n):
        if valid[k] and ranges[k] < near_range:
            near[m] = k
            ratio[m] = min(radius / max(ranges[k], 1e-9), 1.0)
            m += 1
    return near[:m], ratio[:m].copy()


@njit(nogil=True, cache=True)
def _mark_spans(n: int, near: np.ndarray, half: np.ndarray,
                angle_increment: float) -> np.ndarray:  # pragma: no cover - compiled
    """bool per beam: within floor(half / dPhi) beams of a near return (difference-array union)."""
    diff = np.zeros(n + 1, dtype=np.int64)
    for e in range(near.shape[0]):
        width = int(math.floor(half[e] / angle_increment + 1e-9))
        diff[max(near[e] - width, 0)] += 1
        diff[min(near[e] + width, n - 1) + 1] -= 1
    out = np.empty(n, dtype=np.bool_)
    acc = 0
    for k in range(n):
        acc += diff[k]
        out[k] = acc > 0
    return out


def corridor_free_distance(x: np.ndarray, y: np.ndarray, radius: float) -> float:
    """How far (m) a disk of ``radius`` can drive straight ahead before it touches one of the
    points (x, y); ``inf`` if nothing is in its way, 0 if a point is already inside its front half."""
    ahead = (x > 0.0) & (np.abs(y) < radius)
    if not ahead.any():
        return math.inf
    xs, ys = x[ahead], y[ahead]
    return float(max(np.min(xs - np.sqrt(radius * radius - ys * ys)), 0.0))


def clearance_speed(free: float, k_v: float, acc_max: float, standoff: float = 0.0) -> float:
    """``min(k_v f, sqrt(2 acc_max f))`` with ``f = max(free - standoff, 0)`` (m/s): eq. 16's law
    on the disk's own free distance less the stand-off, and stoppable within it at acc_max, so
    the robot comes to rest ``standoff`` (m) short of the obstacle."""
    if math.isinf(free):
        return math.inf
    f = max(free - standoff, 0.0)
    return min(k_v * f, math.sqrt(2.0 * acc_max * f))
