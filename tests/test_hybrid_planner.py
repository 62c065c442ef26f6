"""HybridPlanner in the paper profile: closed loop around an unknown box, determinism, statuses,
replanning. (The robust profile's layers are tested in test_robust_planner.py.)"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from _closed_loop import DEG, World, polyline_plan, run_loop

from agv_runtime.config import ConfigError, load_config
from agv_runtime.planning.hybrid import HybridPlanner, PlannerStatus, ReplanRequest
from agv_runtime.types import STOP, Pose2D, Scan

PAPER_SETS = {"kgt0.6_ksmo0.3_ksaf0.1": (0.6, 0.3, 0.1), "kgt0.5_ksmo0.2_ksaf0.3": (0.5, 0.2, 0.3)}


def make_cfg(k_gt=0.6, k_smo=0.3, k_saf=0.1, *extra):
    return load_config(None, ["planner.profile=paper", f"planner.local.k_gt={k_gt}", f"planner.local.k_smo={k_smo}",
                              f"planner.local.k_saf={k_saf}", *extra])


def box_world():
    """12 x 5 m hall; the planner's map has only the walls, the world also a 0.8 x 1.4 m box
    across the straight path y = 2.5 (x 5.5..6.3, y 1.6..3.0)."""
    known = World.box(12.0, 5.0)
    world = known.copy()
    world.add_rect(5.5, 6.3, 1.6, 3.0)
    return known, world


def drive_around_box(kset, max_steps=700):
    """A fresh closed-loop run (no caching: the determinism test compares two of them)."""
    known, world = box_world()
    cfg = make_cfg(*kset)
    hp = HybridPlanner(known.grid(), cfg)
    hp.install_plan(polyline_plan([(1.0, 2.5), (11.0, 2.5)]))
    return cfg, world, run_loop(hp, world, Pose2D(1.0, 2.5, 0.0), max_steps)


@functools.cache
def full_run(kset):
    """One full run per parameter set, shared by the tests that only read it."""
    return drive_around_box(kset)


@pytest.mark.parametrize("kset", PAPER_SETS.values(), ids=PAPER_SETS.keys())
def test_closed_loop_reaches_goal_around_unknown_box(kset):
    cfg, world, run = full_run(kset)
    last = run.diagnostics[-1]
    assert last.status is PlannerStatus.GOAL_REACHED
    end = run.poses[-1]
    assert math.hypot(end.x - 11.0, end.y - 2.5) < cfg.planner.local.goal_tolerance
    assert run.commands[-1] == (0.0, 0.0)
    # The disk never touched an obstacle (clearance of the centre to every cell > radius).
    assert run.min_clearance > cfg.robot.radius
    # It really went around the box: some pose beside it, off the straight line.
    beside = [p for p in run.poses if 5.4 <= p.x <= 6.4]
    assert beside and all(p.y > 3.0 + cfg.robot.radius or p.y < 1.6 - cfg.robot.radius for p in beside)
    # Limits held on every command; the window moved (adaptive) and stayed in its bounds.
    v = np.array([c[0] for c in run.commands])
    w = np.array([c[1] for c in run.commands])
    T = cfg.control.period
    assert v.max() <= cfg.robot.v_max + 1e-12 and np.abs(w).max() <= cfg.robot.omega_max + 1e-12
    assert np.all(np.abs(np.diff(v)) <= cfg.robot.acc_max * T + 1e-12)
    r = np.array([d.r_win for d in run.diagnostics if not math.isnan(d.r_win)])
    lc = cfg.planner.local
    assert r.min() >= lc.r_win_min and r.max() <= lc.r_win_max and np.ptp(r) > 0.5


def test_larger_k_saf_keeps_more_clearance():
    """The paper's Fig. 11: the track with the bigger k_saf stays farther from the obstacle."""
    _, _, a = full_run(PAPER_SETS["kgt0.6_ksmo0.3_ksaf0.1"])
    _, _, b = full_run(PAPER_SETS["kgt0.5_ksmo0.2_ksaf0.3"])
    assert b.min_clearance > a.min_clearance


