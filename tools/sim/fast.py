"""Fast lockstep simulation: controller, world, robot, LiDAR and collision in simulated time.

No sockets, no clock: tick k happens at simulated t = k * period. Each tick: ray-cast a scan at
the robot's pose (stamp t), check the goal, ask the controller for a command, turn it into wheel
speeds, drive the robot for one period in sub-steps and check every sub-step for contact. The
same world, start, goals, settings, seed and controller give the same result bit for bit (only
the wall-clock tick timings differ). Units: metres, radians, seconds; map frame.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol, Sequence

import numpy as np

from agv_runtime.types import Pose2D, Scan, VelocityCommand
from tools.sim.collision import ClearanceField, check_motion
from tools.sim.raycast import LidarModel, simulate_scan
from tools.sim.robot import DriveGeometry, RobotState, body_to_wheels, step_robot
from tools.sim.scenario import Scenario, SimSummary
from tools.sim.world import World


class Controller(Protocol):
    """What the runner drives: ``controller(scan, pose, t) -> VelocityCommand``.

    Optional members, used when present: ``set_goal(pose, goal_xy)`` (called before the first
    tick and whenever the runner moves on to the next goal), and integer counters ``replans``
    and ``stop_events`` (read at the end for the summary).
    """

    def __call__(self, scan: Scan, pose: Pose2D, t: float) -> VelocityCommand: ...


@dataclass(frozen=True)
class FastSettings:
    """Runner settings. ``period``: control period T (s); ``robot_radius`` (m) for collision and
    clearance; ``goal_tolerance`` (m): a goal counts as reached when the centre is nearer;
    ``sample_step_m``: the most the robot and any obstacle may move relative to each other
    between two collision samples (m); ``stop_on_collision``: end the run at the first contact;
    ``seed``: LiDAR noise; ``to_wheels``: (cmd, drive) -> (left, right) rad/s."""

    period: float = 0.05
    robot_radius: float = 0.25
    goal_tolerance: float = 0.2
    drive: DriveGeometry = DriveGeometry()
    lidar: LidarModel = LidarModel()
    seed: int = 0
    sample_step_m: float = 0.01
    max_substeps: int = 200
    stop_on_collision: bool = True
    to_wheels: Callable[[VelocityCommand, DriveGeometry], tuple[float, float]] = body_to_wheels


@dataclass
class FastResult:
    """The summary plus the recorded run: tick times (s), poses at the ticks [x, y, theta],
    commands [v, omega], the densely sampled ``track`` [t, x, y, theta] (all sub-steps), the
    times the goals were reached, and where the first contact happened (if any)."""

    summary: SimSummary
    times: np.ndarray
    poses: np.ndarray
    commands: np.ndarray
    track: np.ndarray
    goal_times: list[float] = field(default_factory=list)
    contact: Optional[tuple[float, float, float]] = None  # (t, x, y)


def run_fast(world: World, start: Pose2D, goals: Sequence[tuple[float, float]], controller: Controller,
             settings: FastSettings, time_limit: float) -> FastResult:
    """Run ``controller`` from ``start`` through ``goals`` in turn until all are reached, the
    robot collides (with ``stop_on_collision``) or ``time_limit`` (s, simulated) passes."""
    if not goals:
        raise ValueError("run_fast needs at least one goal")
    rng = np.random.default_rng(settings.seed)
    field_ = ClearanceField(world, settings.robot_radius)
    T = settings.period
    drive = settings.drive
    obstacle_speed = world.max_obstacle_speed()
    state = RobotState(start)
    goal_idx = 0
    set_goal = getattr(controller, "set_goal", None)
    if set_goal is not None:
        set_goal(start, tuple(goals[0]))

    first = check_motion(field_, np.array([[start.x, start.y, start.theta]]), np.array([0.0]))
    min_clear = first.min_clearance
    contact = (0.0, start.x, start.y) if first.collided else None
    times, poses, cmds, tick_ms = [], [], [], []
    track = [np.array([[0.0, start.x, start.y, start.theta]])]
    path_len = 0.0
    goal_times: list[float] = []
    n_ticks = int(math.floor(time_limit / T + 1e-9))
    t = 0.0
    k = 0
    while contact is None or not settings.stop_on_collision:
        t = k * T
        pose = state.pose
        gx, gy = goals[goal_idx]
        if math.hypot(gx - pose.x, gy - pose.y) < settings.goal_tolerance:
            goal_times.append(t)
            goal_idx += 1
            if goal_idx == len(goals):
                break
            if set_goal is not None:
                set_goal(pose, tuple(goals[goal_idx]))
        if k >= n_ticks:
            break
        sim = simulate_scan(world, pose, t, settings.lidar, rng)
        t0 = time.perf_counter()
        cmd = controller(sim.scan, pose, t)
        tick_ms.append((time.perf_counter() - t0) * 1e3)
        left, right = settings.to_wheels(cmd, drive)
        wheel_peak = max(abs(left), abs(right), abs(state.left_rad_s), abs(state.right_rad_s))
        travel = (wheel_peak * drive.wheel_radius + obstacle_speed) * T
        n = min(settings.max_substeps, max(1, math.ceil(travel / settings.sample_step_m)))
        state, sub = step_robot(state, left, right, T, drive, substeps=n)
        sub_t = t + T * np.arange(1, n + 1) / n
        chk = check_motion(field_, sub[1:], sub_t)
        min_clear = min(min_clear, chk.min_clearance)
        seg = np.diff(sub[:, :2], axis=0)
        path_len += float(np.hypot(seg[:, 0], seg[:, 1]).sum())
        times.append(t)
        poses.append((pose.x, pose.y, pose.theta))
        cmds.append((cmd.v, cmd.omega))
        track.append(np.column_stack([sub_t, sub[1:]]))
        if chk.collided and contact is None:
            c = sub[1 + chk.first_contact_index]
            contact = (chk.first_contact_time, float(c[0]), float(c[1]))
        k += 1

    reached = goal_idx == len(goals)
    end_t = goal_times[-1] if reached else (contact[0] if contact and settings.stop_on_collision else k * T)
    ms = np.asarray(tick_ms) if tick_ms else np.zeros(1)
    summary = SimSummary(
        reached=reached,
        collision=contact is not None,
        time_s=float(end_t),
        path_length_m=path_len,
        min_clearance_m=float(min_clear),
        ticks=len(times),
        tick_ms_p50=float(np.percentile(ms, 50)),
        tick_ms_p99=float(np.percentile(ms, 99)),
        replans=int(getattr(controller, "replans", 0)),
        stop_events=int(getattr(controller, "stop_events", 0)),
        extra={"goals_reached": len(goal_times)},
    )
    return FastResult(
        summary=summary,
        times=np.asarray(times, dtype=np.float64),
        poses=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
        commands=np.asarray(cmds, dtype=np.float64).reshape(-1, 2),
        track=np.vstack(track),
        goal_times=goal_times,
        contact=contact,
    )


def settings_for(scn: Scenario, cfg=None, seed: int = 0, **kw) -> FastSettings:
    """FastSettings from a scenario and (optionally) a runtime Config: period, robot radius,
    goal tolerance, wheel geometry and the scenario's LiDAR (mount and orientation from
    ``cfg.lidar``)."""
    if cfg is None:
        return FastSettings(lidar=scn.lidar.model(), seed=seed, **kw)
    li = cfg.lidar
    return FastSettings(
        period=cfg.control.period,
        robot_radius=cfg.robot.radius,
        goal_tolerance=cfg.planner.local.goal_tolerance,
        drive=DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width),
        lidar=scn.lidar.model(mount=Pose2D(li.mount_x, li.mount_y, li.mount_yaw), upside_down=li.upside_down),
        seed=seed,
        **kw,
    )


def run_scenario_fast(scn: Scenario, grid, controller: Controller, settings: FastSettings) -> FastResult:
    """:func:`run_fast` on a loaded scenario and its (already loaded) map ``grid``."""
    return run_fast(scn.world(grid), scn.start, scn.goals, controller, settings, scn.time_limit)
