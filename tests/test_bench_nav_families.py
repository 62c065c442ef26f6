"""`agv bench-nav --family`: the export reproduces the bench run, the collision split, the report,
the task order and sorting, and the command line."""

from __future__ import annotations

import dataclasses
import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest

from agv_runtime.devtools.bench import nav_report, nav_worlds
from agv_runtime.devtools.sim.fast import FastSettings, run_fast, run_scenario_core
from agv_runtime.devtools.sim.raycast import LidarModel
from agv_runtime.devtools.sim.scenario import load_scenario, load_scenario_map
from agv_runtime.devtools.sim.world import BoxObstacle, DynamicObstacle, World
from agv_runtime.devtools.worlds import generate_world
from agv_runtime.devtools.worlds.export import export_world
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import STOP, Pose2D, VelocityCommand


def cli(*argv):
    from agv_runtime.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as exc:  # argparse's own exits (--help, bad options)
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("family, seed", [("clutter", 4), ("people", 0)])
def test_exported_world_reproduces_the_bench_run_exactly(tmp_path, family, seed):
    # A map-less clutter world (100+ unknown boxes, radius 0.22 in set:) and a corridor with
    # people; the time limit cut to 12 s keeps the test short whatever the planner does.
    world = dataclasses.replace(generate_world(family, seed), time_limit=12.0)
    path = export_world(world, tmp_path)
    scn = load_scenario(path)
    grid = load_scenario_map(scn)  # the loader's overlap check passes on generated worlds
    assert np.array_equal(grid.occupancy, world.grid.occupancy) and grid.resolution == world.grid.resolution
    mem = world.scenario()
    for field in ("start", "goals", "time_limit", "boxes", "circles", "dynamic", "lidar", "overrides"):
        assert getattr(scn, field) == getattr(mem, field), field
    cfg = nav_worlds.world_config(world, None, ())
    assert cfg.robot.radius == world.robot_radius
    bench = run_scenario_core(mem, cfg, world.grid, "hybrid")
    rc, out, err = cli("sim", "--fast", "--json", "--scenario", str(path))
    assert rc in (0, 1) and err == ""
    ran = json.loads(out)
    expect = bench.summary.to_json()
    for k in ("tick_ms_p50", "tick_ms_p99"):
        ran.pop(k), expect.pop(k)
    assert ran == expect  # every other key bit for bit: reached, time, path, clearance, replans, ...
    row = nav_worlds.row(world, cfg, "hybrid", bench, 1.0)
    assert row["time_s"] == round(ran["time_s"], 2) and row["ok"] == (ran["reached"] and not ran["collision"])


def tiny_world(**kw) -> World:
    occ = np.zeros((80, 160), np.int8)
    return World(GridMap(occ, 0.05, 0.0, 0.0), **kw)


class Const:
    def __init__(self, cmd: VelocityCommand):
        self.cmd = cmd

    def __call__(self, scan, pose, t):
        return self.cmd


def test_collision_split_tells_driving_into_a_box_from_being_walked_into():
    settings = FastSettings(period=0.05, robot_radius=0.25, lidar=LidarModel(beams=61))
    box = BoxObstacle((4.0, 2.0), (0.4, 1.0))
    moving = run_fast(tiny_world(boxes=(box,)), Pose2D(2.0, 2.0, 0.0), [(7.0, 2.0)],
                      Const(VelocityCommand(0.4, 0.0)), settings, 20.0)
    info = moving.contact_info
    assert moving.summary.collision and info.moving and info.hit == "static"
    assert info.true_v == pytest.approx(0.4) and info.cmd_v == pytest.approx(0.4)
    assert info.x == pytest.approx(4.0 - 0.2 - 0.25, abs=0.011)  # the disk reaches the box's face
    assert moving.summary.extra["collision_moving"] is True
    assert moving.summary.extra["contact"]["true_wheels"][0] == pytest.approx(0.4 / 0.085)
    assert math.isnan(info.bearing) and not info.from_behind  # no moving obstacle in this world
    assert info.dynamic == -1
    # A person walking into a robot that stands still (and one that only turns in place).
    person = DynamicObstacle(0.3, ((5.0, 2.0), (1.0, 2.0)), 1.0)
    for cmd in (STOP, VelocityCommand(0.0, 0.5)):
        hit = run_fast(tiny_world(dynamic=(person,)), Pose2D(2.0, 2.0, 0.0), [(7.0, 3.5)], Const(cmd), settings, 10.0)
        info = hit.contact_info
        assert hit.summary.collision and not info.moving and info.hit == "dynamic"
        assert info.true_v == 0.0 and info.cmd_omega == cmd.omega
        assert info.t == pytest.approx(2.45, abs=0.02)  # 5 - 0.55 - 2 m at 1 m/s
        assert hit.summary.extra["collision_moving"] is False
        # Walked into from ahead (for the one turning in place, from wherever it faces then).
        if cmd is STOP:
            assert info.bearing == pytest.approx(0.0, abs=1e-6) and not info.from_behind
        assert info.dynamic == 0  # the world's first (only) moving obstacle
    clean = run_fast(tiny_world(), Pose2D(2.0, 2.0, 0.0), [(3.0, 2.0)], Const(VelocityCommand(0.4, 0.0)), settings, 10.0)
    assert not clean.summary.collision and clean.summary.extra["collision_moving"] is None


