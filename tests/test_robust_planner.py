"""The robust profile end to end in the lockstep simulator: replanning on the obstacle memory,
recoveries with a budget and a failed goal with its reason, determinism."""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.config import load_config
from agv_runtime.devtools.sim.fast import CoreSettings, run_core
from agv_runtime.devtools.sim.raycast import LidarModel
from agv_runtime.devtools.sim.world import BoxObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.runtime.core import CoreEventKind
from agv_runtime.shipped import default_sim_config
from agv_runtime.types import Pose2D

RES = 0.05


def two_aisles() -> GridMap:
    """16 x 7 m hall split by a rack (y 3.2..3.8, x 3..13): two aisles joined at both ends."""
    occ = np.zeros((int(7 / RES), int(16 / RES)), dtype=np.int8)
    occ[0, :] = occ[-1, :] = 100
    occ[:, 0] = occ[:, -1] = 100
    occ[int(3.2 / RES):int(3.8 / RES), int(3.0 / RES):int(13.0 / RES)] = 100
    return GridMap(occ, RES, 0.0, 0.0, name="two_aisles")


def settings() -> CoreSettings:
    return CoreSettings(lidar=LidarModel.lms111(0.5, 50.0, 0.01), seed=1)


def cfg(*extra):
    return load_config(default_sim_config(), ["mission.initial_pose=[1.5, 1.6, 0.0]", *extra])


def test_an_aisle_blocked_by_an_unknown_wall_is_left_for_the_other_one():
    grid = two_aisles()
    # The lower aisle (y 0..3.2) is walled off at x = 8 by boxes the map does not have.
    wall = BoxObstacle((8.0, 1.6), (0.4, 3.2))
    world = World(grid, (wall,))
    res = run_core(world, Pose2D(1.5, 1.6, 0.0), [(14.5, 1.6)], cfg(), grid, settings(), 120.0)
    s = res.summary
    assert s.reached and not s.collision, (res.end, res.events[-5:])
    # Replanned on what the memory holds (the wall seen far ahead, or the path running into it).
    assert any(reason in ("blocked", "memory") for reason, _ in res.plans)
    # It went round through the upper aisle.
    assert res.poses[:, 1].max() > 3.8 + 0.25
    assert s.min_clearance_m > 0.0


def test_a_goal_walled_in_by_unknown_obstacles_fails_with_a_reason_after_the_recoveries():
    grid = two_aisles()
    # Both aisles closed at x = 8: the goal cannot be reached; the map says it can.
    world = World(grid, (BoxObstacle((8.0, 1.6), (0.4, 3.2)), BoxObstacle((8.0, 5.4), (0.4, 3.2))))
    c = cfg("planner.recovery.max_attempts=4", "planner.recovery.stall_time=3")
    res = run_core(world, Pose2D(1.5, 1.6, 0.0), [(14.5, 1.6)], c, grid, settings(), 300.0)
    assert not res.summary.reached and res.end == "failed", (res.end, res.events[-5:])
    failure = res.summary.extra["failure"]
    assert "stalled 4 times" in failure or "no progress" in failure
    recoveries = [e for _, e in res.events if getattr(e, "kind", None) is CoreEventKind.RECOVERING]
    kinds = [e.split("(")[1].split(")")[0] for e in recoveries]
    # The order starts afresh after real progress (here: after crossing to the other aisle); the
    # last four, without progress between them, are the whole sequence in order.
    assert kinds[0] == "replan_blocked" and kinds[-4:] == ["replan_blocked", "rotate", "backup", "wait"], kinds
    assert res.times[-1] < 300.0  # it gave up; it did not run out the clock
    assert not res.summary.collision


def test_robust_runs_are_deterministic():
    grid = two_aisles()
    world = World(grid, (BoxObstacle((8.0, 1.6), (0.6, 0.6)),))
    a = run_core(world, Pose2D(1.5, 1.6, 0.0), [(14.5, 1.6)], cfg(), grid, settings(), 60.0)
    b = run_core(world, Pose2D(1.5, 1.6, 0.0), [(14.5, 1.6)], cfg(), grid, settings(), 60.0)
    assert a.summary.reached and np.array_equal(a.commands, b.commands)
    assert [r for r, _ in a.plans] == [r for r, _ in b.plans]