def test_deterministic_bit_for_bit():
    runs = [drive_around_box((0.6, 0.3, 0.1), max_steps=250)[2] for _ in range(2)]
    assert runs[0].commands == runs[1].commands  # exact float equality
    assert [d.r_win for d in runs[0].diagnostics] == [d.r_win for d in runs[1].diagnostics]


def _open_scan(t=0.0, r=30.0):
    return Scan.from_ranges(t, -135 * DEG, 0.5 * DEG, np.full(541, r), range_max=20.0)


def test_idle_goal_reached_and_turn_in_place():
    known, _ = box_world()
    cfg = make_cfg()
    hp = HybridPlanner(known.grid(), cfg)
    res = hp.step(_open_scan(), Pose2D(2.0, 2.5, 0.0), 0.0)
    assert res.command == STOP and res.diagnostics.status is PlannerStatus.IDLE
    # Goal straight behind a 270 deg scanner: turn in place toward it (left is as good as right).
    plan_id = hp.install_plan(polyline_plan([(2.0, 2.5), (0.8, 2.5)]))
    res = hp.step(_open_scan(0.05), Pose2D(2.0, 2.5, 0.0), 0.05)
    d = res.diagnostics
    assert d.plan_id == plan_id and d.status is PlannerStatus.TURN_TO_SUBGOAL and d.mode == "turn_to_subgoal"
    assert res.command.v == 0.0 and abs(res.command.omega) > 0
    assert abs(d.theta_gr) == pytest.approx(math.pi)
    # Goal reached: STOP, and it stays so.
    hp.install_plan(polyline_plan([(2.0, 2.5), (2.1, 2.5)]))
    for k in range(3):
        res = hp.step(_open_scan(0.1 + k * 0.05), Pose2D(2.0, 2.5, 0.0), 0.1 + k * 0.05)
        assert res.command == STOP and res.diagnostics.status is PlannerStatus.GOAL_REACHED


def test_diagnostics_report_every_quantity():
    known, _ = box_world()
    hp = HybridPlanner(known.grid(), make_cfg())
    hp.install_plan(polyline_plan([(2.0, 2.5), (6.0, 2.5), (6.0, 4.0)]))
    ranges = np.full(541, 30.0)
    ranges[260:281] = 1.5  # an obstacle dead ahead
    scan = Scan.from_ranges(0.0, -135 * DEG, 0.5 * DEG, ranges, range_max=20.0)
    d = hp.step(scan, Pose2D(2.0, 2.5, 0.0), 0.0).diagnostics
    assert d.status is PlannerStatus.TRACKING and d.mode == "regions"
    assert d.r_win == 3.0 and d.subgoal_index == 1 and d.subgoal_xy == (6.0, 2.5)
    assert d.regions.shape == (2, 2) and d.region in (0, 1)
    for name in ("psi", "dr", "r_win_next", "phi_gt", "phi_saf", "phi_smo", "phi_star", "dw_rob"):
        assert math.isfinite(getattr(d, name)), name
    assert d.phi_star == pytest.approx(0.6 * d.phi_gt + 0.1 * d.phi_saf + 0.3 * d.phi_smo)
    assert d.r_win_next == pytest.approx(3.0 + d.dr)
    assert d.to_dict()["regions"] == d.regions.tolist()


