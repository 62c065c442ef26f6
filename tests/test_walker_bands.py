"""Lanes against the bands of people who walk along the path (planner.motion.lane_mode: bands)."""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.walker_bands import BAND_REACH_MIN, WalkerBands, choose_band_lane
from agv_runtime.types import Pose2D
from tests.test_robust_planner import _line, cfg

RES = 0.05


def _row(x, y, vx, vy, r=0.25, walkway=None, hw=0.05, speed=1.0):
    """One people row [x, y, vx, vy, r, ax, ay, bx, by, half_width, walk_speed]."""
    if walkway is None:
        return [x, y, vx, vy, r, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    (ax, ay), (bx, by) = walkway
    return [x, y, vx, vy, r, ax, ay, bx, by, hw, speed]


def _corridor() -> GridMap:
    """A corridor 2.8 m wide along x (walls at y = 1.6 and 4.4), 30 m long."""
    occ = np.zeros((int(6 / RES), int(30 / RES)), dtype=np.int8)
    occ[: int(1.6 / RES), :] = 100
    occ[int(4.4 / RES):, :] = 100
    return GridMap(occ, RES, 0.0, 0.0, name="corridor")


def _straight(n=41, step=0.2):
    base = np.column_stack([1.0 + step * np.arange(n), np.full(n, 3.0)])
    return base, np.tile([0.0, 1.0], (n, 1))


def test_a_walkers_band_is_their_line_and_body_beside_the_path():
    bands = WalkerBands(20.0)
    base, normals = _straight()
    bands.remember(np.array([_row(6.0, 3.3, -1.0, 0.2, walkway=((8.0, 3.3), (6.0, 3.3)), hw=0.04)]), 0.0)
    got = bands.bands(base, normals, 0.0)
    assert got.shape == (3, 2)  # the person's place and their walkway's two ends
    assert np.allclose(got[:, 0], 0.3) and np.allclose(got[:, 1], 0.29)  # offset; radius + half-width
    # Another aisle 3 m beside the path holds no band for it.
    far = WalkerBands(20.0)
    far.remember(np.array([_row(6.0, 6.0, -1.0, 0.0)]), 0.0)
    assert far.bands(base, normals, 0.0).shape[0] == 0


def test_a_band_is_remembered_behind_the_robot_as_far_as_its_walker_can_have_come():
    bands = WalkerBands(20.0)
    base, normals = _straight()  # the path ahead starts at x = 1
    bands.remember(np.array([_row(-2.0, 3.2, -0.5, 0.0)]), 0.0)  # 3 m behind, walking away at 0.5 m/s
    assert bands.bands(base, normals, 0.0).shape[0] == 0  # beyond BAND_REACH_MIN now
    later = 2.0 * (3.0 - BAND_REACH_MIN) + 0.1  # they may have turned and come 1 m back since
    assert bands.bands(base, normals, later).shape[0] == 1
    assert bands.bands(base, normals, 20.5).shape[0] == 0  # forgotten after lane_memory
    bands.remember(np.zeros((0, 11)), 21.0)
    assert len(bands) == 0


def test_the_lane_is_the_nearest_clear_one_and_is_kept_while_clear():
    offsets = 0.1 * np.arange(-12, 13)
    ok = np.ones(offsets.size, dtype=bool)
    need = 0.25 + 0.25
    walker = np.array([[0.3, 0.3]])  # a walker 0.3 m left of the path, radius 0.3
    first = choose_band_lane(offsets, ok, walker, 0.0, 0.0, need, 0.1)
    assert first.clear and math.isclose(first.offset, -0.5)  # right of them: 0.3 - 0.3 - 0.5
    # They step 0.3 m away: lanes nearer to where the robot is (-0.1) clear them now, but the
    # lane taken still does, so it stays ...
    kept = choose_band_lane(offsets, ok, np.array([[0.6, 0.3]]), first.offset, -0.1, need, 0.1)
    assert math.isclose(kept.offset, -0.5)
    # ... until they come over to it: then the nearest lane that clears them.
    moved = choose_band_lane(offsets, ok, np.array([[0.1, 0.3]]), first.offset, -0.5, need, 0.1)
    assert math.isclose(moved.offset, -0.7)
    # ... and a robot already left of a walker on the path keeps left, it does not cross their line.
    left = choose_band_lane(offsets, ok, np.array([[0.0, 0.3]]), 0.0, 0.6, need, 0.1)
    assert math.isclose(left.offset, 0.8)
    assert choose_band_lane(offsets, ok, np.zeros((0, 2)), -0.5, -0.5, need, 0.1).offset == 0.0


def test_with_no_clear_lane_the_robot_takes_the_roomiest_and_holds_it():
    offsets = 0.1 * np.arange(-12, 13)
    ok = np.abs(offsets) <= 0.7 + 1e-9  # a corridor: walls beyond 0.7 m each side
    need = 0.5
    walker = np.array([[0.05, 0.3]])
    best = choose_band_lane(offsets, ok, walker, 0.0, 0.0, need, 0.1)
    assert not best.clear and math.isclose(best.offset, -0.7) and math.isclose(best.room, 0.45)
    # The walker drifts 0.09 m: the other wall is now 0.08 m roomier, not enough to cross over ...
    held = choose_band_lane(offsets, ok, np.array([[-0.04, 0.3]]), best.offset, -0.7, need, 0.1)
    assert math.isclose(held.offset, -0.7)
    # ... 0.2 m: the robot's side leaves 0.25 m, less than need - CROSS_SLACK, and the other
    # side clears them: only then does the robot cross their line.
    over = choose_band_lane(offsets, ok, np.array([[-0.15, 0.3]]), best.offset, -0.7, need, 0.1)
    assert math.isclose(over.offset, 0.7) and over.clear
    none = choose_band_lane(offsets, np.zeros(offsets.size, dtype=bool), walker, -0.7, -0.7, need, 0.1)
    assert none.offset == 0.0 and not none.clear


def test_a_robot_keeps_its_side_of_a_walkers_line_unless_that_side_is_clearly_too_narrow():
    offsets = 0.1 * np.arange(-12, 13)
    ok = np.abs(offsets) <= 0.9 + 1e-9
    need = 0.5
    # A walker on the path, another 0.3 m left of it (a small track): the robot is left of both.
    walkers = np.array([[0.0, 0.3], [0.3, 0.2]])
    # Its side (lane 0.9) leaves 0.4 m, short of need by less than CROSS_SLACK; the right
    # (-0.8) is clear, but beyond both lines. It stays on its side.
    stay = choose_band_lane(offsets, ok, walkers, 0.0, 0.5, need, 0.1)
    assert math.isclose(stay.offset, 0.9) and not stay.clear
    # 0.1 m less room on its side (walls at 0.8): now it crosses to the clear lane.
    narrow = np.abs(offsets) <= 0.8 + 1e-9
    cross = choose_band_lane(offsets, narrow, walkers, 0.0, 0.5, need, 0.1)
    assert cross.clear and cross.offset < -0.5


def test_no_band_at_a_turn_of_the_path():
    bands = WalkerBands(20.0)
    # The path runs 2 m along x, then turns left up y: a person crossing the second stretch
    # walks along the first, near the corner.
    base = np.vstack([np.column_stack([np.arange(0.0, 2.0, 0.2), np.zeros(10)]),
                      np.column_stack([np.full(20, 2.0), np.arange(0.0, 4.0, 0.2)])])
    from agv_runtime.planning.robust import _smooth_normals

    normals = _smooth_normals(base, 5)
    bands.remember(np.array([_row(1.8, 0.3, 1.0, 0.0)]), 0.0)
    assert bands.bands(base, normals, 0.0).shape[0] == 0
    straight, n2 = _straight()
    bands.clear()
    bands.remember(np.array([_row(3.0, 3.3, 1.0, 0.0)]), 0.0)
    assert bands.bands(straight, n2, 0.0).shape[0] == 1


def test_a_head_on_walker_with_a_noisy_track_gets_one_side_and_it_lasts_past_them():
    from agv_runtime.planning.robust import RobustLayer

    grid = _corridor()  # the path along its centre line
    c = cfg("planner.motion.lane_mode=bands")
    lay = RobustLayer(grid, c)
    lay.new_plan(_line([(2.0, 3.0), (29.0, 3.0)]), new_goal=True, t=0.0)
    pose = Pose2D(2.0, 3.0, 0.0)
    lanes = []
    for k in range(50):  # 5 s: they walk from 11 m to 6 m at 1 m/s, 0.2 m left of the path
        t = 0.1 * k
        x = 11.0 - t
        wobble = 0.25 if k % 4 < 2 else -0.25  # sideways velocity noise of a cluster track
        row = _row(x, 3.2, -1.0, wobble, r=0.3, walkway=((11.0, 3.2), (x, 3.2)), hw=0.05)
        lay._choose_lane(pose, np.array([row]), np.zeros((0, 2)), t)
        lanes.append(lay.lane)
    taken = lanes[-1]
    assert taken < 0.0, "the robot passes on the side with more room"
    assert abs(3.2 - (3.0 + taken)) >= 0.3 + 0.05 + c.robot.radius + c.planner.motion.lane_clearance - 1e-9
    assert all(lane == taken for lane in lanes), lanes  # one decision, no swinging
    # They pass and are out of view behind the robot: the lane stays while they may come back.
    for t in np.arange(5.0, 4.5 + c.planner.motion.lane_memory - 1.0, 0.5):
        lay._choose_lane(pose, np.zeros((0, 11)), np.zeros((0, 2)), float(t))
        assert lay.lane == taken
    end = 4.9 + c.planner.motion.lane_memory + 2.0 * c.planner.motion.lane_hold
    for t in np.arange(4.9 + c.planner.motion.lane_memory, end, 0.1):
        lay._choose_lane(pose, np.zeros((0, 11)), np.zeros((0, 2)), float(t))
    assert lay.lane == 0.0


def test_the_gaps_mode_is_still_selectable():
    c = cfg("planner.motion.lane_mode=gaps")
    assert c.planner.motion.lane_mode == "gaps"


def test_only_tracks_confirmed_moving_leave_a_band():
    from agv_runtime.planning.robust import RobustLayer

    grid = _corridor()
    c = cfg("planner.motion.lane_mode=bands")
    pose = Pose2D(2.0, 3.0, 0.0)
    row = np.array([_row(8.0, 3.1, -0.6, 0.0, r=0.25)])  # a post in clutter, tracked as walking at us
    for moving, lane_taken in ((np.array([False]), False), (np.array([True]), True)):
        lay = RobustLayer(grid, c)
        lay.new_plan(_line([(2.0, 3.0), (29.0, 3.0)]), new_goal=True, t=0.0)
        for k in range(10):
            lay._choose_lane(pose, row, np.zeros((0, 2)), 0.1 * k, moving)
        assert (lay.lane != 0.0) == lane_taken
        assert (len(lay._bands) > 0) == lane_taken
