"""The lockstep runner end to end with small controllers written here, the pure-pursuit
baseline, the PNG plot and the scenario map generator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.devtools.sim import make_scenario_maps as maps
from agv_runtime.devtools.sim.baselines import AStarPursuit, PurePursuit, PursuitParams, pure_pursuit_command
from agv_runtime.devtools.sim.fast import FastSettings, run_fast, run_scenario_fast, settings_for
from agv_runtime.devtools.sim.plot import plot_run
from agv_runtime.devtools.sim.raycast import LidarModel
from agv_runtime.devtools.sim.scenario import load_scenario
from agv_runtime.devtools.sim.world import BoxObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.map_io import load_map as read_map
from agv_runtime.types import STOP, Pose2D, VelocityCommand

REPO = Path(__file__).resolve().parents[1]


def grid_of(canvas: maps.Canvas) -> GridMap:
    return GridMap(np.where(canvas.occ, 100, 0).astype(np.int8), maps.RES, 0.0, 0.0)


HALL = grid_of(maps.hall())


class LineFollower:
    """Pure pursuit on the straight line from where it got its goal to that goal; slows down in
    proportion to the free range straight ahead when ``careful`` (so its commands depend on the
    noisy scan), stopping 0.6 m before anything."""

    def __init__(self, careful: bool = True, v_max: float = 0.5, lookahead: float = 0.7):
        self.careful, self.v_max, self.lookahead = careful, v_max, lookahead
        self.a = self.b = None
        self.goals_set = []

    def set_goal(self, pose, goal_xy):
        self.a, self.b = np.array([pose.x, pose.y]), np.array(goal_xy, float)
        self.goals_set.append(tuple(goal_xy))

    def __call__(self, scan, pose, t):
        u = self.b - self.a
        L = float(np.hypot(*u))
        u = u / L
        p = np.array([pose.x, pose.y])
        s = min(L, float((p - self.a) @ u) + self.lookahead)
        target = self.a + s * u
        c, si = math.cos(pose.theta), math.sin(pose.theta)
        d = target - p
        lx, ly = c * d[0] + si * d[1], -si * d[0] + c * d[1]
        if math.atan2(ly, lx) > 1.0 or math.atan2(ly, lx) < -1.0:
            return VelocityCommand(0.0, math.copysign(0.8, ly))
        v = min(self.v_max, float(np.hypot(*(self.b - p))))
        if self.careful:
            ahead = scan.valid & (np.abs(scan.angles) < math.radians(15))
            front = float(scan.ranges[ahead].min()) if ahead.any() else scan.range_max
            v = max(0.0, min(v, 0.8 * (front - 0.6)))
        kappa = 2.0 * ly / max(lx * lx + ly * ly, 1e-9)
        return VelocityCommand(v, max(-0.8, min(0.8, kappa * v)))


SETTINGS = FastSettings(period=0.05, robot_radius=0.25, goal_tolerance=0.2, lidar=LidarModel(noise_std=0.01), seed=5)


def test_reaches_a_goal_across_the_hall():
    res = run_fast(World(HALL), Pose2D(2.0, 8.0, 0.0), [(22.0, 8.0)], LineFollower(), SETTINGS, time_limit=80.0)
    s = res.summary
    assert s.reached and not s.collision
    assert 19.8 <= s.path_length_m <= 19.8 + 0.03
    assert s.time_s == pytest.approx(s.ticks * 0.05)
    assert 39.0 < s.time_s < 42.0
    assert s.min_clearance_m == pytest.approx(2.0 - 0.2 - 0.25, abs=1e-9)  # at the start, west wall
    assert res.goal_times == [s.time_s] and s.extra["goals_reached"] == 1
    assert res.commands.shape == (s.ticks, 2) and res.poses.shape == (s.ticks, 3)
    assert res.track[0, 0] == 0.0 and np.all(np.diff(res.track[:, 0]) > 0)


def blocked_world() -> World:
    return World(HALL, boxes=(BoxObstacle((12.0, 8.0), (0.6, 2.0), 0.0),))


def test_careful_controller_stops_short_blind_one_collides():
    careful = run_fast(blocked_world(), Pose2D(2.0, 8.0, 0.0), [(22.0, 8.0)], LineFollower(True), SETTINGS, 40.0)
    assert not careful.summary.reached and not careful.summary.collision
    assert careful.summary.time_s == pytest.approx(40.0)
    # It creeps up to 0.6 m (sensor at the centre) before the face at x = 11.7.
    assert careful.summary.min_clearance_m == pytest.approx(0.6 - 0.25, abs=0.03)
    blind = run_fast(blocked_world(), Pose2D(2.0, 8.0, 0.0), [(22.0, 8.0)], LineFollower(False), SETTINGS, 40.0)
    assert blind.summary.collision and not blind.summary.reached
    t, x, y = blind.contact
    assert 11.45 < x <= 11.45 + 0.011 and y == pytest.approx(8.0, abs=1e-6)
    assert blind.summary.time_s == pytest.approx(t)
    assert blind.summary.min_clearance_m < 0.0


def test_runs_are_deterministic_bit_for_bit():
    runs = [run_fast(blocked_world(), Pose2D(2.0, 8.0, 0.1), [(22.0, 8.0)], LineFollower(True), SETTINGS, 30.0)
            for _ in range(2)]
    a, b = runs
    assert np.array_equal(a.commands, b.commands)
    assert np.array_equal(a.track, b.track)
    ja, jb = a.summary.to_json(), b.summary.to_json()
    for k in ("tick_ms_p50", "tick_ms_p99"):
        ja.pop(k), jb.pop(k)
    assert ja == jb
    other = run_fast(blocked_world(), Pose2D(2.0, 8.0, 0.1), [(22.0, 8.0)], LineFollower(True),
                     FastSettings(lidar=LidarModel(noise_std=0.01), seed=6), 30.0)
    assert not np.array_equal(a.commands, other.commands)  # the noise does reach the controller


def test_round_trip_visits_goals_in_turn():
    ctl = LineFollower()
    res = run_fast(World(HALL), Pose2D(2.0, 8.0, 0.0), [(12.0, 8.0), (2.5, 8.0)], ctl, SETTINGS, 120.0)
    assert res.summary.reached and not res.summary.collision
    assert ctl.goals_set == [(12.0, 8.0), (2.5, 8.0)]
    assert len(res.goal_times) == 2 and res.goal_times[0] < res.goal_times[1] == res.summary.time_s
    # 2 -> 11.8 m, turn (turning in place, then a short arc), 11.8 -> 2.7 m.
    assert 9.8 + 9.1 <= res.summary.path_length_m <= 9.8 + 9.1 + 0.3


def test_pure_pursuit_command_geometry():
    path = np.column_stack([np.linspace(0, 10, 101), np.zeros(101)])
    p = PursuitParams(lookahead=1.0)
    cmd, near = pure_pursuit_command(path, Pose2D(2.0, 0.5, 0.0), 0, p)
    assert near == 20
    # Target: first node >= 1 m away after the nearest -> (2.9, 0), robot-frame (0.9, -0.5).
    lx, ly = 0.9, -0.5
    assert cmd.omega / cmd.v == pytest.approx(2 * ly / (lx * lx + ly * ly))
    behind, _ = pure_pursuit_command(path, Pose2D(2.0, 0.0, math.pi), 0, p)
    assert behind.v == 0.0 and abs(behind.omega) == p.omega_max
    done, idx = pure_pursuit_command(path, Pose2D(9.9, 0.0, 0.0), 50, p)
    assert done == STOP and idx == 100


def test_astar_pursuit_baseline_follows_a_path_round_a_corner():
    grid = grid_of(maps.lcorridor())
    corner = [(3.5, 3.5), (18.5, 3.5), (18.5, 14.5)]
    dense = np.vstack([np.linspace(corner[k], corner[k + 1], 200) for k in range(2)])
    calls = []

    def plan(start_xy, goal_xy):
        calls.append((start_xy, goal_xy))
        return dense

    ctl = AStarPursuit(plan)
    res = run_fast(World(grid), Pose2D(3.5, 3.5, 0.0), [(18.5, 14.5)], ctl, SETTINGS, 100.0)
    assert calls == [((3.5, 3.5), (18.5, 14.5))]
    assert res.summary.reached and not res.summary.collision
    assert res.summary.min_clearance_m > 0.5
    assert isinstance(ctl.follower, PurePursuit) and ctl.follower.progress > 300


def test_scenario_file_runs_through_the_runner():
    scn = load_scenario(REPO / "config" / "scenarios" / "paper_kp_behind.yaml")
    grid = read_map(scn.map_path)
    corner = np.vstack([np.linspace((3.5, 3.5), (18.5, 3.5), 100), np.linspace((18.5, 3.5), (18.5, 14.5), 100)])
    res = run_scenario_fast(scn, grid, PurePursuit(corner), settings_for(scn))
    # The blind baseline drives straight into the obstacle behind the corner key point.
    assert res.summary.collision and not res.summary.reached
    assert res.contact[2] == pytest.approx(7.0 - 0.4 - 0.25, abs=0.02)


def test_plot_writes_a_png(tmp_path):
    w = blocked_world()
    res = run_fast(w, Pose2D(2.0, 8.0, 0.0), [(22.0, 8.0)], LineFollower(False), SETTINGS, 40.0)
    out = plot_run(tmp_path / "run.png", HALL, world=w, planned_path_xy=np.array([[2, 8], [22, 8]]),
                   key_points_xy=np.array([[2, 8], [22, 8]]), track_xy=res.track[:, 1:3], start=(2, 8),
                   goals=[(22, 8)], contact_xy=res.contact[1:], t_end=res.summary.time_s, title="blocked")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_map_generator_is_deterministic_and_matches_the_committed_maps(tmp_path):
    maps.main([str(tmp_path)])
    committed = REPO / "config" / "scenarios" / "maps"
    for name in maps.MAPS:
        for ext in ("pgm", "yaml"):
            assert (tmp_path / f"{name}.{ext}").read_bytes() == (committed / f"{name}.{ext}").read_bytes()
    g = read_map(committed / "door.yaml")
    assert (g.width, g.height, g.resolution) == (400, 240, 0.05)
    i, j = g.world_to_cell(np.array([10.0, 10.0, 5.0]), np.array([6.0, 3.0, 6.0]))
    assert list(g.occupancy[j, i]) == [0, 100, 0]  # the door, the wall, a room
