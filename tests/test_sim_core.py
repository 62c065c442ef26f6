"""Fast mode on RuntimeCore: the scenario suite, determinism, LiDAR rate, odometry noise and
the localizer, the baselines under the same safety supervisor, bench-nav and `agv sim`."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.devtools.sim.fast import core_settings_for, run_core, run_scenario_core
from agv_runtime.devtools.sim.scenario import (
    ScenarioError,
    load_scenario,
    load_scenario_map,
    parse_scenario,
    scenario_config,
)

REPO = Path(__file__).resolve().parents[1]
SCN = REPO / "config" / "scenarios"
SIM_CFG = REPO / "config" / "sim.yaml"

PAPER = ["paper_unknown_static", "paper_unknown_static_weights2", "paper_two_dynamic", "paper_kp_front",
         "paper_kp_behind", "paper_kp_on", "paper_door_obstacle", "paper_round_trip",
         "rwin_1p8", "rwin_7", "rwin_adaptive"]
HARDER = ["narrow_aisles", "several_dynamic", "blocked_aisle_replan"]


def setup(name, *overrides):
    scn = load_scenario(SCN / f"{name}.yaml")
    cfg = scenario_config(scn, SIM_CFG, list(overrides))
    return scn, cfg, load_scenario_map(scn)


@pytest.mark.parametrize("profile", ["robust", "paper"])
@pytest.mark.parametrize("name", PAPER + HARDER)
def test_suite_scenario_passes_with_the_hybrid_planner(name, profile):
    scn, cfg, grid = setup(name, f"planner.profile={profile}")
    res = run_scenario_core(scn, cfg, grid)
    s = res.summary
    assert s.reached and not s.collision, (s.to_json(), s.extra, res.events[-3:])
    assert res.end == "reached" and len(res.goal_times) == len(scn.goals)
    assert s.min_clearance_m > 0.0 and s.time_s <= scn.time_limit
    # Where it stopped is where the goal is, on the true pose.
    gx, gy = scn.goals[-1]
    assert math.hypot(res.poses[-1, 0] - gx, res.poses[-1, 1] - gy) < cfg.planner.local.goal_tolerance + 0.1
    assert s.replans == sum(1 for reason, _ in res.plans if reason != "goal")
    if not scn.dynamic:
        # A static scene: the planner keeps its margin outside the safety stop zone on its own,
        # so the protective stop never fires and the disk stays clear of the zone's width.
        assert s.stop_events == 0, (s.stop_events, s.extra["stop_reason_ticks"])
        if profile == "paper":
            assert s.min_clearance_m > cfg.safety.lateral_margin + 0.5 * cfg.planner.local.safety_margin
        else:
            # The robust profile's margin shrinks with speed (planner.motion.margin_*).
            assert s.min_clearance_m > cfg.planner.motion.margin_min


def test_blocked_aisle_needs_the_line_of_sight_switching_fix():
    # Without it the robot heads back into the blocked aisle after each replan (see
    # agv_runtime.planning.switching); the fixed planner gets out and through within 120 s.
    scn, cfg, grid = setup("blocked_aisle_replan", "planner.profile=paper", "planner.local.switch_line_of_sight=false")
    res = run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg), 120.0)
    assert not res.summary.reached and res.summary.replans >= 2
    scn, cfg, grid = setup("blocked_aisle_replan", "planner.profile=paper")
    res = run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg), 120.0)
    assert res.summary.reached and res.summary.replans >= 1


def test_fast_run_is_deterministic_and_logs_truth_beside_the_estimate():
    # The blocked aisle forces a stall replan at about 33.5 s: the synchronous plan delivery is
    # part of what must repeat.
    runs = []
    for _ in range(2):
        scn, cfg, grid = setup("blocked_aisle_replan", "localization.method=scan_match", "sim.odometry.noise_std=0.01",
                               "sim.odometry.slip_rate=0.2")
        runs.append(run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg), 36.0))
    a, b = runs
    assert a.summary.replans >= 1
    assert np.array_equal(a.commands, b.commands) and np.array_equal(a.wheels, b.wheels)
    assert np.array_equal(a.track, b.track) and np.array_equal(a.estimates, b.estimates)
    ja, jb = a.summary.to_json(), b.summary.to_json()
    for k in ("tick_ms_p50", "tick_ms_p99"):
        ja.pop(k), jb.pop(k)
    assert ja == jb
    # With odometry noise the estimate differs from the truth, and the error is what is reported.
    err = np.hypot(*(a.estimates[:, :2] - a.poses[:, :2]).T)
    assert 0.0 < a.summary.extra["pose_max_m"] == pytest.approx(err.max())
    assert a.summary.extra["pose_rms_m"] == pytest.approx(math.sqrt(np.mean(err ** 2)))
    # A different seed changes the noise, and so the commands.
    scn, cfg, grid = setup("blocked_aisle_replan", "localization.method=scan_match", "sim.odometry.noise_std=0.01",
                           "sim.odometry.slip_rate=0.2", "sim.seed=7")
    c = run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg), 10.0)
    assert not np.array_equal(a.commands[:len(c.commands)], c.commands[:len(a.commands)])


@pytest.mark.parametrize("freq", [25.0, 50.0])
def test_each_tick_uses_the_newest_scan_at_the_lidar_rate(freq):
    scn, cfg, grid = setup("paper_kp_on", f"lidar.frequency={freq}")
    scn = parse_scenario({"map": str(scn.map_path), "start": [3.5, 3.5, 0.0], "goal": [18.5, 3.5],
                          "time_limit": 6.0, "lidar": {"frequency": freq}}, SCN / "x.yaml")
    res = run_scenario_core(scn, cfg, grid)
    T = cfg.control.period
    expect = np.floor(res.times * freq + 1e-9) / freq
    assert np.allclose(res.scan_stamps, expect, atol=1e-12)
    assert np.all(res.scan_stamps <= res.times + 1e-12)
    assert np.all(res.times - res.scan_stamps < 1.0 / freq + 1e-9)
    assert cfg.lidar.frequency == freq and T == 0.05
    assert all(h in ("ok", "recovering") for h in res.health)  # never a stale-scan stop


def test_noisy_odometry_fails_alone_and_passes_with_the_localizer():
    # (odom_drift_round_trip shows the same in agv bench-nav; one scenario keeps the suite short.)
    name = "odom_slip_aisles"
    scn, cfg, grid = setup(name)
    assert cfg.localization.method == "scan_match" and cfg.sim.odometry.slip_rate > 0
    good = run_scenario_core(scn, cfg, grid)
    assert good.summary.reached and not good.summary.collision
    assert good.summary.extra["pose_rms_m"] < 0.1 and good.summary.extra["pose_max_m"] < 0.3
    scn, cfg, grid = setup(name, "localization.method=odometry")
    bad = run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg),
                   good.summary.time_s + 10.0)
    assert not bad.summary.reached
    # Drift, not the planner, is why: the estimate is off by more than an arrival may be (the
    # robust profile stops once the drifted estimate runs into the map; the paper's drifts on).
    assert bad.summary.extra["pose_max_m"] > cfg.planner.local.goal_tolerance + 0.1


def test_baselines_run_under_the_same_safety_supervisor():
    scn, cfg, grid = setup("paper_door_obstacle")
    for planner in ("astar_pursuit", "dwa"):
        res = run_scenario_core(scn, cfg, grid, planner)
        assert res.summary.reached and not res.summary.collision, planner
        assert res.summary.extra["planner"] == planner
        # Pure pursuit never replans; the DWA baseline is move_base: it re-plans on its layer.
        assert res.summary.replans == 0 if planner == "astar_pursuit" else res.summary.replans >= 1
    # Pure pursuit is blind to the unknown box on its path: the supervisor stops it in front.
    scn, cfg, grid = setup("paper_unknown_static")
    res = run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg, "astar_pursuit"), 20.0)
    s = res.summary
    assert not s.reached and not s.collision and s.stop_events >= 1
    assert s.extra["stop_reason_ticks"].get("obstacle", 0) > 100
    assert 0.0 < s.min_clearance_m < 0.25
    assert np.all(res.commands[res.health.index("stopped"):, 0] == 0.0)


def test_bench_nav_smoke():
    from agv_runtime.devtools.bench.nav import COLUMNS, bench, format_table, suite

    assert {"paper_kp_on", "odom_slip_aisles", "blocked_aisle_replan"} <= set(suite()) and "demo" not in suite()
    result = bench(["paper_door_obstacle"], ["hybrid", "astar_pursuit", "dwa"])
    assert [r["planner"] for r in result["rows"]] == ["hybrid", "astar_pursuit", "dwa"]
    assert all(set(COLUMNS) <= set(r) for r in result["rows"])
    assert result["success"]["hybrid"] == "1/1"
    table = format_table(result)
    assert "pose_rms_m" in table and table.count("paper_door_obstacle") == 3
    # The door scene is static: its stops and clearance make the per-planner static summary.
    assert all(r["static"] for r in result["rows"])
    for r in result["rows"]:
        assert result["static"][r["planner"]] == {"scenarios": 1, "stop_events": r["stops"],
                                                  "min_clearance_m": r["clear_m"]}
    assert result["static"]["hybrid"]["stop_events"] == 0 and "static scenarios: hybrid 0 stops" in table
    json.dumps(result)


def run_cli(*argv):
    from agv_runtime.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(list(argv))
    return rc, out.getvalue(), err.getvalue()


def test_cli_sim_fast_json_contract(tmp_path):
    # No --scenario: the built-in demo (warehouse, pallet in the aisle, a person crossing).
    rc, out, err = run_cli("sim", "--fast", "--json", "--plot", str(tmp_path / "r.png"))
    assert rc == 0 and err == ""  # --json: nothing but the object
    summary = json.loads(out)
    assert list(summary) == ["reached", "collision", "time_s", "path_length_m", "min_clearance_m", "ticks",
                             "tick_ms_p50", "tick_ms_p99", "replans", "stop_events", "collision_moving"]
    assert summary["reached"] is True and summary["collision"] is False and summary["ticks"] > 0
    # The pallet is passed with the planner's own margin: no protective stop on the way.
    assert summary["stop_events"] == 0 and summary["min_clearance_m"] > 0.1
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    # Not reached -> non-zero; the blind baseline waits in front of the new obstacle.
    rc, out, _ = run_cli("sim", "--fast", "--json", "--scenario", str(SCN / "paper_kp_on.yaml"),
                         "--planner", "astar_pursuit")
    assert rc == 1 and json.loads(out)["reached"] is False
    # Bad input: one line, exit 2.
    rc, _, err = run_cli("sim", "--fast", "--scenario", "no_such_scenario")
    assert rc == 2 and "scenario not found" in err and len(err.strip().splitlines()) == 1
    rc, _, err = run_cli("sim", "--fast", "--scenario", "paper_kp_on", "--set", "robot.radius=-1")
    assert rc == 2 and "robot.radius" in err


def test_scenario_odometry_key_maps_to_sim_config(tmp_path):
    raw = {"map": str(SCN / "maps" / "hall.yaml"), "start": [2, 8, 0], "goal": [5, 8], "time_limit": 10,
           "odometry": {"track_bias": 0.02, "slip_rate": 0.5}, "set": {"sim.odometry.slip_rate": 0.1}}
    scn = parse_scenario(raw, tmp_path / "s.yaml")
    cfg = scenario_config(scn)
    assert cfg.sim.odometry.track_bias == 0.02 and cfg.sim.odometry.slip_rate == 0.1  # set: wins
    with pytest.raises(ScenarioError, match=r"odometry\.wheel_slip: unknown key"):
        parse_scenario({**raw, "odometry": {"wheel_slip": 1}}, tmp_path / "s.yaml")
    with pytest.raises(ScenarioError, match=r"odometry\.noise_std: expected a number >= 0"):
        parse_scenario({**raw, "odometry": {"noise_std": -1}}, tmp_path / "s.yaml")
