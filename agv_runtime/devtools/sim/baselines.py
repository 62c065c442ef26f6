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
from typing import Optional

import numpy as np

from agv_runtime.control.fields import FieldSet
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


# m: the DWA keeps its speeds' protective fields clear of the returns by this much (1.5 sigma of
# the simulated LiDAR's range noise; 0.03 closed doorways of 2 (r + 0.05) m: the posts sit
# 0.03 m outside the creep range's field).
FIELD_NOISE_MARGIN = 0.015


@dataclass(frozen=True)
class MoveBaseParams:
    """move_base's arrangement around the DWA (units: s, m, rad).

    ``planner_period``: the global plan is recomputed this often (move_base's planner_frequency
    = 1 / this) while the obstacle layer has changed, with its cells marked (the global
    costmap); ``controller_patience``: no admissible trajectory this long starts a recovery;
    ``oscillation_timeout`` / ``oscillation_distance``: not having moved that far for that long
    starts one too; ``max_recoveries``: recoveries in a row (each one a replan and a full turn on
    the spot, rotate_recovery; every second one first clears the obstacle layer, the aggressive
    reset) before the goal is given up; ``rotate_speed`` (rad/s) of rotate_recovery (capped at
    robot.omega_max). ``search_window``: path nodes ahead of the last progress index searched
    for the nearest one."""

    planner_period: float = 1.0
    controller_patience: float = 3.0
    oscillation_timeout: float = 10.0
    oscillation_distance: float = 0.5
    max_recoveries: int = 4
    rotate_speed: float = 0.8
    search_window: int = 400


