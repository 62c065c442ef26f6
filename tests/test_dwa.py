"""The textbook DWA: window, arcs, costmap costs, critics and choices on hand-made scans; the
move_base follower's replanning, recoveries and failure inside the runtime core."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.planning.dwa import INSCRIBED, LETHAL, DwaParams, DwaPlanner, OscillationGuard
from agv_runtime.types import STOP, Pose2D, Scan, VelocityCommand

DEG = math.pi / 180.0


def planner(**kw):
    return DwaPlanner(0.25, 0.5, 0.8, 1.0, 2.0, 0.05, DwaParams(**kw))


def scan_of(ranges):
    return Scan.from_ranges(0.0, -135 * DEG, 0.5 * DEG, np.asarray(ranges, float), range_max=20.0)


def line_path(x1, y1, n=60):
    s = np.linspace(0.0, 1.0, n)
    return np.stack([x1 * s, y1 * s], axis=1)


def test_window_is_one_period_of_acceleration_around_the_measured_velocity():
    p = planner()
    v, w = p.window(VelocityCommand(0.3, 0.0))
    assert v.size == 8 * 21
    assert v.min() == pytest.approx(0.25) and v.max() == pytest.approx(0.35)
    assert w.min() == pytest.approx(-0.1) and w.max() == pytest.approx(0.1)
    assert np.any((w == 0.0) & (v == v.max()))  # straight ahead at full window speed is sampled
    v0, w0 = p.window(STOP)  # standing: v from 0 (turning on the spot is a candidate)
    assert v0.min() == 0.0 and v0.max() == pytest.approx(0.05)
    vt, _ = p.window(VelocityCommand(0.5, 0.0))  # at v_max the window is clipped
    assert vt.max() == pytest.approx(0.5)


def test_rollout_is_exact_arcs():
    p = planner(sim_time=2.0, sim_dt=0.1)
    x, y, th = p.rollout(np.array([0.5, 0.5]), np.array([0.0, 0.5]))
    assert x.shape == (2, 20)
    assert x[0, -1] == pytest.approx(1.0) and y[0, -1] == 0.0  # 2 s straight at 0.5 m/s
    r = 1.0  # v / omega = 1 m: 1 rad along that circle after 2 s
    assert x[1, -1] == pytest.approx(r * math.sin(1.0)) and y[1, -1] == pytest.approx(r * (1 - math.cos(1.0)))
    assert th[1, -1] == pytest.approx(1.0)


def test_inflation_cost_follows_costmap_2d():
    p = planner(footprint_padding=0.02, inflation_radius=0.55, cost_scaling_factor=10.0)
    c = p.cost_of_distance(np.array([0.0, 0.2, 0.27, 0.37, 0.54, 0.56]))
    assert c[0] == LETHAL and c[1] == INSCRIBED and c[2] == INSCRIBED  # inscribed = 0.25 + 0.02
    assert c[3] == pytest.approx(252.0 * math.exp(-1.0))
    assert 0.0 < c[4] < c[3] and c[5] == 0.0


def test_free_space_goes_straight_at_the_goal_and_turns_toward_a_goal_aside():
    p = planner()
    free = np.zeros((0, 2))
    ahead = p.evaluate(free, line_path(1.5, 0.0), VelocityCommand(0.3, 0.0))
    # Straight to within one omega sample (0.01 rad/s: the distance maps' cells are 2.5 cm).
    assert ahead.valid and ahead.command.v == pytest.approx(0.35) and abs(ahead.command.omega) <= 0.011
    left = p.evaluate(free, line_path(0.0, 1.5), VelocityCommand(0.3, 0.0))
    assert left.command.omega == pytest.approx(0.1)  # as hard as the window allows
    right = p.evaluate(free, line_path(0.0, -1.5), VelocityCommand(0.3, 0.0))
    assert right.command.omega == pytest.approx(-0.1)


def test_boxed_in_has_no_admissible_pair():
    p = planner()
    boxed = scan_of(np.full(541, 0.26))  # every return 1 cm from the disk: inside the inscribed radius
    choice = p.evaluate(boxed.points(), line_path(1.5, 0.0), VelocityCommand(0.3, 0.0))
    assert not choice.valid and choice.command == STOP and choice.admissible == 0
    assert p.plan(boxed, (5.0, 0.0), VelocityCommand(0.3, 0.0)) == STOP


def test_a_wall_ahead_rules_out_the_arcs_that_reach_it():
    p = planner()
    wall = np.stack([np.full(41, 0.9), np.linspace(-1.0, 1.0, 41)], axis=1)  # 0.9 m ahead, across
    fast = p.evaluate(wall, line_path(1.5, 0.0), VelocityCommand(0.5, 0.0))
    # At 0.45-0.5 m/s every arc of 1.7 s reaches the wall: nothing admissible, the robot brakes.
    assert not fast.valid
    slow = p.evaluate(wall, line_path(1.5, 0.0), VelocityCommand(0.2, 0.0))
    assert slow.valid and slow.command.v < 0.25
    assert slow.clearance > p.params.footprint_padding


def test_faster_arcs_keep_the_protective_fields_lateral_margin():
    p = DwaPlanner(0.25, 0.5, 0.8, 1.0, 2.0, 0.05, DwaParams(footprint_padding=0.02),
                   speed_padding=((0.1, 0.2, 0.35, 0.5), (0.02, 0.03, 0.04, 0.05)))
    lr = p.lethal_radius(np.array([0.0, 0.05, 0.15, 0.3, 0.5]))
    assert lr == pytest.approx([0.27, 0.27, 0.28, 0.29, 0.30])
    # A post 0.29 m beside the straight line: passing at 0.45-0.5 m/s would enter the 0.05 m
    # field margin, so the DWA only passes it after slowing below 0.35 m/s.
    post = np.array([[0.6, 0.29]])
    fast = p.evaluate(post, line_path(1.5, 0.0), VelocityCommand(0.5, 0.0))
    assert not fast.valid or fast.clearance >= 0.05 - 1e-9
    slow = p.evaluate(post, line_path(1.5, 0.0), VelocityCommand(0.3, 0.0))
    assert slow.valid and slow.clearance >= 0.04 - 1e-9


def test_the_speed_cap_leaves_turning_on_the_spot():
    p = planner()
    choice = p.evaluate(np.zeros((0, 2)), line_path(1.5, 0.0), STOP, v_cap=0.0)
    assert choice.valid and choice.command.v == 0.0


def test_goal_distance_follows_free_space_not_the_straight_line():
    """A wall between the robot and a local goal straight ahead, open on the left: the goal's
    wavefront runs round the wall, so the robot turns left rather than pressing on."""
    p = planner()
    wall = np.stack([np.full(60, 0.8), np.linspace(-1.5, 0.3, 60)], axis=1)
    path = np.array([[0.0, 0.0], [0.3, 0.6], [0.8, 0.7], [1.3, 0.6], [1.4, 0.0]])
    path = np.concatenate([np.linspace(path[k], path[k + 1], 20) for k in range(len(path) - 1)])
    choice = p.evaluate(wall, path, VelocityCommand(0.2, 0.0))
    assert choice.valid and choice.command.omega > 0.0


def test_oscillation_guard_bars_the_other_turn_until_the_robot_moves_or_turns():
    g = OscillationGuard(0.05, 0.05, 0.2)
    at = Pose2D(0.0, 0.0, 0.0)
    assert g.allowed(at) == 0
    g.chosen(VelocityCommand(0.0, 0.3), at)
    assert g.allowed(Pose2D(0.0, 0.0, 0.1)) == 1
    assert g.allowed(Pose2D(0.0, 0.0, 0.25)) == 0  # turned past the reset angle
    g.chosen(VelocityCommand(0.0, -0.3), at)
    assert g.allowed(Pose2D(0.06, 0.0, 0.0)) == 0  # moved past the reset distance
    g.chosen(VelocityCommand(0.3, 0.3), at)  # driving, not turning on the spot: no flag
    assert g.allowed(at) == 0

    p = planner()
    barred = p.evaluate(np.zeros((0, 2)), line_path(-0.5, -1.4), STOP, rotate_sign=1)
    assert barred.command.omega >= 0.0  # the goal is behind on the right, but right turns are barred
    free = p.evaluate(np.zeros((0, 2)), line_path(-0.5, -1.4), STOP, rotate_sign=0)
    assert free.command.omega < 0.0


def test_plan_is_one_fast_deterministic_step():
    p = planner()
    rng = np.random.default_rng(3)
    scan = scan_of(rng.uniform(0.6, 4.0, 541))
    a = p.plan(scan, (3.0, 0.5), VelocityCommand(0.3, 0.0))
    b = p.plan(scan, (3.0, 0.5), VelocityCommand(0.3, 0.0))
    assert a == b


# ------------------------------------------------------------------ the move_base follower in the core


@pytest.fixture(scope="module")
def clutter_world():
    from agv_runtime.devtools.worlds import generate_world

    return generate_world("clutter", 2)


def test_follower_replans_with_the_obstacle_layer_and_reaches_a_mapless_field(clutter_world):
    """Map-less clutter world (every obstacle unknown): the follower's global path is re-planned
    with the obstacle layer's cells marked, and the run reaches the goal without contact."""
    from agv_runtime.devtools.bench.nav_worlds import world_config
    from agv_runtime.devtools.sim.fast import run_scenario_core

    w = clutter_world
    cfg = world_config(w, None, [])
    res = run_scenario_core(w.scenario(), cfg, w.grid, "dwa")
    s = res.summary
    assert s.reached and not s.collision
    assert s.replans >= 3  # the global plan followed the memory as obstacles came into view
    assert s.stop_events == 0


