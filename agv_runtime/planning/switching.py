"""Key-point switching (paper §4): which key point is the subgoal G_t this period.

Pure and vectorised over the path nodes. Inputs are in the map frame (metres) except the window
distances ``dw``, which are per beam of the current scan (robot frame, beam k at
``angle_min + k * angle_increment``).

A point P is "in Psi_path of the window" (§4) when its robot-frame bearing lies inside the
field of view and ``|RP| < dw`` of the beam nearest that bearing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Optional

import numpy as np

# Reasons reported in diagnostics.
KEEP = ""
DISTANCE = "distance"  # step 2: |RG_t| < |RG_t|_min
PATH_NODE = "path_node"  # step 3: a path node between KP_i and KP_i+1 is in sight
KEY_POINT = "key_point"  # step 4: a later key point is in sight


@dataclass(frozen=True)
class SwitchResult:
    index: int  # key-point index of the subgoal after switching (0 = S, K-1 = G)
    reason: str  # the last rule that moved it this period ("" = unchanged)


def visible(points_xy: np.ndarray, x: float, y: float, theta: float, dw: np.ndarray,
            angle_min: float, angle_increment: float) -> np.ndarray:
    """bool (M,): which map-frame points are in sight inside the window (see module docstring)."""
    dx = points_xy[:, 0] - x
    dy = points_xy[:, 1] - y
    c, s = np.cos(theta), np.sin(theta)
    xr = c * dx + s * dy
    yr = -s * dx + c * dy
    dist = np.hypot(xr, yr)
    bearing = np.arctan2(yr, xr)
    pos = (bearing - angle_min) / angle_increment
    n = dw.size
    in_fov = (pos >= -0.5) & (pos <= n - 0.5)
    k = np.clip(np.rint(pos), 0, n - 1).astype(np.int64)
    inside: np.ndarray = in_fov & (dist < dw[k])
    return inside


def switch_subgoal(
    index: int,
    key_points_xy: np.ndarray,
    key_point_indices: np.ndarray,
    path_xy: np.ndarray,
    x: float,
    y: float,
    theta: float,
    dw: np.ndarray,
    angle_min: float,
    angle_increment: float,
    rg_min: float,
    reachable: Optional[Callable[[int], bool]] = None,
) -> SwitchResult:
    """Steps 2-4 of §4 from subgoal ``index`` (step 1, G_t = KP1, is the caller's start value).

    Order each period: step 2 (skip every key point nearer than rg_min, in turn), step 4
    (**[decision]** the farthest later key point in sight), step 3 (a path node strictly
    between the current key point and the next one in sight -> the next one). The index never
    decreases and stops at the goal (K-1).

    ``reachable(k)`` (beyond the paper, optional): step 3 moves on to KP_k only when it returns
    True. Step 3 sees a node *between* KP_i and KP_i+1, not KP_i+1 itself; when the robot is
    not on the KP_i -> KP_i+1 segment (e.g. after a replan that leads back out of a dead end),
    the straight direction to KP_i+1 can cross a wall, and the local planner would then take
    the opening nearest that direction: back into the dead end. HybridPlanner passes a
    straight-line C-space test on the map.
    """
    last = key_points_xy.shape[0] - 1
    reason = KEEP
    if index >= last:
        return SwitchResult(last, reason)
    # Step 2.
    d = np.hypot(key_points_xy[index:last, 0] - x, key_points_xy[index:last, 1] - y)
    near = d < rg_min
    if near[0]:
        far = np.flatnonzero(~near)
        index = index + int(far[0]) if far.size else last
        reason = DISTANCE
    # Step 4.
    if index < last:
        seen = np.flatnonzero(visible(key_points_xy[index + 1:], x, y, theta, dw, angle_min, angle_increment))
        if seen.size:
            index = index + 1 + int(seen[-1])
            reason = KEY_POINT
    # Step 3.
    if index < last:
        a, b = int(key_point_indices[index]) + 1, int(key_point_indices[index + 1])
        if (b > a and visible(path_xy[a:b], x, y, theta, dw, angle_min, angle_increment).any()
                and (reachable is None or reachable(index + 1))):
            index += 1
            reason = PATH_NODE
    return SwitchResult(index, reason)
