"""The obstacle memory: marked by returns, cleared by rays, never the map's walls or people."""

from __future__ import annotations

import numpy as np
import pytest

from agv_runtime.config import ConfigError, load_config
from agv_runtime.config.sections.planner_robust import MemoryConfig
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.world import BoxObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.obstacle_memory import ObstacleMemory
from agv_runtime.types import Pose2D

LIDAR = LidarModel.lms111(0.5, 50.0, 0.0)


def hall() -> GridMap:
    occ = np.zeros((200, 300), dtype=np.int8)  # 15 x 10 m at 0.05 m
    occ[0, :] = occ[-1, :] = 100
    occ[:, 0] = occ[:, -1] = 100
    return GridMap(occ, 0.05, 0.0, 0.0, name="hall")


def scan(world: World, pose: Pose2D, seed: int = 0):
    return simulate_scan(world, pose, 0.0, LIDAR, np.random.default_rng(seed)).scan


BOX = BoxObstacle((8.0, 5.0), (0.6, 0.6))


def test_a_box_seen_once_stays_until_the_lidar_sees_through_it():
    grid = hall()
    mem = ObstacleMemory(grid, MemoryConfig())
    with_box, without = World(grid, (BOX,)), World(grid, ())
    pose = Pose2D(5.0, 5.0, 0.0)
    mem.update(scan(with_box, pose), pose)
    pts = mem.occupied_xy()
    assert pts.shape[0] > 5
    # Only the face the LiDAR sees, on the box (x 7.7..8.3, y 4.7..5.3), within a cell.
    assert pts[:, 0].min() >= 7.7 - 0.05 and pts[:, 0].max() <= 7.75 + 0.05
    assert pts[:, 1].min() >= 4.7 - 0.05 and pts[:, 1].max() <= 5.3 + 0.05
    count = mem.occupied_count
    assert count == mem.occupied_cells().shape[0]
    # Looking away (the box is behind the robot, in the LMS111's blind sector): it persists.
    away = Pose2D(5.0, 5.0, np.pi)
    for _ in range(30):
        mem.update(scan(without, away), away)
    assert mem.occupied_count == count
    # The box is gone and the robot looks again: the rays pass through its cells and clear them.
    for k in range(10):
        mem.update(scan(without, pose, k), pose)
    assert mem.occupied_count == 0
    assert mem.occupied_cells().shape[0] == 0


def test_map_walls_are_never_remembered_and_people_clear_but_do_not_mark():
    grid = hall()
    mem = ObstacleMemory(grid, MemoryConfig())
    pose = Pose2D(5.0, 5.0, 0.3)
    s = scan(World(grid, ()), pose)
    for _ in range(5):
        mem.update(s, pose)
    assert mem.occupied_count == 0  # every return is within map_tolerance of a wall
    s = scan(World(grid, (BOX,)), pose)
    mem.update(s, pose, skip=np.ones(s.count, dtype=bool))  # all beams are a moving person's
    assert mem.occupied_count == 0
    mem.update(s, pose)
    assert mem.occupied_count > 0


def test_clear_disk_forgets_cells_and_keeps_the_count():
    grid = hall()
    mem = ObstacleMemory(grid, MemoryConfig())
    pose = Pose2D(5.0, 5.0, 0.0)
    mem.update(scan(World(grid, (BOX,)), pose), pose)
    n = mem.occupied_count
    removed = mem.clear_disk(7.72, 5.0, 0.15)
    assert 0 < removed < n
    assert mem.occupied_count == n - removed == mem.occupied_cells().shape[0]
    near = mem.points_near(7.72, 5.0, 0.5)
    assert near.shape[0] == n - removed
    assert mem.explained(near).all() and not mem.explained(np.array([[3.0, 3.0]])).any()


def test_the_same_scans_give_the_same_memory():
    grid = hall()
    a, b = ObstacleMemory(grid, MemoryConfig()), ObstacleMemory(grid, MemoryConfig())
    for k in range(6):
        pose = Pose2D(4.0 + 0.3 * k, 5.0 + 0.1 * k, 0.05 * k)
        s = scan(World(grid, (BOX,)), pose, k)
        a.update(s, pose)
        b.update(s, pose)
    assert np.array_equal(a.evidence, b.evidence) and a.version == b.version


def test_bad_memory_config_is_refused_naming_the_key():
    with pytest.raises(ConfigError, match="planner.memory.occupied"):
        load_config(None, ["planner.memory.occupied=9", "planner.memory.max_evidence=8"])