def test_follower_gives_up_after_its_recoveries():
    """A goal behind a closed wall the map does not know: no route, so the recoveries run
    (state recovering, rotate) and then the goal fails with the reason."""
    from agv_runtime.devtools.sim.baselines import DwaFollower, MoveBaseParams, make_core
    from agv_runtime.planning.hybrid import FAILED, RECOVERING

    cfg, grid = _open_hall()
    core = make_core(cfg, grid, "dwa")
    follower = core.planner
    assert isinstance(follower, DwaFollower)
    follower.mb = MoveBaseParams(controller_patience=1.0, oscillation_timeout=4.0, max_recoveries=2)
    from agv_runtime.planning.global_planner import GlobalPlanner

    plan = GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_).plan((2.0, 5.0), (8.0, 5.0))
    follower.install_plan(plan, is_replan=False)
    # A wall of returns 0.5 m ahead across the whole field of view, whatever the heading.
    scan = scan_of(np.full(541, 0.5))
    statuses, t, pose = [], 0.0, Pose2D(2.0, 5.0, 0.0)
    dt = cfg.control.period
    for _ in range(2000):
        res = follower.step(scan, pose, t)
        statuses.append(res.diagnostics.status)
        if res.diagnostics.status == FAILED:
            break
        # The robot does what it is told (turning on the spot in the recoveries).
        pose = Pose2D(pose.x, pose.y, pose.theta + res.command.omega * dt)
        t += dt
    assert RECOVERING in statuses
    assert statuses[-1] == FAILED
    assert t < 60.0  # two recoveries of a full turn each, then the end: no endless loop
    assert "recoveries did not help" in res.diagnostics.failure
    assert res.command == STOP