class DwaFollower(_PlanFollower):
    """Baseline 2: move_base with dwa_local_planner (agv_runtime.planning.dwa).

    The global path (safe A* on the map) is re-planned every ``planner_period`` with the cells of
    an obstacle layer marked (:class:`~agv_runtime.planning.obstacle_memory.ObstacleMemory`,
    marked by returns and cleared by rays: move_base's global costmap); the DWA follows the part
    of it inside its rolling local costmap (the scan's returns) and avoids what the scan shows.
    No admissible trajectory for ``controller_patience`` s, or no progress, runs move_base's
    recoveries (replan, clear, rotate on the spot); after ``max_recoveries`` of them in a row the
    goal fails with that reason. The window is centred on the measured velocity
    (``measured_source``: a callable returning the wheel-odometry velocity; make_core wires the
    core's), like DWA on odometry."""

    name = "dwa"

    def __init__(self, cfg, grid, params=None, move_base: MoveBaseParams = MoveBaseParams()):
        super().__init__(cfg)
        from agv_runtime.planning.dwa import DwaParams, DwaPlanner, OscillationGuard
        from agv_runtime.planning.obstacle_memory import ObstacleMemory

        r = cfg.robot
        fc = cfg.safety.fields
        padding = (tuple(fc.speed_ranges), tuple(fc.lateral_margins)) if fc.enabled else None
        self.dwa = DwaPlanner(r.radius, r.v_max, r.omega_max, r.acc_max, r.alpha_max, cfg.control.period,
                              params if params is not None else DwaParams(), speed_padding=padding)
        p = self.dwa.params
        self.oscillation = OscillationGuard(p.min_vel_trans, p.oscillation_reset_dist, p.oscillation_reset_angle)
        self.mb = move_base
        self.memory: ObstacleMemory = ObstacleMemory(grid, cfg.planner.memory, cfg.planner.global_.unknown_is_obstacle)
        self.measured_source: Optional[Callable[[], VelocityCommand]] = None
        # The protective fields the supervisor will apply (None when safety.fields is off).
        self.fields = FieldSet.from_config(cfg) if cfg.safety.fields.enabled else None
        self.progress = 0
        self._pending_is_goal = True
        self._memory_stamp: Optional[float] = None
        self._reset_goal_state()

    def _reset_goal_state(self) -> None:
        self._last_valid: Optional[float] = None  # time of the last admissible trajectory
        self._osc_pose: Optional[tuple[float, float, float]] = None  # (x, y, t) where the robot last was oscillation_distance away
        self._recoveries = 0
        self._rotating: Optional[list[float]] = None  # [turned so far (rad), last heading] while rotate_recovery runs
        self._recovery_reason = ""
        self._failed = ""
        self._replan_t = -math.inf
        self._replan_version = -1
        self._replan_now = ""
        self.oscillation.reset()

    def _on_new_path(self) -> None:
        self.progress = 0
        if self.plan is not None and self._pending_is_goal:
            self._reset_goal_state()

    def install_plan(self, plan, is_replan=None) -> int:
        self._pending_is_goal = not bool(is_replan)
        return super().install_plan(plan, is_replan)

    def cancel(self) -> None:
        super().cancel()
        self._reset_goal_state()

    def replan_failed(self, t: float) -> None:
        """The global planner found no path on the marked layer: keep the old one (move_base
        keeps its last plan until planner_patience; the stall watch starts the recoveries)."""

    # ------------------------------------------------------------------ helpers
    def _current_velocity(self) -> VelocityCommand:
        if self.measured_source is None:
            return self._previous
        m = self.measured_source()
        return VelocityCommand(max(0.0, float(m.v)), float(m.omega))

    def _local_path(self, pose: Pose2D) -> np.ndarray:
        """The global path from its node nearest the robot to where it leaves the local costmap,
        in the robot frame (M, 2)."""
        path = self.path
        assert path is not None  # step() drives only with a plan installed
        hi = min(path.shape[0], self.progress + self.mb.search_window)
        seg = path[self.progress:hi]
        self.progress += int(np.argmin(np.hypot(seg[:, 0] - pose.x, seg[:, 1] - pose.y)))
        ahead = path[self.progress:]
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        dx, dy = ahead[:, 0] - pose.x, ahead[:, 1] - pose.y
        local = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)
        hw = self.dwa.params.costmap_half_width
        outside = np.nonzero((np.abs(local[:, 0]) > hw) | (np.abs(local[:, 1]) > hw))[0]
        return local[:outside[0]] if outside.size and outside[0] > 0 else local[:1] if outside.size else local

    def _remember(self, scan: Scan, pose: Pose2D, perception) -> None:
        if scan.stamp == self._memory_stamp:
            return
        self._memory_stamp = scan.stamp
        skip = None
        if perception is not None:
            # Returns of tracked moving people clear but do not mark (no trail in the layer).
            people = np.asarray(perception.people, dtype=np.float64)
            # Rows are [x, y, vx, vy, radius, ...] (5 or more columns, see robust.Perception).
            for x, y, _, _, r in (people.reshape(people.shape[0], -1)[:, :5] if people.size else ()):
                self.memory.clear_disk(float(x), float(y), float(r) + 0.1)
            skip = perception.moving_beams
        self.memory.update(scan, pose, skip)

    def _start_recovery(self, pose: Pose2D, t: float, reason: str) -> None:
        self._recoveries += 1
        if self._recoveries > self.mb.max_recoveries:
            self._failed = f"dwa: {reason}, {self.mb.max_recoveries} recoveries did not help"
            return
        if self._recoveries % 2 == 0:  # aggressive reset: forget the obstacle layer
            g = self.memory.grid
            self.memory.clear_disk(pose.x, pose.y, math.hypot(g.width, g.height) * g.resolution)
        self._rotating = [0.0, pose.theta]
        self._recovery_reason = reason
        self._replan_now = "recovery"

    def step(self, scan: Scan, pose: Pose2D, t: float, perception=None):
        from agv_runtime.planning.hybrid import (
            FAILED,
            GOAL_REACHED,
            IDLE,
            RECOVERING,
            TRACKING,
            LocalDiagnostics,
            ReplanRequest,
            StepResult,
        )
        from agv_runtime.planning.velocity import limit_acceleration

        self._take_pending()
        self._remember(scan, pose, perception)
        if self.path is None:
            self._previous = STOP
            return StepResult(STOP, LocalDiagnostics(t=t, status=IDLE))
        gx, gy = self.path[-1]
        dist = math.hypot(gx - pose.x, gy - pose.y)
        base = dict(t=t, plan_id=self.plan_id, dist_to_goal=dist, subgoal_xy=(float(gx), float(gy)), mode="dwa")
        if self.reached or dist < self.goal_tolerance:
            self.reached = True
            self._previous = STOP
            return StepResult(STOP, LocalDiagnostics(status=GOAL_REACHED, **base))
        if self._failed:
            self._previous = STOP
            return StepResult(STOP, LocalDiagnostics(status=FAILED, failure=self._failed, **base))
        mb = self.mb
        if self._last_valid is None:
            self._last_valid = t
        if self._osc_pose is None or math.hypot(pose.x - self._osc_pose[0], pose.y - self._osc_pose[1]) >= mb.oscillation_distance:
            if self._osc_pose is not None and self._recovery_reason == "no progress":
                self._recoveries = 0
            self._osc_pose = (pose.x, pose.y, t)
        status, recovery, admissible = TRACKING, "", 0
        if self._rotating is not None:
            turned = self._rotating
            turned[0] += abs(math.atan2(math.sin(pose.theta - turned[1]), math.cos(pose.theta - turned[1])))
            turned[1] = pose.theta
            if turned[0] >= 2.0 * math.pi:
                self._rotating = None
                self.oscillation.reset()
                self._replan_now = "recovery"
                self._last_valid = t
                self._osc_pose = (pose.x, pose.y, t)
        if self._rotating is not None:
            raw = VelocityCommand(0.0, min(mb.rotate_speed, self.cfg.robot.omega_max))
            status, recovery = RECOVERING, "rotate"
        else:
            local = self._local_path(pose)
            near_goal = dist <= self.dwa.params.forward_point_distance
            points = scan.points()
            # Speeds whose protective field (lengthened as after a stop) already holds returns
            # would be stopped by the supervisor: not candidates.
            v_cap = math.inf
            if self.fields is not None and points.shape[0]:
                # Returns pulled FIELD_NOISE_MARGIN closer: a return flickering on the field's
                # edge (range noise) would stop the robot and hold it for safety.resume_delay.
                rng = np.maximum(np.hypot(points[:, 0], points[:, 1]), 1e-9)
                near = points * np.maximum(1.0 - FIELD_NOISE_MARGIN / rng, 0.0)[:, None]
                v_cap = self.fields.max_field_speed(near, latched=True)
            choice = self.dwa.evaluate(points, local, self._current_velocity(), self.oscillation.allowed(pose),
                                       near_goal, v_cap)
            raw, admissible = choice.command, choice.admissible
            if choice.valid:
                self._last_valid = t
                self.oscillation.chosen(raw, pose)
                if self._recovery_reason == "no admissible trajectory":
                    self._recoveries = 0
            elif t - self._last_valid >= mb.controller_patience:
                self._start_recovery(pose, t, "no admissible trajectory")
            if self._rotating is None and not self._failed and t - self._osc_pose[2] >= mb.oscillation_timeout:
                self._start_recovery(pose, t, "no progress")
            if self._failed:
                self._previous = STOP
                return StepResult(STOP, LocalDiagnostics(status=FAILED, failure=self._failed, **base))
        request = None
        version = self.memory.version
        reason = self._replan_now
        if not reason and t - self._replan_t >= mb.planner_period and version != self._replan_version:
            reason = "memory"
        if reason:
            request = ReplanRequest((pose.x, pose.y), (float(gx), float(gy)), self.memory.occupied_xy(), reason, t)
            self._replan_t, self._replan_version, self._replan_now = t, version, ""
        r = self.cfg.robot
        cmd = limit_acceleration(raw, self._previous, r.acc_max, r.alpha_max, self.period)
        self._previous = cmd
        return StepResult(cmd, LocalDiagnostics(status=status, recovery=recovery,
                                                recovery_reason=self._recovery_reason if recovery else "",
                                                admissible=admissible, raw_command=raw, replan_request=request,
                                                replan_reason=reason, **base))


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
        follower = DwaFollower(cfg, grid)
        core = RuntimeCore(cfg, grid, global_planner, planner=follower)
        # The window is centred on the wheel-odometry velocity the core measures each tick
        # (before the planner steps), as dwa_local_planner reads odometry.
        follower.measured_source = lambda: core.measured
        return core
    return RuntimeCore(cfg, grid, global_planner)
