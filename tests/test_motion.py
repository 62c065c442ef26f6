"""The candidate-motion layer: exact arc checks, speed-dependent margins, people, escapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_runtime.config import load_config
from agv_runtime.planning.motion import MotionInputs, MotionSelector, arc_poses, speed_profile
from agv_runtime.types import STOP, Pose2D, VelocityCommand

CFG = load_config(None)
R = 0.25


def selector(**over) -> MotionSelector:
    import dataclasses

    mc = dataclasses.replace(CFG.planner.motion, **over)
    r = CFG.robot
    return MotionSelector(mc, R, r.v_max, r.omega_max, r.acc_max, r.alpha_max)


def straight_path(x0=0.0, x1=8.0, y=0.0):
    n = int(round((x1 - x0) / 0.05)) + 1
    return np.stack([np.linspace(x0, x1, n), np.full(n, y)], axis=1)


def wall(x0, x1, y, step=0.01):
    xs = np.arange(x0, x1 + 1e-9, step)
    return np.stack([xs, np.full(xs.size, y)], axis=1)


def test_the_static_contact_matches_a_dense_rollout():
    # The candidate pass's exact circle-arc contact (the arc length after which the disk of
    # radius + contact_margin first holds a point) against the arc sampled every 0.5 mm, forward
    # and reverse; past the rollout's length the pass need not look (it reports later or never).
    sel = selector()
    reach = R + CFG.planner.motion.contact_margin
    mc = CFG.planner.motion
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(200):
        pts = rng.uniform(-3.0, 3.0, (40, 2))
        kappa = 0.0 if rng.random() < 0.2 else rng.uniform(-2.0, 2.0)
        v = float(rng.choice([0.3, -0.15]))
        direction = 1.0 if v > 0.0 else -1.0
        inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, pts, np.zeros((0, 5)), straight_path(), 2.5,
                           VelocityCommand(0.3, 0.0))
        contact = sel.evaluate(inp, VelocityCommand(v, kappa * v)).static_free
        s = np.linspace(0.0, 8.0, 16001)
        x, y, _ = arc_poses(0.0, 0.0, 0.0, np.array([kappa]), direction * s[None, :])
        d = np.hypot(x[0][:, None] - pts[:, 0], y[0][:, None] - pts[:, 1])
        near_now = np.hypot(pts[:, 0], pts[:, 1])
        # A point already nearer than the reach only counts once the disk comes 5 mm closer.
        eff = np.minimum(reach, np.maximum(near_now - 0.005, 0.0))
        inside = (d < eff[None, :]).any(axis=1)
        expect = s[np.argmax(inside)] if inside.any() else math.inf
        if kappa != 0.0 and expect > 2.0 * math.pi / abs(kappa):
            expect = math.inf  # one turn at most
        _, length = speed_profile(0.0, abs(v), CFG.robot.acc_max, mc.brake_decel, np.array([mc.horizon]))
        if expect <= float(length[0]):
            assert contact == pytest.approx(expect, abs=2e-3)
            compared += 1
        else:
            assert contact > float(length[0]) - 1e-9
    assert compared > 50


def test_speed_profile_ramps_and_holds():
    u, s = speed_profile(0.0, 0.5, 1.0, 2.0, np.array([0.25, 0.5, 1.0]))
    assert u.tolist() == pytest.approx([0.25, 0.5, 0.5])
    assert s.tolist() == pytest.approx([0.03125, 0.125, 0.375])
    u, s = speed_profile(0.5, 0.0, 1.0, 2.0, np.array([0.1, 1.0]))
    assert u.tolist() == pytest.approx([0.3, 0.0]) and s[-1] == pytest.approx(0.0625)


def test_open_floor_drives_the_path_at_full_speed():
    sel = selector()
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.5, 0.0, np.zeros((0, 2)), np.zeros((0, 5)), straight_path(),
                       2.5, VelocityCommand(0.5, 0.0))
    ch = sel.select(inp)
    assert ch.command.v == pytest.approx(0.5) and abs(ch.command.omega) < 1e-9
    assert ch.admissible == ch.candidates


def test_a_wall_ahead_stops_the_robot_before_it():
    sel = selector()
    pts = np.stack([np.full(201, 1.0), np.linspace(-1.0, 1.0, 201)], axis=1)  # wall across x = 1 m
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.5, 0.0, pts, np.zeros((0, 5)), straight_path(), 2.5,
                       VelocityCommand(0.5, 0.0))
    ch = sel.select(inp)
    # At 0.5 m/s the disk (margin 0.12 m) needs 0.075 + 0.125 m to stop: only slower motions or a
    # stop fit in front of the wall, 1 - 0.25 - margin away.
    assert ch.kind != "escape"
    free_needed = ch.command.v * CFG.planner.motion.reaction_time + ch.command.v ** 2 / 2.0
    assert ch.static_free >= free_needed


def test_a_gap_of_two_radii_plus_a_tenth_is_driven_slowly():
    # Walls at y = +-(R + 0.05): the disk's centre has 5 cm each side.
    pts = np.concatenate([wall(0.3, 3.0, R + 0.05), wall(0.3, 3.0, -(R + 0.05))])
    sel = selector()
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, pts, np.zeros((0, 5)), straight_path(), 2.0,
                       VelocityCommand(0.5, 0.0))
    ch = sel.select(inp)
    mc = CFG.planner.motion
    assert ch.kind in ("candidate", "nominal") and ch.command.v > 0.0
    # Slow enough that the speed-dependent margin still fits the 5 cm.
    assert mc.margin_min + mc.margin_per_speed * ch.command.v <= 0.05 + 1e-9
    assert abs(ch.command.omega) < 0.2


def test_the_robot_never_waits_where_a_person_will_walk_into_it():
    # Someone walks straight at the robot at 1 m/s from 2 m; the corridor behind is free.
    sel = selector()
    people = np.array([[2.0, 0.0, -1.0, 0.0, 0.25]])
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, np.zeros((0, 2)), people, straight_path(), 2.5,
                       VelocityCommand(0.5, 0.0))
    ch = sel.select(inp)
    stop = sel.evaluate(inp, STOP)
    assert stop.admissible == 0 and stop.people_ttc <= CFG.planner.motion.people_hard_time
    assert ch.command.v <= 0.0 or abs(ch.command.omega) > 0.0  # it moves out of the way, never stands
    assert ch.people_ttc > stop.people_ttc


def test_the_robot_waits_before_a_crossing_line():
    # A person crosses the path 1 m ahead, left to right, at 0.8 m/s: at 0.5 m/s the robot would
    # reach the crossing just as they do.
    sel = selector()
    people = np.array([[1.0, 1.2, 0.0, -0.8, 0.25]])
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.3, 0.0, np.zeros((0, 2)), people, straight_path(), 2.5,
                       VelocityCommand(0.5, 0.0))
    go = sel.evaluate(inp, VelocityCommand(0.5, 0.0))
    assert go.admissible == 0 and go.people_ttc < 2.0
    ch = sel.select(inp)
    assert ch.command.v < 0.3 and ch.kind != "escape"  # it slows down before the crossing line
    assert ch.people_ttc > CFG.planner.motion.people_hard_time


def test_same_inputs_same_choice():
    sel = selector()
    rng = np.random.default_rng(0)
    pts = rng.uniform(-2.0, 4.0, (300, 2))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.5]
    people = np.array([[3.0, 1.0, -0.5, -0.2, 0.25]])
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.1), 0.2, 0.1, pts, people, straight_path(), 2.0, VelocityCommand(0.3, 0.0))
    assert sel.select(inp) == sel.select(inp)


def _walker(x, y, vx, vy, a, b, speed, r=0.25, half=0.05):
    """A people row with a walkway a -> b (see MotionInputs)."""
    return [x, y, vx, vy, r, a[0], a[1], b[0], b[1], half, speed]


def test_the_robot_never_stands_in_a_walkway_a_pacing_person_turns_round_in():
    # Someone paces across the path 1.2 m ahead (walkway y -1.5 .. 1.5 at x = 1.2) and has just
    # stopped at its far end (speed 0): a constant-velocity prediction sees a still person 1.5 m
    # aside; their walkway says they walk back across the path. Standing 0.9 m short of the
    # line is fine; standing on it is not.
    sel = selector()
    people = np.array([_walker(1.2, 1.5, 0.0, 0.0, (1.2, -1.5), (1.2, 1.5), 0.6)])
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0, np.zeros((0, 2)), people, straight_path(), 2.5,
                       VelocityCommand(0.5, 0.0))
    assert sel.evaluate(inp, STOP).admissible == 1  # waiting before the line
    on_line = MotionInputs(Pose2D(1.2, 0.0, 0.0), 0.0, 0.0, np.zeros((0, 2)), people, straight_path(1.2), 2.5,
                           VelocityCommand(0.5, 0.0))
    assert sel.evaluate(on_line, STOP).admissible == 0  # never waiting on it
    # Without the walkway the same still person is no reason not to stand there.
    plain = MotionInputs(Pose2D(1.2, 0.0, 0.0), 0.0, 0.0, np.zeros((0, 2)), people[:, :5], straight_path(1.2), 2.5,
                         VelocityCommand(0.5, 0.0))
    assert sel.evaluate(plain, STOP).admissible == 1
    # On the line, the person walking back reaches the robot within the hard time anyway.
    assert sel.evaluate(on_line, STOP).people_ttc < CFG.planner.motion.people_hard_time


def test_a_walker_going_away_lets_the_robot_cross_behind_them():
    # The pacer walks away from the path (at y = 0.8, going +y to the walkway's end at 3 m):
    # turning back takes them past 2 x 2.2 m, so crossing now is fine; walking towards the path
    # from the same place, it is not.
    sel = selector()
    away = np.array([_walker(1.5, 0.9, 0.0, 0.6, (1.5, -3.0), (1.5, 3.0), 0.6)])
    towards = np.array([_walker(1.5, 0.9, 0.0, -0.6, (1.5, -3.0), (1.5, 3.0), 0.6)])
    go = VelocityCommand(0.5, 0.0)
    for people, ok in ((away, 1), (towards, 0)):
        inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.5, 0.0, np.zeros((0, 2)), people, straight_path(), 2.5, go)
        assert sel.evaluate(inp, go).admissible == ok


def test_a_wall_past_a_turn_does_not_slow_the_robot_long_before_it():
    # The path turns left at x = 1.2 m; a wall crosses x = 1.6 m. Driving on at speed for the
    # whole horizon would run into the wall, but the robot commits only to the stretch it needs
    # to stop: it is no slower than without the wall, and turns later.
    turn = np.stack([np.full(61, 1.2), np.linspace(0.0, 3.0, 61)], axis=1)
    path = np.concatenate([straight_path(0.0, 1.2), turn[1:]])
    pts = np.stack([np.full(301, 1.6), np.linspace(-1.5, 1.5, 301)], axis=1)
    choices = [selector().select(MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.5, 0.0, p, np.zeros((0, 5)), path, 1.5,
                                              VelocityCommand(0.5, 0.0))) for p in (pts, np.zeros((0, 2)))]
    with_wall, without = choices
    assert with_wall.kind != "escape" and with_wall.command.v >= without.command.v - 1e-9, (with_wall, without)


def test_a_doorway_with_margin_is_driven_at_a_speed_set_by_the_clearance():
    # A 0.66 m doorway (8 cm each side of the disk), 1 m long: driven at >= 0.4 m/s, not crept.
    pts = np.concatenate([wall(0.6, 1.6, R + 0.08), wall(0.6, 1.6, -(R + 0.08))])
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.4, 0.0, pts, np.zeros((0, 5)), straight_path(), 1.5,
                       VelocityCommand(0.5, 0.0))
    ch = selector().select(inp)
    mc = CFG.planner.motion
    assert ch.command.v >= 0.4 and abs(ch.command.omega) < 0.2, ch
    assert mc.margin_min + mc.margin_per_speed * ch.command.v <= 0.08 + 1e-9


def test_the_goal_is_approached_at_the_braking_speed_not_crept():
    # The path ends 1.2 m ahead (the carrot is its end): below the goal braking cap the fastest
    # motion is the cheapest; the rollout past the goal does not count as leaving the path.
    from agv_runtime.planning.velocity import goal_braking_speed

    cap = goal_braking_speed(1.2, CFG.planner.local.goal_tolerance, CFG.robot.acc_max)
    inp = MotionInputs(Pose2D(0.0, 0.0, 0.0), 0.5, 0.0, np.zeros((0, 2)), np.zeros((0, 5)), straight_path(0.0, 1.2),
                       1.5, VelocityCommand(0.5, 0.0), v_cap=cap)
    ch = selector().select(inp)
    assert ch.command.v == pytest.approx(min(0.5, cap)) and abs(ch.command.omega) < 1e-9, ch
