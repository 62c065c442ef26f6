"""Clearance against hand geometry and brute force; contact between ticks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.devtools.sim.collision import ClearanceField, check_motion
from agv_runtime.devtools.sim.fast import FastSettings, run_fast
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D, VelocityCommand

RES = 0.05


def grid_with_wall(i_wall=100, nx=200, ny=100) -> GridMap:
    occ = np.zeros((ny, nx), np.int8)
    occ[:, i_wall] = 100  # a one-cell wall: x in [5.0, 5.05)
    return GridMap(occ, RES, 0.0, 0.0)


def test_grid_distance_exact_against_brute_force():
    rng = np.random.default_rng(1)
    occ = np.where(rng.random((120, 160)) < 0.02, 100, 0).astype(np.int8)
    occ[40:60, 30:90] = 100
    g = GridMap(occ, RES, -1.0, 2.0)
    f = ClearanceField(World(g), 0.25)
    xy = rng.uniform([-2.0, 1.0], [9.0, 9.0], (300, 2))
    d = f.grid_distance(xy)
    j, i = np.nonzero(occ >= 65)
    cx, cy = g.cell_to_world(i, j)
    h = RES / 2
    brute = np.array([np.hypot(np.maximum(np.abs(x - cx) - h, 0), np.maximum(np.abs(y - cy) - h, 0)).min()
                      for x, y in xy])
    np.testing.assert_allclose(d, brute, atol=1e-12)


def test_clearance_to_wall_circle_box_and_moving_disk():
    w = World(grid_with_wall(), circles=(CircleObstacle((2.0, 1.0), 0.5),),
              boxes=(BoxObstacle((2.0, 4.0), (1.0, 0.6), math.pi / 2),),
              dynamic=(DynamicObstacle(0.3, ((8.0, 0.0), (8.0, 5.0)), 1.0),))
    f = ClearanceField(w, 0.25)
    assert f.clearance(np.array([[4.0, 2.5]]), 0.0)[0] == pytest.approx(1.0 - 0.25)  # wall face x = 5
    assert f.clearance(np.array([[5.5, 2.5]]), 0.0)[0] == pytest.approx(0.45 - 0.25)  # back face 5.05
    assert f.clearance(np.array([[5.02, 2.5]]), 0.0)[0] == pytest.approx(-0.25)  # inside the wall
    assert f.shape_distance(np.array([[2.0, 2.0]]), 0.0)[0] == pytest.approx(0.5)  # circle top 1.5
    # The box turned 90 deg is 0.6 wide along x and 1.0 along y: its left face at x = 1.7.
    assert f.shape_distance(np.array([[1.0, 4.0]]), 0.0)[0] == pytest.approx(0.7)
    assert f.shape_distance(np.array([[2.0, 3.0]]), 0.0)[0] == pytest.approx(0.5)
    # The moving disk is at (8, 2) at t = 2 and at (8, 4) at t = 4.
    p = np.array([[7.0, 2.0], [7.0, 2.0]])
    np.testing.assert_allclose(f.shape_distance(p, np.array([2.0, 4.0])), [0.7, math.hypot(1, 2) - 0.3])


def test_touching_is_not_a_collision():
    f = ClearanceField(World(grid_with_wall()), 0.25)
    ok = check_motion(f, np.array([[4.75, 2.0, 0.0]]), np.array([0.0]))
    assert not ok.collided and ok.min_clearance == pytest.approx(0.0, abs=1e-12)
    bad = check_motion(f, np.array([[4.0, 2.0, 0.0], [4.76, 2.0, 0.0]]), np.array([0.0, 1.0]))
    assert bad.collided and bad.first_contact_index == 1 and bad.first_contact_time == 1.0


class Constant:
    """Drives a constant command; counts its calls."""

    def __init__(self, v: float, omega: float = 0.0):
        self.cmd = VelocityCommand(v, omega)
        self.calls = 0

    def __call__(self, scan, pose, t):
        self.calls += 1
        return self.cmd


def test_contact_between_ticks_robot_jumps_a_thin_wall():
    # 13 m/s with T = 0.05 s: 0.65 m per tick, more than the 0.55 m the disk needs to pass a
    # one-cell wall (x 5.0 .. 5.05). From x = 4.70 (clear by 0.05) it ends at 5.35 (clear by 0.05).
    w = World(grid_with_wall())
    f = ClearanceField(w, 0.25)
    ticks = np.array([[4.70, 2.5, 0.0], [5.35, 2.5, 0.0]])
    assert not check_motion(f, ticks, np.zeros(2)).collided  # looking only at the ticks misses it
    res = run_fast(w, Pose2D(4.70, 2.5, 0.0), [(9.0, 2.5)], Constant(13.0),
                   FastSettings(period=0.05), time_limit=0.2)
    assert res.summary.collision
    assert res.summary.ticks == 1  # stopped during the first period
    t, x, _ = res.contact
    assert 0.0 < t < 0.05
    assert 4.75 < x <= 4.75 + 0.02  # the first sub-sample (1 cm apart) past touching


def test_contact_between_ticks_fast_obstacle_crosses_a_standing_robot():
    g = GridMap(np.zeros((100, 100), np.int8), RES, 0.0, 0.0)
    # 20 m/s across the robot at (2.5, 2.5): at t = 0 it is at y = 1.5, at t = 0.1 at y = 3.5.
    d = DynamicObstacle(0.2, ((2.5, 1.5), (2.5, 5.0)), speed=20.0)
    w = World(g, dynamic=(d,))
    f = ClearanceField(w, 0.25)
    here = np.array([[2.5, 2.5, 0.0], [2.5, 2.5, 0.0]])
    assert not check_motion(f, here, np.array([0.0, 0.1])).collided
    res = run_fast(w, Pose2D(2.5, 2.5, 0.0), [(4.0, 4.0)], Constant(0.0), FastSettings(period=0.1), time_limit=1.0)
    assert res.summary.collision
    assert res.contact[0] == pytest.approx((1.0 - 0.45) / 20.0, abs=0.01 / 20.0 + 1e-9)


def test_no_collision_keeps_running_and_reports_clearance():
    w = World(grid_with_wall())
    res = run_fast(w, Pose2D(1.0, 2.5, 0.0), [(4.0, 2.5)], Constant(0.5), FastSettings(period=0.05), time_limit=30.0)
    assert res.summary.reached and not res.summary.collision
    # Stops at the first tick within 0.2 m of the goal; the nearest approach to the wall face.
    x_max = res.track[:, 1].max()
    assert 3.8 < x_max < 3.8 + 0.5 * 0.05 + 1e-9
    assert res.summary.min_clearance_m == pytest.approx(5.0 - x_max - 0.25, abs=1e-9)


def test_grid_distance_exact_far_from_sparse_obstacles_and_off_the_map():
    # The ring search starts at a lower bound from the distance transform: points metres away
    # from the few obstacles (and off the map) must still get the exact nearest square.
    occ = np.zeros((200, 300), np.int8)
    occ[20, 40] = occ[150, 260] = occ[100:103, 150] = 100
    g = GridMap(occ, RES, 0.0, 0.0)
    f = ClearanceField(World(g), 0.25)
    rng = np.random.default_rng(2)
    xy = rng.uniform([-3.0, -3.0], [18.0, 13.0], (400, 2))
    j, i = np.nonzero(occ >= 65)
    cx, cy = g.cell_to_world(i, j)
    h = RES / 2
    brute = np.array([np.hypot(np.maximum(np.abs(x - cx) - h, 0), np.maximum(np.abs(y - cy) - h, 0)).min()
                      for x, y in xy])
    np.testing.assert_allclose(f.grid_distance(xy), brute, atol=1e-12)