def test_runtime_core_run_reports_the_split_for_a_robot_walked_into_from_behind():
    # The robot faces an unknown box 0.1 m ahead (inside its stop zone), goal behind the box;
    # a person comes from behind at 1.2 m/s and reaches it within a second.
    from agv_runtime.config import load_config
    from agv_runtime.devtools.sim.fast import CoreSettings, run_core

    occ = np.zeros((100, 200), np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 100
    grid = GridMap(occ, 0.05, 0.0, 0.0)
    world = World(grid, boxes=(BoxObstacle((3.65, 2.5), (0.2, 1.2)),),
                  dynamic=(DynamicObstacle(0.3, ((1.4, 2.5), (3.0, 2.5)), 1.2),))
    cfg = load_config(None, ["control.period=0.05"])
    res = run_core(world, Pose2D(3.2, 2.5, 0.0), [(8.0, 2.5)], cfg, grid, CoreSettings(lidar=LidarModel()), 5.0)
    assert res.end == "collision" and res.contact_info is not None
    assert res.contact_info.hit == "dynamic" and not res.contact_info.moving
    assert res.summary.extra["collision_moving"] is False and res.summary.to_json()["collision_moving"] is False
    assert res.contact_info.t < 1.5
    # From the blind sector behind the LMS111's 270-degree field of view.
    assert abs(res.contact_info.bearing) == pytest.approx(math.pi, abs=0.2) and res.contact_info.from_behind
    assert res.summary.extra["contact"]["from_behind"] is True


def test_a_row_names_the_person_behind_a_contact():
    contact = {"t": 3.0, "true_v": 0.0, "cmd_v": 0.0, "hit": "dynamic", "moving": False, "bearing": 0.1,
               "from_behind": False, "dynamic": 1, "true_wheels": [0.0, 0.0]}
    params = {"people": ["crossing", "head_on"]}
    out = nav_worlds._contact(contact, params)
    assert out["person"] == "head_on" and out["dynamic"] == 1 and "true_wheels" not in out
    assert nav_worlds._contact({**contact, "hit": "static"}, params)["person"] is None
    assert nav_worlds._contact(contact, {})["person"] is None  # a family that names nobody
    assert nav_worlds._contact({**contact, "dynamic": 5}, params)["person"] is None


def fake_rows():
    rows = []
    for fam, seed, planner, ok, end, moving, ratio, static in [
        ("warehouse", 0, "hybrid", True, "reached", None, 1.2, True),
        ("warehouse", 1, "hybrid", False, "time_limit", None, None, True),
        ("warehouse", 0, "dwa", False, "collision", True, None, True),
        ("people", 0, "hybrid", False, "collision", False, None, False),
        ("people", 10000, "hybrid", True, "reached", None, 2.0, False),
        ("doors", 10001, "hybrid", True, "reached", None, 1.5, True),
        ("doors", 3, "hybrid", False, "failed", None, None, True),
    ]:
        rows.append({"family": fam, "seed": seed, "world": f"{fam}-{seed:05d}", "split": nav_worlds.split_of(seed),
                     "planner": planner, "ok": ok, "end": end, "failure_reason": "recovery budget spent" if end == "failed" else "",
                     "collision": end == "collision", "collision_moving": moving, "time_ratio": ratio,
                     "clear_m": -0.01 if end == "collision" else 0.2 + 0.01 * seed % 7, "replans": 1, "stops": 0,
                     "static": static})
    rows[3]["contact"] = {"hit": "dynamic", "moving": False, "bearing": 3.0, "from_behind": True}
    return rows


def test_report_aggregates_per_family_and_planner_and_splits_tune_from_held_out():
    rows = fake_rows()
    rep = nav_report.report(rows, ["hybrid", "dwa"])
    wh = rep["families"]["warehouse"]["hybrid"]
    assert (wh["worlds"], wh["success"], wh["success_pct"], wh["timeouts"]) == (2, 1, 50.0, 1)
    assert wh["failures"] == {"time_limit": 1} and wh["time_ratio_mean"] == 1.2
    assert rep["families"]["warehouse"]["dwa"]["collisions_moving"] == 1
    assert rep["families"]["people"]["hybrid"]["collisions_stationary"] == 1
    assert rep["families"]["people"]["hybrid"]["collisions_from_behind"] == 1
    assert rep["families"]["warehouse"]["dwa"]["collisions_from_behind"] == 0
    assert rep["families"]["doors"]["hybrid"]["failure_reasons"] == {"recovery budget spent": 1}
    overall = rep["overall"]["hybrid"]
    # Time ratios of the static families only (people's 2.0 is left out): 1.2 and 1.5.
    assert overall["time_ratio_mean"] == pytest.approx(1.35) and overall["worlds"] == 6
    assert overall["min_clearance_m"] is not None and overall["min_clearance_m"] > 0  # collisions left out
    assert set(rep["splits"]) == {"tune", "held_out"}
    assert rep["splits"]["held_out"]["overall"]["hybrid"]["worlds"] == 2
    assert rep["same_worlds"]["overall"]["hybrid"]["worlds"] == 1  # only warehouse-00000 ran both
    text = nav_report.format_report({"rows": rows, "summary": rep, "wall_s": 1.0, "jobs": 2, "cpu_s": 1.0})
    assert "held_out seeds (>= 10000):" in text and "tune seeds (< 10000):" in text
    assert "warehouse | hybrid" in text and "50.0 %" in text


def test_tasks_are_world_major_with_baselines_on_a_subset_and_rows_sort_by_family_seed_planner(monkeypatch):
    tasks = nav_worlds.tasks_for(["clutter", "doors"], 3, 10000, ["hybrid", "astar_pursuit", "dwa"], 1, None, (), None)
    assert [(t[0], t[1], t[2]) for t in tasks] == [
        ("clutter", 10000, ("hybrid", "astar_pursuit", "dwa")), ("doors", 10000, ("hybrid", "astar_pursuit", "dwa")),
        ("clutter", 10001, ("hybrid",)), ("doors", 10001, ("hybrid",)),
        ("clutter", 10002, ("hybrid",)), ("doors", 10002, ("hybrid",))]
    assert len(nav_worlds.tasks_for(["doors"], 3, 0, ["hybrid", "dwa"], None, None, (), None)[2][2]) == 2

    def fake(task):
        fam, seed, planners = task[:3]
        return [{"family": fam, "seed": seed, "planner": p, "world": f"{fam}-{seed}", "ok": True, "end": "reached",
                 "wall_s": 0.0} for p in reversed(planners)]

    monkeypatch.setattr(nav_worlds, "run_task", fake)
    rows = nav_worlds.run_all(list(reversed(tasks)), jobs=1)
    assert [(r["family"], r["seed"], r["planner"]) for r in rows][:4] == [
        ("clutter", 10000, "hybrid"), ("clutter", 10000, "astar_pursuit"), ("clutter", 10000, "dwa"),
        ("clutter", 10001, "hybrid")]


def test_cli_help_and_bad_arguments_are_one_line_exit_2():
    for flag in ("--help", "-h"):
        rc, out, err = cli("bench-nav", flag)
        assert rc == 0 and "--family" in out and "--export" in out and "--baseline-worlds" in out
    for argv, text in ((["--family", "nope"], "invalid choice: 'nope'"),
                       (["--family", "doors", "--count", "0"], "--count must be at least 1"),
                       (["--family", "doors", "--jobs", "0"], "--jobs must be at least 1"),
                       (["--family", "doors", "--seed", "-3"], "--seed must be >= 0"),
                       (["--count", "3"], "--count needs --family"),
                       (["--family", "doors", "--scenarios", "paper_kp_on"], "either --family or --scenarios"),
                       (["--family", "doors", "--count", "x"], "invalid int value: 'x'"),
                       (["--family", "doors", "--set", "robot.radius=-1"], "robot.radius"),
                       (["--family", "doors", "--bogus"], "unrecognized arguments: --bogus")):
        rc, out, err = cli("bench-nav", *argv)
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, (argv, err)
        assert text in err and "Traceback" not in err, (argv, err)


def test_a_one_world_family_run_through_the_command_line(tmp_path):
    # doors-00018 has the family's shortest time limit of the first seeds (79 s); the pursuit
    # baseline is the cheapest planner per tick.
    rc, out, err = cli("bench-nav", "--family", "doors", "--count", "1", "--seed", "18", "--planners", "astar_pursuit",
                       "--jobs", "1", "--json", "--export", str(tmp_path))
    assert rc == 0 and err == ""
    result = json.loads(out)
    assert result["mode"] == "families" and result["seeds"] == [18, 18] and len(result["rows"]) == 1
    r = result["rows"][0]
    assert r["world"] == "doors-00018" and r["split"] == "tune" and r["planner"] == "astar_pursuit"
    assert set(result["summary"]["families"]["doors"]["astar_pursuit"]) >= {
        "success_pct", "collisions_moving", "collisions_stationary", "timeouts", "failures", "time_ratio_mean",
        "time_ratio_p90", "min_clearance_m"}
    assert (tmp_path / "doors-00018.yaml").is_file() and (tmp_path / "maps" / "doors-00018.pgm").is_file()
    assert math.isfinite(r["optimal_s"]) and r["time_limit_s"] >= 60.0
