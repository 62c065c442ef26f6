"""Ray casting against hand-computed distances, LMS111 beam order, max range and noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.devtools.sim.raycast import (
    LidarModel,
    cast_boxes,
    cast_circles,
    cast_grid,
    cast_grid_numpy,
    cast_world,
    simulate_scan,
)
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D

RES = 0.05


def room(width=10.0, height=5.0) -> GridMap:
    """A room with one-cell walls on the map's border: inner faces at x = 0.05, x = w - 0.05,
    y = 0.05, y = h - 0.05."""
    occ = np.zeros((round(height / RES), round(width / RES)), np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 100
    return GridMap(occ, RES, 0.0, 0.0)


def empty(width=60.0, height=40.0, ox=-30.0, oy=-20.0) -> GridMap:
    return GridMap(np.zeros((round(height / RES), round(width / RES)), np.int8), RES, ox, oy)


def room_distance(x, y, a, width=10.0, height=5.0):
    """Hand geometry: distance from (x, y) along angle a to the inner faces of room()."""
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (width - RES - x) / c, np.where(c < 0, (RES - x) / c, np.inf))
        ty = np.where(s > 0, (height - RES - y) / s, np.where(s < 0, (RES - y) / s, np.inf))
    return np.minimum(tx, ty)


def test_walls_match_hand_geometry_for_every_beam():
    w = World(room())
    model = LidarModel(beams=541, quantize_m=0.0)
    for pose in (Pose2D(2.0, 2.5, 0.0), Pose2D(7.3, 1.1, 2.0), Pose2D(5.0, 4.0, -1.0)):
        s = simulate_scan(w, pose, 0.0, model, np.random.default_rng(0))
        expect = room_distance(pose.x, pose.y, pose.theta + s.scan.angles)
        assert s.scan.valid.all()
        np.testing.assert_allclose(s.scan.ranges, expect, atol=1e-9)


def test_heading_beam_hits_the_wall_ahead():
    w = World(room())
    s = simulate_scan(w, Pose2D(2.0, 2.5, math.pi / 2), 0.0, LidarModel(), np.random.default_rng(0))
    mid = s.scan.count // 2
    assert s.scan.angles[mid] == pytest.approx(0.0, abs=1e-12)
    assert s.scan.ranges[mid] == pytest.approx(4.95 - 2.5)


def test_circle_distance_is_analytic():
    w = World(empty(), circles=(CircleObstacle((5.0, 0.0), 1.0),))
    a = np.linspace(-0.3, 0.3, 601)
    d = cast_world(w, 0.0, 0.0, a, 0.0, 20.0)
    hit = np.abs(np.sin(a)) * 5.0 <= 1.0
    expect = 5.0 * np.cos(a) - np.sqrt(np.maximum(1.0 - 25.0 * np.sin(a) ** 2, 0.0))
    np.testing.assert_allclose(d[hit], expect[hit], atol=1e-9)
    assert np.isinf(d[~hit]).all()
    assert d[300] == pytest.approx(4.0)
    assert cast_circles(np.array([[0.0, 0.0, 0.5]]), 0.1, 0.0, a).max() == 0.0  # inside


def test_box_distance_axis_aligned_and_rotated():
    a = np.array([0.0, math.atan2(0.4, 3.0), math.pi])
    straight = cast_boxes(np.array([[4.0, 0.0, 1.0, 0.5, 0.0]]), 0.0, 0.0, a)
    assert straight[0] == pytest.approx(3.0)
    assert straight[1] == pytest.approx(math.hypot(3.0, 0.4))  # near face x = 3, at y = 0.4
    assert math.isinf(straight[2])
    # A square of side sqrt(2) turned 45 deg is a diamond with its tip at x = 3.
    diamond = cast_boxes(np.array([[4.0, 0.0, math.sqrt(0.5), math.sqrt(0.5), math.pi / 4]]), 0.0, 0.0, a[:1])
    assert diamond[0] == pytest.approx(3.0)
    # Beam along y = 0.25 hits the diamond's lower-left face x - 3 = y: at x = 3.25.
    d = cast_boxes(np.array([[4.0, 0.0, math.sqrt(0.5), math.sqrt(0.5), math.pi / 4]]), 0.0, 0.25, a[:1])
    assert d[0] == pytest.approx(3.25)
    inside = cast_boxes(np.array([[0.0, 0.0, 1.0, 1.0, 0.3]]), 0.2, 0.1, a)
    assert (inside == 0.0).all()


def test_no_return_beyond_range_max():
    for dist, valid in ((19.9, True), (20.5, False)):
        w = World(empty(), circles=(CircleObstacle((dist + 0.5, 0.0), 0.5),))
        s = simulate_scan(w, Pose2D(0.0, 0.0, 0.0), 0.0, LidarModel(), np.random.default_rng(0))
        mid = s.scan.count // 2
        assert bool(s.scan.valid[mid]) is valid
        if valid:
            assert s.sick_ranges[mid] == pytest.approx(dist)
        else:
            assert s.sick_ranges[mid] == 0.0  # the LMS111's "no return"
            assert s.scan.ranges[mid] == s.scan.range_max
    # An empty world returns nothing at all.
    s = simulate_scan(World(empty()), Pose2D(0.0, 0.0, 0.0), 0.0, LidarModel(noise_std=0.05), np.random.default_rng(0))
    assert not s.scan.valid.any() and (s.sick_ranges == 0.0).all()


def test_noise_statistics_and_seeded_determinism():
    w = World(room())
    model = LidarModel(noise_std=0.02, quantize_m=0.0)
    pose = Pose2D(5.0, 2.5, 0.3)
    rng = np.random.default_rng(42)
    errs = np.concatenate([
        (lambda s: s.sick_ranges - s.true_ranges)(simulate_scan(w, pose, 0.0, model, rng)) for _ in range(20)
    ])
    n = errs.size
    assert abs(errs.mean()) < 4 * 0.02 / math.sqrt(n)
    assert errs.std() == pytest.approx(0.02, rel=0.05)
    a = simulate_scan(w, pose, 0.0, model, np.random.default_rng(7))
    b = simulate_scan(w, pose, 0.0, model, np.random.default_rng(7))
    c = simulate_scan(w, pose, 0.0, model, np.random.default_rng(8))
    assert np.array_equal(a.sick_ranges, b.sick_ranges)
    assert not np.array_equal(a.sick_ranges, c.sick_ranges)


def test_millimetre_quantisation():
    s = simulate_scan(World(room()), Pose2D(2.0123, 2.5, 0.1), 0.0, LidarModel(), np.random.default_rng(0))
    mm = s.sick_ranges * 1000.0
    np.testing.assert_allclose(mm, np.round(mm), atol=1e-6)


def test_sick_beam_order_and_robot_frame_angles():
    # One small disk at robot angle -135 deg (the LMS111's first beam, SICK -45 deg).
    a0 = math.radians(-135.0)
    w = World(empty(), circles=(CircleObstacle((3.0 * math.cos(a0), 3.0 * math.sin(a0)), 0.05),))
    for beams, res_deg in ((541, 0.5), (1081, 0.25)):
        model = LidarModel.lms111(res_deg)
        assert model.beams == beams
        s = simulate_scan(w, Pose2D(0.0, 0.0, 0.0), 0.0, model, np.random.default_rng(0))
        assert s.scan.count == beams
        assert s.scan.angle_min == pytest.approx(a0)
        assert s.scan.angle_max == pytest.approx(-a0)
        assert s.scan.angle_increment == pytest.approx(math.radians(res_deg))
        assert s.sick_ranges[0] == pytest.approx(2.95, abs=1e-3)
        assert s.sick_ranges[-1] == 0.0
        assert np.nonzero(s.sick_ranges)[0].max() < 5
    # Mounted upside down the device sends the beams mirrored; the robot-frame scan is the same.
    up = simulate_scan(w, Pose2D(0.0, 0.0, 0.0), 0.0, LidarModel(), np.random.default_rng(0))
    down = simulate_scan(w, Pose2D(0.0, 0.0, 0.0), 0.0, LidarModel(upside_down=True), np.random.default_rng(0))
    assert down.sick_ranges[-1] == pytest.approx(2.95, abs=1e-3) and down.sick_ranges[0] == 0.0
    np.testing.assert_array_equal(up.scan.ranges, down.scan.ranges)


def test_mount_yaw_rotates_the_scan():
    w = World(room())
    model = LidarModel(mount=Pose2D(0.0, 0.0, math.pi / 2), quantize_m=0.0)
    s = simulate_scan(w, Pose2D(2.0, 2.5, 0.0), 0.0, model, np.random.default_rng(0))
    np.testing.assert_allclose(s.scan.ranges, room_distance(2.0, 2.5, s.scan.angles), atol=1e-9)
    assert s.scan.angle_min == pytest.approx(math.radians(-45.0))


def test_compiled_walk_matches_numpy_reference_on_clutter():
    rng = np.random.default_rng(3)
    occ = np.where(rng.random((300, 400)) < 0.01, 100, 0).astype(np.int8)
    w = World(GridMap(occ, RES, -3.0, 1.0))
    angles = rng.uniform(-math.pi, math.pi, 3000)
    for _ in range(10):
        x, y = rng.uniform(-4.0, 18.0), rng.uniform(0.0, 17.0)  # some starts off the map
        d1 = cast_grid(w, x, y, angles, 20.0)
        d2 = cast_grid_numpy(w, x, y, angles, 20.0)
        assert np.array_equal(np.isinf(d1), np.isinf(d2))
        f = np.isfinite(d1)
        np.testing.assert_allclose(d1[f], d2[f], atol=1e-9)
        assert f.sum() > 100


def test_scan_from_inside_an_obstacle_is_all_invalid():
    s = simulate_scan(World(room()), Pose2D(0.02, 2.0, 0.0), 0.0, LidarModel(), np.random.default_rng(0))
    assert not s.scan.valid.any()


def test_dynamic_obstacle_is_seen_where_it_is_at_time_t():
    d = DynamicObstacle(0.3, ((4.0, -5.0), (4.0, 5.0)), speed=1.0)
    w = World(empty(), dynamic=(d,))
    model = LidarModel(quantize_m=0.0)
    at5 = simulate_scan(w, Pose2D(0.0, 0.0, 0.0), 5.0, model, np.random.default_rng(0))  # at (4, 0)
    at0 = simulate_scan(w, Pose2D(0.0, 0.0, 0.0), 0.0, model, np.random.default_rng(0))  # at (4, -5)
    mid = at5.scan.count // 2
    assert at5.scan.ranges[mid] == pytest.approx(3.7)
    assert not at0.scan.valid[mid]
    k = int(np.argmin(np.where(at0.scan.valid, at0.scan.ranges, np.inf)))
    assert at0.scan.angles[k] == pytest.approx(math.atan2(-5.0, 4.0), abs=math.radians(0.5))


def test_lidar_feed_gives_the_mock_sick_order_ranges_at_the_pose_of_time_t():
    from agv_runtime.devtools.sim.feed import LidarFeed

    w = World(room())
    model = LidarModel(noise_std=0.01)
    feed = LidarFeed(w, model, lambda t: Pose2D(1.0 + t, 2.5, 0.0), seed=3)
    r = feed(2.0)
    ref = simulate_scan(w, Pose2D(3.0, 2.5, 0.0), 2.0, model, np.random.default_rng(3))
    np.testing.assert_array_equal(r, ref.sick_ranges)
    assert r.shape == (541,) and feed.last.scan.stamp == 2.0
    assert r[270] == pytest.approx(9.95 - 3.0, abs=0.05)


def test_culled_shape_casting_matches_the_full_reference_on_many_shapes():
    # cast_world tests each box and disk only on the beams inside the angle it subtends and
    # walks the grid with empty-space skipping; the beams x shapes reference must agree, for a
    # mirrored (upside-down) fan, an unwrapped heading, short ranges and an uneven fan.
    rng = np.random.default_rng(1)
    occ = np.where(rng.random((200, 300)) < 0.003, 100, 0).astype(np.int8)
    g = GridMap(occ, RES, -2.0, -1.0)
    boxes = tuple(BoxObstacle((float(x), float(y)), (float(a), float(b)), float(t)) for x, y, a, b, t in
                  zip(rng.uniform(-3, 15, 300), rng.uniform(-2, 10, 300), rng.uniform(0.05, 1.5, 300),
                      rng.uniform(0.05, 1.5, 300), rng.uniform(-4, 4, 300)))
    circles = tuple(CircleObstacle((float(x), float(y)), float(r)) for x, y, r in
                    zip(rng.uniform(-3, 15, 200), rng.uniform(-2, 10, 200), rng.uniform(0.02, 1.0, 200)))
    w = World(g, boxes, circles, (DynamicObstacle(0.3, ((0.0, 0.0), (10.0, 5.0)), 0.7, loop=True),))
    model = LidarModel()
    hits = 0
    for trial in range(120):
        x, y, t, yaw = rng.uniform(-3, 15), rng.uniform(-2, 10), rng.uniform(0, 30), rng.uniform(-10, 10)
        angles = (yaw + model.sensor_angles, yaw - model.sensor_angles, rng.uniform(-7, 7, 300))[trial % 3]
        rmax = (20.0, 3.0, 0.5)[trial % 4 % 3]
        got = cast_world(w, x, y, angles, t, rmax)
        ref = np.minimum(cast_grid_numpy(w, x, y, angles, rmax),
                         np.minimum(cast_circles(w.circles_at(t), x, y, angles), cast_boxes(w.box_array(), x, y, angles)))
        ref = np.where(ref <= rmax, ref, np.inf)
        assert np.array_equal(np.isinf(got), np.isinf(ref)), trial
        f = np.isfinite(got)
        np.testing.assert_allclose(got[f], ref[f], atol=1e-9)
        hits += int(f.sum())
    assert hits > 10000


def test_grid_walk_with_skipping_matches_the_plain_walk_in_a_warehouse():
    from agv_runtime.devtools.maps.generate import warehouse

    w = World(warehouse())
    rng = np.random.default_rng(5)
    angles = rng.uniform(-math.pi, math.pi, 2000)
    for _ in range(5):
        x, y = rng.uniform(1, 59), rng.uniform(1, 39)
        d1 = cast_grid(w, x, y, angles, 20.0)
        d2 = cast_grid_numpy(w, x, y, angles, 20.0)
        assert np.array_equal(np.isinf(d1), np.isinf(d2))
        np.testing.assert_allclose(d1[np.isfinite(d1)], d2[np.isfinite(d2)], atol=1e-9)