def _open_hall():
    from agv_runtime.config import load_config
    from agv_runtime.devtools.sim.cli import DEFAULT_CONFIG
    from agv_runtime.planning.grid_map import GridMap

    cfg = load_config(DEFAULT_CONFIG, [])
    occ = np.zeros((200, 200), dtype=np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 100
    return cfg, GridMap(occ, 0.05, 0.0, 0.0)


def test_follower_does_not_mark_tracked_people_in_its_obstacle_layer():
    """A moving person's returns clear but do not mark the layer the global plan is re-planned
    on (no trail), and cells already marked where a tracked person stands are forgotten."""
    from agv_runtime.devtools.sim.baselines import make_core
    from agv_runtime.planning.global_planner import GlobalPlanner
    from agv_runtime.planning.robust import Perception

    cfg, grid = _open_hall()
    follower = make_core(cfg, grid, "dwa").planner
    plan = GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_).plan((2.0, 5.0), (8.0, 5.0))
    follower.install_plan(plan, is_replan=False)
    ranges = np.full(541, 25.0)
    ranges[260:281] = 1.5  # a person 1.5 m ahead (beams around 0 deg)
    pose = Pose2D(2.0, 5.0, 0.0)
    s0 = Scan.from_ranges(0.0, -135 * DEG, 0.5 * DEG, ranges, range_max=20.0)
    follower.step(s0, pose, 0.0)  # untracked: the returns mark
    assert follower.memory.points_near(3.5, 5.0, 0.3).shape[0] > 0
    person = np.zeros((1, 11))
    person[0, :5] = (3.5, 5.0, -0.5, 0.0, 0.25)
    moving = np.zeros(541, dtype=bool)
    moving[260:281] = True
    s1 = Scan.from_ranges(0.05, -135 * DEG, 0.5 * DEG, ranges, range_max=20.0)
    follower.step(s1, pose, 0.05, Perception(person, moving))
    assert follower.memory.points_near(3.5, 5.0, 0.3).shape[0] == 0
