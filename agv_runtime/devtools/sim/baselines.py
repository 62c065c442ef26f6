"""Baseline controllers for the navigation benchmark (bench-nav, issue 7).

``PurePursuit``: follow a given path (the raw A* path, (N, 2) metres, map frame) with the
classic pure-pursuit law; it ignores the scan (the safety supervisor that wraps every planner
in bench-nav is what stops it). ``AStarPursuit`` plans that path itself with a callable on each
new goal. Both are deterministic: their only state is the progress index along the path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agv_runtime.planning.obstacle_memory import ObstacleMemory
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
        result = self.plan((pose.x, pose.y), (goal_xy[0], goal_xy[1]))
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


# --------------------------------------------------------------------------------------------
# Baselines inside the runtime: planners that stand in for HybridPlanner in RuntimeCore, so the
# pose estimator, the safety supervisor, the kinematics and the plan delivery stay identical and
# only the per-period command differs (bench-nav compares like with like).


class _PlanFollower:
    """Common part of the baseline planners: the HybridPlanner interface RuntimeCore uses
    (``install_plan``, ``cancel``, ``step(scan, pose, t) -> StepResult``), the same
    acceleration limit (robot.acc_max, robot.alpha_max per period) and the same goal test
    (|RG| < planner.local.goal_tolerance on the plan's last point). No replanning: a baseline
    never raises a ReplanRequest."""

    name = "baseline"
    memory: ObstacleMemory | None = None  # baselines keep no obstacle memory

    def __init__(self, cfg):
        self.cfg = cfg
        self.period = float(cfg.control.period)
        self.goal_tolerance = float(cfg.planner.local.goal_tolerance)
        self.path: np.ndarray | None = None
        self.plan = None
        self.plan_id = 0
        self.reached = False
        self._pending = None
        self._cancel = False
        self._previous = STOP

    def install_plan(self, plan, is_replan=None) -> int:
        self.plan_id += 1
        self._pending = plan
        return self.plan_id

    def cancel(self) -> None:
        self._pending = None
        self._cancel = True

    def replan_failed(self, t: float) -> None:
        """Baselines never ask for a replan."""

    def _take_pending(self) -> None:
        if self._cancel and self._pending is None:
            self.path, self.plan, self.reached = None, None, False
        self._cancel = False
        if self._pending is None:
            return
        plan, self._pending = self._pending, None
        path = np.asarray(plan.path_xy, dtype=np.float64).reshape(-1, 2)
        goal = np.asarray(plan.key_points_xy, dtype=np.float64)[-1]
        if path.shape[0] == 0 or not np.array_equal(path[-1], goal):
            path = np.vstack([path, goal])
        self.plan, self.path, self.reached = plan, path, False
        self._on_new_path()

    def _on_new_path(self) -> None:
        pass

    def _command(self, scan: Scan, pose: Pose2D, t: float) -> tuple[VelocityCommand, str]:
        raise NotImplementedError

    def step(self, scan: Scan, pose: Pose2D, t: float, perception=None):
        from agv_runtime.planning.hybrid import GOAL_REACHED, IDLE, TRACKING, LocalDiagnostics, StepResult
        from agv_runtime.planning.velocity import limit_acceleration

        self._take_pending()
        if self.path is None:
            self._previous = STOP
            return StepResult(STOP, LocalDiagnostics(t=t, status=IDLE))
        gx, gy = self.path[-1]
        dist = math.hypot(gx - pose.x, gy - pose.y)
        if self.reached or dist < self.goal_tolerance:
            self.reached = True
            self._previous = STOP
            return StepResult(STOP, LocalDiagnostics(t=t, status=GOAL_REACHED, plan_id=self.plan_id,
                                                     dist_to_goal=dist, subgoal_xy=(float(gx), float(gy))))
        raw, mode = self._command(scan, pose, t)
        r = self.cfg.robot
        cmd = limit_acceleration(raw, self._previous, r.acc_max, r.alpha_max, self.period)
        self._previous = cmd
        return StepResult(cmd, LocalDiagnostics(t=t, status=TRACKING, mode=mode, plan_id=self.plan_id,
                                                dist_to_goal=dist, raw_command=raw))


class PursuitPlanner(_PlanFollower):
    """Baseline 1: the raw safe-A* path (every cell, no key points) followed by pure pursuit
    (lookahead ``lookahead`` m, robot.v_max, robot.omega_max). It does not look at the scan;
    the safety supervisor is what stops it in front of an unknown obstacle."""

    name = "astar_pursuit"

    def __init__(self, cfg, lookahead: float = 0.8):
        super().__init__(cfg)
        self.params = PursuitParams(lookahead=lookahead, v_max=cfg.robot.v_max, omega_max=cfg.robot.omega_max,
                                    goal_tolerance=self.goal_tolerance)
        self.progress = 0

    def _on_new_path(self) -> None:
        self.progress = 0

    def _command(self, scan, pose, t):
        cmd, self.progress = pure_pursuit_command(self.path, pose, self.progress, self.params)
        return cmd, "pursuit"


class DwaFollower(_PlanFollower):
    """Baseline 2: a classic DWA (agv_runtime.planning.dwa, Fox et al. 1997) steering toward a
    carrot on the same safe-A* path: the first path node ``carrot`` m (straight-line) beyond the
    nearest node, progress along the path never going back; the path's end near the goal. This
    is the usual "global path + DWA" arrangement; DWA sees the scan, so it avoids unknown
    obstacles itself but knows nothing of key points or windows."""

    name = "dwa"

    def __init__(self, cfg, carrot: float = 1.5, search_window: int = 400):
        super().__init__(cfg)
        from agv_runtime.planning.dwa import DwaPlanner

        r = cfg.robot
        # The disk DWA keeps clear of is the safety stop zone's (robot.radius +
        # safety.lateral_margin + safety.stop_distance), so it never plans into a stop.
        pad = cfg.safety.lateral_margin + cfg.safety.stop_distance
        self.dwa = DwaPlanner(r.radius + pad, r.v_max, r.omega_max, r.acc_max, r.alpha_max, cfg.control.period)
        self.carrot = float(carrot)
        self.search_window = int(search_window)
        self.progress = 0

    def _on_new_path(self) -> None:
        self.progress = 0

    def carrot_point(self, pose: Pose2D) -> np.ndarray:
        path = self.path
        assert path is not None  # step() drives only with a plan installed
        hi = min(path.shape[0], self.progress + self.search_window)
        seg = path[self.progress:hi]
        self.progress += int(np.argmin(np.hypot(seg[:, 0] - pose.x, seg[:, 1] - pose.y)))
        ahead = path[self.progress:]
        far = np.nonzero(np.hypot(ahead[:, 0] - pose.x, ahead[:, 1] - pose.y) >= self.carrot)[0]
        return ahead[far[0]] if far.size else path[-1]

    def measured_velocity(self, pose: Pose2D, t: float) -> VelocityCommand:
        """(v, omega) from the pose estimate's change since the previous step: the dynamic
        window is centred on what the robot does (a safety stop holds it), not on what was
        last asked for."""
        last, self._last = getattr(self, "_last", None), (pose, t)
        if last is None or t <= last[1]:
            return STOP
        p0, dt = last[0], t - last[1]
        c, s = math.cos(p0.theta), math.sin(p0.theta)
        v = (c * (pose.x - p0.x) + s * (pose.y - p0.y)) / dt
        w = math.atan2(math.sin(pose.theta - p0.theta), math.cos(pose.theta - p0.theta)) / dt
        return VelocityCommand(max(0.0, v), w)

    def _command(self, scan, pose, t):
        current = self.measured_velocity(pose, t)
        cx, cy = self.carrot_point(pose)
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        dx, dy = cx - pose.x, cy - pose.y
        goal_robot = (c * dx + s * dy, -s * dx + c * dy)
        return self.dwa.plan(scan, goal_robot, current), "dwa"


PLANNERS = ("hybrid", "astar_pursuit", "dwa")


def make_core(cfg, grid, planner: str = "hybrid", global_planner=None):
    """A RuntimeCore whose per-period planner is ``planner``: "hybrid" (the paper's, as on the
    robot), "astar_pursuit" or "dwa" (the baselines above, swapped in for HybridPlanner so that
    everything else in the tick is the same code)."""
    from agv_runtime.runtime.core import RuntimeCore

    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r} (expected one of {', '.join(PLANNERS)})")
    if planner == "astar_pursuit":
        return RuntimeCore(cfg, grid, global_planner, planner=PursuitPlanner(cfg))
    if planner == "dwa":
        return RuntimeCore(cfg, grid, global_planner, planner=DwaFollower(cfg))
    return RuntimeCore(cfg, grid, global_planner)