def _line(points, step=0.05):
    """A polyline through ``points`` sampled every ``step`` m, (N, 2)."""
    out = [np.asarray(points[0], dtype=float)[None, :]]
    for a, b in zip(points[:-1], points[1:]):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        n = max(1, int(round(np.hypot(*(b - a)) / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def test_a_periodic_replan_keeps_a_clear_route_unless_the_new_one_is_clearly_shorter():
    from agv_runtime.planning.obstacle_memory import ObstacleMemory
    from agv_runtime.planning.robust import RobustLayer
    from agv_runtime.types import Scan

    occ = np.zeros((int(6 / RES), int(10 / RES)), dtype=np.int8)
    grid = GridMap(occ, RES, 0.0, 0.0, name="hall")
    c = cfg()
    memory = ObstacleMemory(grid, c.planner.memory)
    layer = RobustLayer(grid, c, memory)
    pose = Pose2D(1.0, 3.0, 0.0)
    current = _line([(1.0, 3.0), (9.0, 3.0)])  # 8 m
    layer.new_plan(current, new_goal=True, t=0.0)
    other_gap = _line([(1.0, 3.0), (5.0, 3.6), (9.0, 3.0)])  # 8.1 m, through another gap
    much_shorter = _line([(1.0, 3.0), (7.5, 3.0)])  # 6.5 m < (1 - 0.15) x 8 m
    assert layer.keeps_route(other_gap, "memory", pose, 1.0)
    assert not layer.keeps_route(much_shorter, "memory", pose, 1.0)
    # A blocked path or a recovery always takes the new plan.
    assert not layer.keeps_route(other_gap, "blocked", pose, 1.0)
    assert not layer.keeps_route(other_gap, "recovery", pose, 1.0)
    # An obstacle on the current route: the new route is taken, however long.
    scan = Scan(0.0, 0.0, 0.01, np.array([4.0]), np.array([True]))
    for _ in range(4):
        memory.update(scan, pose)
    assert memory.occupied_count > 0
    assert not layer.keeps_route(other_gap, "memory", pose, 2.0)


def test_the_cells_that_blocked_a_path_are_held_for_the_replans_after_the_memory_drops_them():
    from agv_runtime.planning.obstacle_memory import ObstacleMemory
    from agv_runtime.planning.robust import RobustLayer
    from agv_runtime.types import Scan

    occ = np.zeros((int(6 / RES), int(10 / RES)), dtype=np.int8)
    grid = GridMap(occ, RES, 0.0, 0.0, name="hall")
    c = cfg("planner.recovery.blocked_hold_time=15")
    memory = ObstacleMemory(grid, c.planner.memory)
    layer = RobustLayer(grid, c, memory)
    pose = Pose2D(1.0, 3.0, 0.0)
    layer.new_plan(_line([(1.0, 3.0), (9.0, 3.0)]), new_goal=True, t=0.0)
    scan = Scan(0.0, 0.0, 0.01, np.array([3.0]), np.array([True]))  # a return at (4, 3), on the path
    for _ in range(4):
        memory.update(scan, pose)
    assert layer.path_blocked(pose, 1.0)
    memory.clear_disk(4.0, 3.0, 0.3)  # the memory forgets it (a beam past its edge, a false track)
    assert memory.occupied_count == 0
    near = lambda pts: pts.shape[0] > 0 and bool((np.hypot(pts[:, 0] - 4.0, pts[:, 1] - 3.0) < 0.1).any())  # noqa: E731
    assert near(layer.replan_obstacles(pose, 2.0))  # still stamped for the replan
    assert not near(layer.replan_obstacles(pose, 17.0))  # and gone after the hold


def test_a_person_pacing_across_the_aisle_is_detoured_through_the_other_one():
    from agv_runtime.devtools.sim.world import DynamicObstacle

    grid = two_aisles()
    # Someone walks back and forth across the whole lower aisle at x = 8 and never stops: the
    # robot waits before their walkway, then takes the upper aisle.
    person = DynamicObstacle(radius=0.25, waypoints=((8.0, 0.5), (8.0, 2.7)), speed=1.0, loop=True)
    world = World(grid, dynamic=(person,))
    res = run_core(world, Pose2D(1.5, 1.6, 0.0), [(14.5, 1.6)], cfg(), grid, settings(), 120.0)
    assert res.summary.reached and not res.summary.collision, (res.end, res.events[-5:])
    assert "walkway" in [reason for reason, _ in res.plans]
    assert res.poses[:, 1].max() > 3.8 + 0.25  # through the upper aisle


def test_a_walkway_is_marked_blocked_only_after_a_wait_without_progress():
    from agv_runtime.planning.obstacle_memory import ObstacleMemory
    from agv_runtime.planning.robust import RobustLayer

    occ = np.zeros((int(6 / RES), int(10 / RES)), dtype=np.int8)
    grid = GridMap(occ, RES, 0.0, 0.0, name="hall")
    c = cfg("planner.recovery.walkway_detour_time=8")
    pose = Pose2D(1.0, 3.0, 0.0)
    # [x, y, vx, vy, radius, ax, ay, bx, by, half_width, walk_speed]: pacing across the path at x = 3.
    across = np.array([[3.0, 2.5, 0.0, 1.0, 0.25, 3.0, 2.0, 3.0, 4.0, 0.05, 1.0]])
    beside = across.copy()
    beside[0, [0, 5, 7]] = 6.0
    beside[0, [1, 6, 8]] = [0.5, 0.2, 1.4]  # their walkway ends 1.6 m short of the path

    def layer():
        lay = RobustLayer(grid, c, ObstacleMemory(grid, c.planner.memory))
        lay.new_plan(_line([(1.0, 3.0), (9.0, 3.0)]), new_goal=True, t=0.0)
        return lay

    waiting = layer()
    fired = [t for t in np.arange(0.0, 12.0, 0.5) if waiting._walkway_detour(True, across, 8.0, float(t))]
    assert fired == [8.0]  # once, after 8 s of waiting; the next only after another full wait
    stamped = waiting.replan_obstacles(pose, 8.5)
    on_walkway = np.abs(stamped[:, 0] - 3.0) <= 0.31
    assert on_walkway.all() and stamped[:, 1].min() < 2.1 and stamped[:, 1].max() > 3.9
    assert waiting.replan_obstacles(pose, 8.0 + c.planner.recovery.block_time + 0.1).shape[0] == 0

    driving = layer()  # getting nearer the goal meanwhile: no detour
    assert not any(driving._walkway_detour(True, across, 8.0 - 0.1 * t, float(t)) for t in np.arange(0.0, 12.0, 0.5))
    assert not any(layer()._walkway_detour(True, beside, 8.0, float(t)) for t in np.arange(0.0, 12.0, 0.5))
    assert not any(layer()._walkway_detour(False, across, 8.0, float(t)) for t in np.arange(0.0, 12.0, 0.5))


def test_a_walkway_along_the_path_is_no_reason_to_detour():
    from agv_runtime.planning.obstacle_memory import ObstacleMemory
    from agv_runtime.planning.robust import RobustLayer

    occ = np.zeros((int(6 / RES), int(10 / RES)), dtype=np.int8)
    grid = GridMap(occ, RES, 0.0, 0.0, name="hall")
    c = cfg("planner.recovery.walkway_detour_time=8")
    # Someone pacing along the path, 0.3 m beside it: the lanes let them pass.
    along = np.array([[4.0, 3.3, -1.0, 0.0, 0.25, 2.5, 3.3, 6.5, 3.3, 0.05, 1.0]])
    lay = RobustLayer(grid, c, ObstacleMemory(grid, c.planner.memory))
    lay.new_plan(_line([(1.0, 3.0), (9.0, 3.0)]), new_goal=True, t=0.0)
    assert not any(lay._walkway_detour(True, along, 8.0, float(t)) for t in np.arange(0.0, 12.0, 0.5))


def test_near_the_goal_the_speed_lets_the_tightest_arc_reach_it():
    from agv_runtime.planning.robust import GOAL_ARC_SLACK, RobustLayer

    occ = np.zeros((int(6 / RES), int(10 / RES)), dtype=np.int8)
    grid = GridMap(occ, RES, 0.0, 0.0, name="hall")
    c = cfg()
    lay = RobustLayer(grid, c)
    lay.new_plan(_line([(1.0, 3.0), (5.0, 3.0)]), new_goal=True, t=0.0)
    w = c.robot.omega_max
    # Straight ahead, or farther than 1.5 m: no cap.
    assert lay._goal_arc_speed(Pose2D(4.0, 3.0, 0.0), 1.0) == math.inf
    assert lay._goal_arc_speed(Pose2D(1.0, 4.0, 0.0), 4.1) == math.inf
    # Beside the robot, 0.5 m to its left: the arc through it has radius 0.25 m.
    assert math.isclose(lay._goal_arc_speed(Pose2D(5.0, 2.5, 1e-6), 0.5),
                        GOAL_ARC_SLACK * w * 0.25, rel_tol=1e-6)
    # Behind it: turn first.
    assert lay._goal_arc_speed(Pose2D(5.5, 3.0, 0.0), 0.5) == 0.0
    # At 0.5 m/s and omega_max the robot circles with radius 0.5 / w; a goal 0.6 m to the side
    # and 0.3 m ahead lies inside that circle when w < 1.33: the cap is below the speed.
    cap = lay._goal_arc_speed(Pose2D(4.7, 2.4, 0.0), math.hypot(0.3, 0.6))
    assert cap < 0.5 and math.isclose(cap, GOAL_ARC_SLACK * w * (0.09 + 0.36) / 1.2, rel_tol=1e-6)
