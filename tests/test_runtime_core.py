"""RuntimeCore: the deterministic tick shared by the live runtime, the simulator and replay.

A closed loop in simulated time: the simulator's ray caster makes scans, its robot model turns
the core's wheel speeds into motion, and wheel travel comes back as odometry, as on the robot.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from agv_runtime.config import load_config
from agv_runtime.control.safety import Health, StopReason
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, step_robot
from agv_runtime.devtools.sim.world import BoxObstacle, World
from agv_runtime.planning.map_io import load_map
from agv_runtime.runtime.core import (
    CoreEventKind,
    EStop,
    GoalRequest,
    Release,
    RuntimeCore,
    RuntimeMode,
    SetPose,
    TickInputs,
)
from agv_runtime.types import Pose2D, Scan, WheelOdometry

REPO = Path(__file__).resolve().parents[1]


def make(goal=(14.0, 8.0), extra=()):
    cfg = load_config(REPO / "config" / "sim.yaml", ["mission.initial_pose=[2.0, 8.0, 0.0]", *extra])
    grid = load_map(REPO / "config" / "scenarios" / "maps" / "hall.yaml")
    core = RuntimeCore(cfg, grid)
    world = World(grid, boxes=(BoxObstacle((8.0, 8.0), (1.0, 2.0), 0.0),))
    return cfg, grid, core, world


def run(core, cfg, world, ticks, commands=None, start=Pose2D(2.0, 8.0, 0.0)):
    """Closed loop; returns (outputs, true poses). Plans are computed synchronously and
    delivered before the next tick, as the simulator and replay do."""
    T = cfg.control.period
    geom = DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width, cfg.drives.max_wheel_rad_s, 40.0)
    model = LidarModel.lms111(0.5, 50.0, 0.0)
    rng = np.random.default_rng(0)
    state = RobotState(start)
    outs, poses = [], []
    commands = commands or {}
    for k in range(ticks):
        t = k * T
        sim = simulate_scan(world, state.pose, t, model, rng)
        odom = WheelOdometry(t, state.left_pos_rad * geom.wheel_radius, state.right_pos_rad * geom.wheel_radius)
        out = core.tick(TickInputs(now=t, scan=sim.scan, scan_seq=k, odometry=odom, odometry_seq=k,
                                   commands=tuple(commands.get(k, ()))))
        if out.plan_job is not None:
            core.deliver_plan(core.compute_plan(out.plan_job))
        state, _ = step_robot(state, out.wheels[0], out.wheels[1], T, geom, substeps=4)
        outs.append(out)
        poses.append(state.pose)
    return outs, poses


def test_reaches_goal_around_unknown_box_and_is_deterministic():
    cfg, grid, core, world = make()
    outs, poses = run(core, cfg, world, 800, {0: [GoalRequest(14.0, 8.0)]})
    final = poses[-1]
    assert math.hypot(final.x - 14.0, final.y - 8.0) < cfg.planner.local.goal_tolerance + 0.05
    assert outs[-1].mode is RuntimeMode.ARRIVED
    assert any(e.kind is CoreEventKind.GOAL_REACHED for o in outs for e in o.events)
    # The robot went around the box (it sits on the straight line y = 8).
    ys = np.array([p.y for p in poses if 7.0 < p.x < 9.0])
    assert ys.size and np.all(np.abs(ys - 8.0) > 1.0 + cfg.robot.radius - 0.3)
    # Same inputs, same commands, bit for bit.
    cfg2, _, core2, world2 = make()
    outs2, _ = run(core2, cfg2, world2, 800, {0: [GoalRequest(14.0, 8.0)]})
    assert [(o.command.v, o.command.omega) for o in outs] == [(o.command.v, o.command.omega) for o in outs2]


def test_estop_holds_until_release_and_goal_in_obstacle_is_rejected():
    cfg, grid, core, world = make()
    outs, _ = run(core, cfg, world, 120, {0: [GoalRequest(14.0, 8.0)], 40: [EStop("test")], 80: [Release()]})
    assert outs[30].command.v > 0.0
    held = outs[40:80]
    assert all(o.command.v == 0.0 and o.command.omega == 0.0 for o in held)
    assert all(o.safety.health == Health.ESTOP and StopReason.ESTOP in o.safety.reasons for o in held)
    assert outs[-1].command.v > 0.0  # released, healthy again after resume_delay
    # A goal inside a wall is refused with the planner's reason, and the robot stays idle.
    cfg, grid, core, world = make()
    outs, _ = run(core, cfg, world, 5, {0: [GoalRequest(0.02, 0.02)]})
    rejected = [e for o in outs for e in o.events if e.kind is CoreEventKind.GOAL_REJECTED]
    assert rejected and rejected[0].startswith("goal rejected: ")  # the text logs carry
    assert outs[-1].mode is RuntimeMode.IDLE and outs[-1].command.v == 0.0


def test_no_scan_means_stop():
    cfg, grid, core, world = make()
    out = core.tick(TickInputs(now=0.0, odometry=WheelOdometry(0.0, 0.0, 0.0), odometry_seq=0,
                               commands=(GoalRequest(14.0, 8.0),)))
    assert out.command.v == 0.0 and StopReason.NO_SCAN in out.safety.reasons
    assert out.plan_job is not None and out.plan_job.goal_xy == (14.0, 8.0)


def test_localization_lost_stops_the_robot_and_recovery_releases_it():
    """Issue 8: low localizer confidence for localization.lost_time -> the safety supervisor
    holds the wheels with reason localization_lost; good matches again -> it lets go."""
    cfg, grid, core, world = make(extra=("localization.method=scan_match",))
    model = LidarModel.lms111(0.5, 50.0, 0.0)
    rng = np.random.default_rng(1)
    pose = Pose2D(5.0, 8.0, 0.3)
    core.tick(TickInputs(now=0.0, odometry=WheelOdometry(0.0, 0.0, 0.0), odometry_seq=0,
                         commands=(SetPose(pose),)))
    T = cfg.control.period
    lost_time = cfg.localization.lost_time
    outs = []
    for k in range(1, int((lost_time + 4.0) / T)):
        t = k * T
        scan = simulate_scan(world, pose, t, model, rng).scan
        blind = 0.5 <= t < lost_time + 2.0
        if blind:  # a covered LiDAR: no returns at all
            scan = Scan(scan.stamp, scan.angle_min, scan.angle_increment, np.full(scan.count, scan.range_max),
                        np.zeros(scan.count, bool), scan.range_max, scan.range_min)
        outs.append((t, blind, core.tick(TickInputs(now=t, scan=scan, scan_seq=k,
                                                     odometry=WheelOdometry(t, 0.0, 0.0), odometry_seq=k))))
    lost = [t for t, _, o in outs if StopReason.LOCALIZATION_LOST in o.safety.reasons]
    assert lost, "a blind LiDAR must end in localization_lost"
    assert min(lost) >= 0.5 + lost_time - 1e-6  # not before confidence was low for lost_time
    assert all(o.command == o.safety.limit(o.planner_command) and not o.safety.allowed
               for t, _, o in outs if t in lost)
    assert outs[-1][2].safety.health == Health.OK and not outs[-1][2].localization.get("lost")
