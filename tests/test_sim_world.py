"""Dynamic obstacle motion over simulated time, and the robot's kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, body_to_wheels, step_robot
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D, VelocityCommand


def test_waits_before_start_time_then_moves_at_speed():
    d = DynamicObstacle(0.3, ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0)), speed=0.5, start_time=2.0)
    np.testing.assert_allclose(d.position(0.0), (0.0, 0.0))
    np.testing.assert_allclose(d.position(2.0), (0.0, 0.0))
    np.testing.assert_allclose(d.position(4.0), (1.0, 0.0))
    np.testing.assert_allclose(d.position(10.0), (4.0, 0.0))  # the corner after 4 m
    np.testing.assert_allclose(d.position(12.0), (4.0, 1.0))
    np.testing.assert_allclose(d.position(16.0), (4.0, 3.0))  # end of the 7 m route
    np.testing.assert_allclose(d.position(100.0), (4.0, 3.0))  # no loop: stays
    assert d.route_length == pytest.approx(7.0)


def test_loop_closes_the_route():
    d = DynamicObstacle(0.3, ((0.0, 0.0), (2.0, 0.0)), speed=1.0, loop=True)
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.5, 401.0])
    expect = np.array([[0, 0], [1, 0], [2, 0], [1, 0], [0, 0], [1.5, 0], [1, 0]], float)
    np.testing.assert_allclose(d.position(t), expect, atol=1e-12)
    sq = DynamicObstacle(0.3, ((0, 0), (1, 0), (1, 1), (0, 1)), speed=1.0, loop=True)
    np.testing.assert_allclose(sq.position(3.5), (0.0, 0.5))
    assert sq.route_length == pytest.approx(4.0)


def test_still_obstacles():
    one = DynamicObstacle(0.3, ((1.0, 2.0),), speed=1.0, loop=True)
    zero = DynamicObstacle(0.3, ((1.0, 2.0), (5.0, 2.0)), speed=0.0)
    for t in (0.0, 3.0, 1e6):
        np.testing.assert_allclose(one.position(t), (1.0, 2.0))
        np.testing.assert_allclose(zero.position(t), (1.0, 2.0))


def test_world_reports_shapes_at_time():
    g = GridMap(np.zeros((10, 10), np.int8), 0.1, 0.0, 0.0)
    w = World(g, boxes=(BoxObstacle((1, 1), (2, 1), 0.5),), circles=(CircleObstacle((3, 3), 0.4),),
              dynamic=(DynamicObstacle(0.2, ((0, 0), (10, 0)), 2.0),))
    np.testing.assert_allclose(w.circles_at(1.5), [[3, 3, 0.4], [3, 0, 0.2]])
    np.testing.assert_allclose(w.box_array(), [[1, 1, 1, 0.5, 0.5]])
    assert w.dynamic_positions(np.array([0.0, 1.0])).shape == (2, 1, 2)
    assert w.max_obstacle_speed() == 2.0
    corners = BoxObstacle((0, 0), (2, 1), math.pi / 2).corners()
    np.testing.assert_allclose(np.sort(corners[:, 0]), [-0.5, -0.5, 0.5, 0.5], atol=1e-12)


GEOM = DriveGeometry(wheel_radius=0.1, track_width=0.5)


def test_straight_and_turn_on_the_spot():
    s, poses = step_robot(RobotState(Pose2D(1.0, 2.0, 0.0)), 5.0, 5.0, 2.0, GEOM, substeps=4)
    assert (s.pose.x, s.pose.y) == pytest.approx((2.0, 2.0))  # 5 rad/s * 0.1 m * 2 s
    np.testing.assert_allclose(poses[:, 0], [1.0, 1.25, 1.5, 1.75, 2.0])
    assert s.left_pos_rad == pytest.approx(10.0)
    s, _ = step_robot(RobotState(Pose2D(0.0, 0.0, 0.0)), -1.0, 1.0, 1.0, GEOM)
    assert (s.pose.x, s.pose.y) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert s.pose.theta == pytest.approx(2 * 0.1 / 0.5)


def test_arc_is_exact_whatever_the_substeps():
    # v = 0.5, omega = 0.5 -> radius 1 m; a quarter circle takes pi seconds.
    left, right = body_to_wheels(VelocityCommand(0.5, 0.5), GEOM)
    for n in (1, 7, 50):
        s, poses = step_robot(RobotState(Pose2D(0.0, 0.0, 0.0)), left, right, math.pi, GEOM, substeps=n)
        assert (s.pose.x, s.pose.y, s.pose.theta) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-9)
        np.testing.assert_allclose(np.hypot(poses[:, 0], poses[:, 1] - 1.0), 1.0, atol=1e-9)


def test_wheel_saturation_keeps_curvature_and_accel_limit_ramps():
    g = DriveGeometry(0.1, 0.5, max_wheel_rad_s=4.0, max_wheel_accel=10.0)
    left, right = body_to_wheels(VelocityCommand(1.0, 1.0), g)
    assert max(abs(left), abs(right)) == pytest.approx(4.0)
    v = 0.5 * (left + right) * 0.1
    w = (right - left) * 0.1 / 0.5
    assert w / v == pytest.approx(1.0)  # the commanded curvature
    s, _ = step_robot(RobotState(Pose2D(0, 0, 0)), 4.0, 4.0, 0.1, g, substeps=10)
    assert s.left_rad_s == pytest.approx(1.0)  # 10 rad/s^2 for 0.1 s
    assert s.pose.x == pytest.approx(sum(0.1 * k * 0.01 * 0.1 for k in range(1, 11)))


def test_compiled_route_positions_equal_the_obstacles_own_bit_for_bit():
    # The world evaluates every mover in one compiled call (ray casting and collision use it);
    # it must give exactly DynamicObstacle.position, loops, waits, single waypoints and repeated
    # waypoints included.
    rng = np.random.default_rng(0)
    dyn = []
    for k in range(30):
        n = int(rng.integers(1, 6))
        wps = tuple((float(a), float(b)) for a, b in rng.uniform(-5, 5, (n, 2)))
        if k % 7 == 0 and n > 1:
            wps = wps + (wps[-1],)
        dyn.append(DynamicObstacle(0.3, wps, float(rng.uniform(0, 2)), bool(rng.random() < 0.5), float(rng.uniform(0, 5))))
    w = World(GridMap(np.zeros((10, 10), np.int8), 0.05, 0.0, 0.0), dynamic=tuple(dyn))
    t = rng.uniform(0, 100, 500)
    assert np.array_equal(w.dynamic_positions(t), np.stack([d.position(t) for d in dyn], axis=1))
    assert np.array_equal(w.circles_at(7.5)[:, :2], np.stack([d.position(7.5) for d in dyn]))