def test_config_validation():
    with pytest.raises(ConfigError) as info:
        load_config(None, ["planner.local.k_gt=0.7"])
    assert "planner.local.k_gt" in str(info.value) and "k_gt + k_saf + k_smo = 1" in str(info.value)
    with pytest.raises(ConfigError, match="planner.local.k_saf"):
        load_config(None, ["planner.local.k_saf=-0.1"])
    with pytest.raises(ConfigError, match="planner.local.psi_2"):
        load_config(None, ["planner.local.psi_2=0.4"])
    with pytest.raises(ConfigError, match="planner.local.dr_min"):
        load_config(None, ["planner.local.dr_min=0.1"])
    with pytest.raises(ConfigError, match="planner.local.r_win_init"):
        load_config(None, ["planner.local.r_win_init=9"])
    with pytest.raises(ConfigError, match="planner.local.replan.stall_time"):
        load_config(None, ["planner.local.replan.stall_time=0"])
    cfg = load_config(None, ["planner.local.r_win_min=0.2", "planner.local.r_win_init=1"])
    with pytest.raises(ConfigError, match="planner.local.r_win_min"):
        HybridPlanner(World.box(4.0, 4.0).grid(), cfg)
    # The near-field check must reach beyond the stop zone plus the planner's margin
    # (0.25 + 0.05 + 0.1 = 0.4 m disk, 0.15 + 0.1 = 0.25 m stand-off); a wider zone needs more.
    HybridPlanner(World.box(4.0, 4.0).grid(), load_config(None, ["planner.local.near_field_range=0.7"]))
    for bad, need in ((["planner.local.near_field_range=0.6"], "0.65"), (["safety.stop_distance=0.6"], "1.1")):
        with pytest.raises(ConfigError, match=rf"planner.local.near_field_range: .*stand-off \({need} m"):
            HybridPlanner(World.box(4.0, 4.0).grid(), load_config(None, bad))
    HybridPlanner(World.box(4.0, 4.0).grid(), load_config(None, ["planner.local.near_field_range=0.6",
                                                                  "planner.local.near_field=false"]))
    d = load_config(None).planner.local  # the paper's simulation values
    assert (d.k_gt, d.k_smo, d.k_saf, d.k_v, d.k_omega) == (0.6, 0.3, 0.1, 1.0, 1.0)


def two_lane_world():
    """12 x 5 m hall split by a wall y = 2.5 for x 3..9: two lanes joined at both ends. The
    world (not the map) has a wall closing the lower lane at x = 6."""
    known = World.box(12.0, 5.0)
    known.add_rect(3.0, 9.0, 2.45, 2.55)
    world = known.copy()
    world.add_rect(5.9, 6.1, 0.0, 2.5)
    return known, world


def test_blocked_aisle_asks_for_a_replan_with_recent_obstacles():
    known, world = two_lane_world()
    cfg = make_cfg()
    hp = HybridPlanner(known.grid(), cfg)
    hp.install_plan(polyline_plan([(1.0, 1.25), (11.0, 1.25)]))
    requests = []

    def record(k, r):
        if r.diagnostics.replan_request is not None:
            requests.append((k, r.diagnostics.replan_request))
            return True
        return False

    run = run_loop(hp, world, Pose2D(1.0, 1.25, 0.0), 600, on_step=record)
    assert run.min_clearance > cfg.robot.radius
    assert requests, "no replan was requested in front of the closed lane"
    k, req = requests[0]
    assert isinstance(req, ReplanRequest) and req.reason in ("stall", "blocked")
    assert req.goal_xy == (11.0, 1.25)
    d = run.diagnostics[k]
    assert d.replan_request is req and d.replan_pending and d.status is PlannerStatus.REPLANNING
    pose = run.poses[k]
    assert req.start_xy == (pose.x, pose.y)
    obs = req.obstacles_xy
    # The closing wall (x 5.9..6.1) is in the request; nothing the map already knows is.
    on_wall = (obs[:, 0] > 5.85) & (obs[:, 0] < 6.15) & (obs[:, 1] < 2.45)
    assert on_wall.sum() >= 20
    i, j = known.grid().world_to_cell(obs[:, 0], obs[:, 1])
    assert not known.occ[j, i].any()
    assert np.all(np.hypot(obs[:, 0] - pose.x, obs[:, 1] - pose.y) > cfg.robot.radius + 0.15)
    # Installing the new plan ends "replanning"; a replan keeps the window it had.
    scan = world.scan(pose, k * hp.period, (-135.0 + np.arange(271)) * DEG)
    new_id = hp.install_plan(polyline_plan([req.start_xy, (2.0, 1.25), (2.0, 3.75), (10.0, 3.75)]))
    d2 = hp.step(scan, pose, (k + 1) * hp.period).diagnostics
    assert d2.plan_id == new_id and d2.status != "replanning" and not d2.replan_pending
    assert d2.r_win == d.r_win_next and d2.subgoal_index >= 1


