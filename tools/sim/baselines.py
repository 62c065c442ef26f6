"""Baseline controllers for the navigation benchmark (bench-nav, issue 7).

``PurePursuit``: follow a given path (the raw A* path, (N, 2) metres, map frame) with the
classic pure-pursuit law; it ignores the scan (the safety supervisor that wraps every planner
in bench-nav is what stops it). ``AStarPursuit`` plans that path itself with a callable on each
new goal. Both are deterministic: their only state is the progress index along the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from agv_runtime.types import STOP, Pose2D, Scan, VelocityCommand


@dataclass(frozen=True)
class PursuitParams:
    """lookahead (m), v_max (m/s), omega_max (rad/s), goal_tolerance (m); ``turn_in_place``
    (rad): heading error beyond which the robot turns on the spot; ``slow_radius`` (m): speed
    falls linearly to zero over this distance from the path's end; ``search_window``: path
    nodes ahead of the last progress index searched for the nearest node."""

    lookahead: float = 0.8
    v_max: float = 0.5
    omega_max: float = 0.8
    goal_tolerance: float = 0.2
    turn_in_place: float = math.radians(60.0)
    slow_radius: float = 1.0
    search_window: int = 400


def pure_pursuit_command(path_xy: np.ndarray, pose: Pose2D, progress: int, p: PursuitParams) -> tuple[VelocityCommand, int]:
    """One pure-pursuit step: (command, new progress index) for ``pose`` on ``path_xy`` (N, 2).

    The nearest node is searched from ``progress`` forward (never backward, so a path that
    doubles back is followed in order); the target is the first node at least ``lookahead``
    from the robot after it, or the last node. Curvature 2*y_r/L^2 of the target in the robot
    frame; speed reduced so that |omega| <= omega_max keeps that curvature.
    """
    n = path_xy.shape[0]
    end = path_xy[-1]
    d_end = math.hypot(end[0] - pose.x, end[1] - pose.y)
    if d_end < p.goal_tolerance:
        return STOP, n - 1
    hi = min(n, progress + p.search_window)
    seg = path_xy[progress:hi]
    d = np.hypot(seg[:, 0] - pose.x, seg[:, 1] - pose.y)
    near = progress + int(np.argmin(d))
    ahead = path_xy[near:]
    da = np.hypot(ahead[:, 0] - pose.x, ahead[:, 1] - pose.y)
    far = np.nonzero(da >= p.lookahead)[0]
    target = ahead[far[0]] if far.size else end
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    dx, dy = target[0] - pose.x, target[1] - pose.y
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    heading_err = math.atan2(ly, lx)
    if abs(heading_err) > p.turn_in_place:
        return VelocityCommand(0.0, math.copysign(p.omega_max, heading_err)), near
    l2 = lx * lx + ly * ly
    kappa = 2.0 * ly / l2 if l2 > 1e-12 else 0.0
    v = p.v_max * min(1.0, d_end / p.slow_radius) if p.slow_radius > 0 else p.v_max
    v = max(v, 0.05 * p.v_max)
    if abs(kappa * v) > p.omega_max:
        v = p.omega_max / abs(kappa)
    return VelocityCommand(v, kappa * v), near


class PurePursuit:
    """Controller ``(scan, pose, t) -> VelocityCommand`` following a fixed path (N, 2) (m)."""

    def __init__(self, path_xy: np.ndarray, params: PursuitParams = PursuitParams()):
        self.path_xy = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        if self.path_xy.shape[0] < 1:
            raise ValueError("PurePursuit needs a path with at least one node")
        self.params = params
        self.progress = 0
        self.replans = 0
        self.stop_events = 0

    def __call__(self, scan: Scan, pose: Pose2D, t: float) -> VelocityCommand:
        cmd, self.progress = pure_pursuit_command(self.path_xy, pose, self.progress, self.params)
        return cmd


class AStarPursuit:
    """Pure pursuit on a path that ``plan(start_xy, goal_xy)`` returns on every new goal.

    ``plan`` may return an (N, 2) array or anything with ``.path_xy`` (a GlobalPlan), so
    ``GlobalPlanner(grid, radius, cfg).plan`` plugs in directly. The exact goal is appended
    when the path ends elsewhere (at the goal cell's centre).
    """

    def __init__(self, plan: Callable[[tuple[float, float], tuple[float, float]], object],
                 params: PursuitParams = PursuitParams()):
        self.plan = plan
        self.params = params
        self.follower: PurePursuit | None = None
        self.replans = 0
        self.stop_events = 0

    def set_goal(self, pose: Pose2D, goal_xy: tuple[float, float]) -> None:
        result = self.plan((pose.x, pose.y), tuple(goal_xy))
        path = np.asarray(getattr(result, "path_xy", result), dtype=np.float64).reshape(-1, 2)
        goal = np.asarray(goal_xy, dtype=np.float64)
        if path.shape[0] == 0 or not np.array_equal(path[-1], goal):
            # A grid path ends at the goal cell's centre; stop tolerance is about the goal itself.
            path = np.vstack([path, goal])
        self.follower = PurePursuit(path, self.params)

    def __call__(self, scan: Scan, pose: Pose2D, t: float) -> VelocityCommand:
        if self.follower is None:
            return STOP
        return self.follower(scan, pose, t)
