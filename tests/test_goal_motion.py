"""A goal's heading, tight tolerance and speed caps, and Pause/Resume, inside RuntimeCore.tick
(agv_runtime/runtime/goal_motion.py), in closed loop; recorded and replayed bit for bit."""

from __future__ import annotations

import json
import math

from agv_runtime.cli import main
from agv_runtime.planning.hybrid import PlannerStatus
from agv_runtime.runtime import tick_record
from agv_runtime.runtime.core import CoreEventKind, GoalRequest, Pause, Resume, RuntimeMode
from tests.replay_rig import record_run
from tests.test_runtime_core import make, run


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def test_the_robot_turns_in_place_to_the_goal_heading_before_it_counts_as_arrived():
    cfg, _, core, world = make()
    goal = GoalRequest(6.0, 8.0, "test", theta=math.pi / 2, theta_tolerance=0.05)
    outs, poses = run(core, cfg, world, 500, {0: [goal]})
    arrived = next(k for k, o in enumerate(outs) if o.mode is RuntimeMode.ARRIVED)
    reached = next(k for k, o in enumerate(outs) if o.diagnostics is not None and o.diagnostics.status is PlannerStatus.GOAL_REACHED)
    assert reached < arrived  # the planner got there first, then the turn
    align = outs[reached + 1:arrived]
    assert len(align) > 5 and all(o.command.v == 0.0 for o in align) and max(abs(o.command.omega) for o in align) > 0.1
    assert abs(_wrap(outs[arrived].pose.pose.theta - math.pi / 2)) <= 0.05
    assert abs(_wrap(poses[-1].theta - math.pi / 2)) <= 0.05 + 0.02  # true heading
    assert math.hypot(poses[arrived].x - poses[reached].x, poses[arrived].y - poses[reached].y) < 0.02  # in place
    assert outs[arrived].goal_request is goal and all(o.command.v == 0.0 and o.command.omega == 0.0 for o in outs[arrived + 2:])


def test_a_tolerance_tighter_than_the_planners_is_closed_by_a_slow_approach():
    cfg, _, core, world = make()
    tol = 0.05
    assert tol < cfg.planner.local.goal_tolerance
    outs, poses = run(core, cfg, world, 500, {0: [GoalRequest(6.0, 8.6, "test", tolerance=tol)]})
    arrived = next(k for k, o in enumerate(outs) if o.mode is RuntimeMode.ARRIVED)
    est = outs[arrived].pose.pose
    assert math.hypot(est.x - 6.0, est.y - 8.6) <= tol
    assert math.hypot(poses[-1].x - 6.0, poses[-1].y - 8.6) <= tol + 0.03
    reached = next(k for k, o in enumerate(outs) if o.diagnostics is not None and o.diagnostics.status is PlannerStatus.GOAL_REACHED)
    assert max(abs(o.command.v) for o in outs[reached + 1:arrived]) <= 0.1 + 1e-9  # creeps


def test_speed_caps_hold_on_the_way():
    cfg, _, core, world = make()
    outs, _ = run(core, cfg, world, 300, {0: [GoalRequest(14.0, 8.0, "test", max_speed=0.2, max_omega=0.3)]})
    assert max(o.command.v for o in outs) <= 0.2 + 1e-12 and max(abs(o.command.omega) for o in outs) <= 0.3 + 1e-12
    assert max(o.planner_command.v for o in outs) > 0.3  # the planner wanted more
    cfg2, _, core2, world2 = make()
    outs2, _ = run(core2, cfg2, world2, 300, {0: [GoalRequest(14.0, 8.0, "test")]})
    assert max(o.command.v for o in outs2) > 0.3


def test_pause_holds_the_wheels_and_resume_ramps_up():
    cfg, _, core, world = make()
    outs, poses = run(core, cfg, world, 200, {0: [GoalRequest(14.0, 8.0, "test")], 60: [Pause()], 100: [Resume()]})
    assert outs[59].command.v > 0.2
    assert all(o.command == type(o.command)(0.0, 0.0) and o.paused for o in outs[60:100])
    assert [e.kind for e in outs[60].events] == [CoreEventKind.PAUSED] and not outs[100].paused
    assert [e.kind for e in outs[100].events] == [CoreEventKind.RESUMED]
    assert outs[60].goal_request is not None and outs[99].mode is RuntimeMode.DRIVING  # the goal is kept
    dv = cfg.robot.acc_max * cfg.control.period
    ramp = [o.command.v for o in outs[99:130]]
    assert all(b - a <= dv + 1e-12 for a, b in zip(ramp, ramp[1:])) and ramp[-1] > 0.2
    assert math.hypot(poses[99].x - poses[62].x, poses[99].y - poses[62].y) < 0.01


def test_the_new_commands_survive_the_tick_record():
    cmds = (GoalRequest(1.0, 2.0, "vda5050", theta=0.5, tolerance=0.05, theta_tolerance=0.1, max_speed=0.3, max_omega=0.4),
            GoalRequest(1.0, 2.0, "zenoh"), Pause(), Resume())
    for c in cmds:
        body = tick_record.encode_command(c)
        assert tick_record.decode_command(json.loads(json.dumps(body))) == c
    assert tick_record.encode_command(cmds[1]) == {"type": "goal", "x": 1.0, "y": 2.0, "source": "zenoh"}


def test_a_run_with_heading_caps_and_pause_replays_bit_for_bit(tmp_path, capsys):
    commands = {0: (GoalRequest(4.5, 8.0, "vda5050", theta=1.2, theta_tolerance=0.05, tolerance=0.08, max_speed=0.3),),
                40: (Pause(),), 60: (Resume(),)}
    rec = record_run(tmp_path, ticks=360, commands=commands, plan_delay=2)
    assert max(v for v, _ in rec.commands) <= 0.3 + 1e-12 and "arrived" in rec.modes
    assert all(c == (0.0, 0.0) for c in rec.commands[40:60])
    capsys.readouterr()
    rc = main(["replay", str(rec.files[0]), "--json", "--no-progress"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["match"] is True and s["ticks_differing"] == 0