def test_obstacle_memory_expires_and_replan_can_be_disabled():
    known = World.box(10.0, 10.0)
    cfg = make_cfg(0.6, 0.3, 0.1, "planner.local.replan.obstacle_memory=2.0",
                   "planner.local.replan.sample_period=0.5")
    hp = HybridPlanner(known.grid(), cfg)
    hp.install_plan(polyline_plan([(5.0, 5.0), (9.0, 5.0)]))
    ranges = np.full(541, 30.0)
    ranges[260:281] = 2.0  # a post 2 m ahead
    post = Scan.from_ranges(0.0, -135 * DEG, 0.5 * DEG, ranges, range_max=20.0)
    pose = Pose2D(5.0, 5.0, 0.0)
    hp.step(post, pose, 0.0)
    pts = hp.remembered_obstacles(pose)
    assert pts.shape[0] > 0 and np.all(np.abs(pts[:, 0] - 7.0) < 0.1)
    # Free scans afterwards: the post is still remembered at t = 1.9, forgotten after 2 s.
    for k in range(1, 60):
        hp.step(_open_scan(k * 0.05), pose, k * 0.05)
        if k * 0.05 <= 1.9:
            assert hp.remembered_obstacles(pose).shape[0] > 0
    assert hp.remembered_obstacles(pose).shape[0] == 0
    # Disabled: a stalled robot (pose never changes) gets no request.
    off = HybridPlanner(known.grid(), make_cfg(0.6, 0.3, 0.1, "planner.local.replan.enabled=false"))
    on = HybridPlanner(known.grid(), make_cfg(0.6, 0.3, 0.1, "planner.local.replan.stall_time=1.0"))
    for p in (off, on):
        p.install_plan(polyline_plan([(5.0, 5.0), (9.0, 5.0)]))
    got = {"off": 0, "on": 0}
    for k in range(60):
        t = k * 0.05
        if off.step(post, pose, t).diagnostics.replan_request is not None:
            got["off"] += 1
        d = on.step(post, pose, t).diagnostics
        if d.replan_request is not None:
            got["on"] += 1
            assert d.replan_reason == "stall" and t >= 1.0
    assert got == {"off": 0, "on": 1}


def test_set_goal_runs_safe_astar_and_the_loop_reaches_the_goal():
    known, world = box_world()
    cfg = make_cfg()
    hp = HybridPlanner(known.grid(), cfg)
    plan = hp.set_goal(Pose2D(1.0, 2.5, 0.0), (11.0, 2.5))
    assert plan.key_point_indices[0] == 0 and plan.key_point_indices[-1] == plan.path_xy.shape[0] - 1
    run = run_loop(hp, world, Pose2D(1.0, 2.5, 0.0), 700)
    assert run.diagnostics[-1].status is PlannerStatus.GOAL_REACHED
    assert run.min_clearance > cfg.robot.radius


def test_replan_request_runs_on_the_global_planner_around_remembered_obstacles():
    known, world = two_lane_world()
    cfg = make_cfg()
    hp = HybridPlanner(known.grid(), cfg)
    hp.set_goal(Pose2D(1.0, 1.25, 0.0), (11.0, 1.25))
    got = []
    run_loop(hp, world, Pose2D(1.0, 1.25, 0.0), 600,
             on_step=lambda k, r: got.append(r.diagnostics.replan_request) or got[-1] is not None)
    req = got[-1]
    assert req is not None
    new = hp.replan(req)  # what the shell runs in a worker thread
    p = new.path_xy
    assert np.allclose(p[0], req.start_xy, atol=known.res)
    # The new path avoids the closed lane: it never crosses x = 6 below the dividing wall.
    crossing = (np.abs(p[:, 0] - 6.0) < 0.3) & (p[:, 1] < 2.45)
    assert not crossing.any() and p[:, 1].max() > 2.55
