"""Scenario files: the shipped suite parses; every kind of mistake names file and key."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import yaml

from agv_runtime.devtools.sim.scenario import ScenarioError, SimSummary, load_scenario, scenario_config
from agv_runtime.planning.map_io import load_map as read_map

REPO = Path(__file__).resolve().parents[1]
SUITE = sorted((REPO / "config" / "scenarios").glob("*.yaml"))


def write(tmp_path: Path, doc: dict, name: str = "s.yaml") -> Path:
    (tmp_path / "maps").mkdir(exist_ok=True)
    (tmp_path / "maps" / "m.yaml").write_text("image: m.pgm\n")
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


BASE = {"map": "maps/m.yaml", "start": [1.0, 2.0, 0.5], "goal": [5.0, 6.0], "time_limit": 60}


def test_the_suite_covers_the_paper_and_the_harder_cases():
    names = {p.stem for p in SUITE}
    for must in ("paper_unknown_static", "paper_two_dynamic", "paper_kp_front", "paper_kp_behind",
                 "paper_kp_on", "paper_door_obstacle", "paper_round_trip", "narrow_aisles",
                 "several_dynamic", "blocked_aisle_replan", "rwin_1p8", "rwin_7", "rwin_adaptive"):
        assert must in names


@pytest.mark.parametrize("path", SUITE, ids=lambda p: p.stem)
def test_suite_file_parses_and_start_and_goals_are_free(path):
    from agv_runtime.devtools.sim.collision import ClearanceField

    scn = load_scenario(path)
    assert scn.map_path.is_file() and scn.description
    grid = read_map(scn.map_path)
    field = ClearanceField(scn.world(grid), 0.25)
    import numpy as np

    pts = np.array([(scn.start.x, scn.start.y), *scn.goals])
    assert (field.clearance(pts, 0.0) > 0.3).all()


def test_full_example_is_read_exactly(tmp_path):
    doc = dict(BASE, goal=None)
    del doc["goal"]
    doc.update({
        "goals": [[5, 6], [1, 2]],
        "unknown_obstacles": [{"type": "box", "center": [3, 3], "size": [1, 0.5], "yaw": 0.3},
                              {"type": "circle", "center": [4, 1], "radius": 0.2}],
        "dynamic_obstacles": [{"type": "circle", "radius": 0.3, "waypoints": [[0, 0], [2, 0]],
                               "speed": 0.5, "loop": True, "start_time": 1.5}],
        "lidar": {"frequency": 25, "resolution": 0.25, "noise_std": 0.02},
        "set": {"robot.radius": 0.3, "planner.local.goal_tolerance": 0.25},
    })
    scn = load_scenario(write(tmp_path, doc))
    assert scn.map_path == (tmp_path / "maps" / "m.yaml").resolve()
    assert (scn.start.x, scn.start.y, scn.start.theta) == (1.0, 2.0, 0.5)
    assert scn.goals == ((5.0, 6.0), (1.0, 2.0))
    assert scn.boxes[0].size == (1.0, 0.5) and scn.boxes[0].yaw == 0.3
    assert scn.circles[0].radius == 0.2
    d = scn.dynamic[0]
    assert d.loop and d.start_time == 1.5 and d.speed == 0.5 and d.waypoints == ((0, 0), (2, 0))
    model = scn.lidar.model()
    assert model.beams == 1081 and model.frequency == 25 and model.noise_std == 0.02
    assert scn.set_arguments() == ["robot.radius=0.3", "planner.local.goal_tolerance=0.25"]
    cfg = scenario_config(scn)
    assert cfg.robot.radius == 0.3 and cfg.planner.local.goal_tolerance == 0.25


@pytest.mark.parametrize("change, key, words", [
    ({"map": "maps/missing.yaml"}, "map", "not found"),
    ({"start": [1, 2]}, "start", "3 numbers"),
    ({"start": [1, "a", 0]}, "start[1]", "finite number"),
    ({"goals": [[1, 2]]}, "goal", "exactly one"),
    ({"time_limit": 0}, "time_limit", "> 0"),
    ({"bogus": 1}, "bogus", "unknown key"),
    ({"unknown_obstacles": [{"type": "cone", "center": [1, 1]}]}, "unknown_obstacles[0].type", "one of"),
    ({"unknown_obstacles": [{"type": "box", "center": [1, 1]}]}, "unknown_obstacles[0].size", "missing"),
    ({"unknown_obstacles": [{"type": "circle", "center": [1, 1], "radius": -1}]},
     "unknown_obstacles[0].radius", "> 0"),
    ({"unknown_obstacles": [{"type": "box", "center": [1, 1], "size": [1, 1], "yew": 1}]},
     "unknown_obstacles[0].yew", "unknown key"),
    ({"dynamic_obstacles": [{"radius": 0.3, "waypoints": [[0, 0], [1]], "speed": 1}]},
     "dynamic_obstacles[0].waypoints[1]", "2 numbers"),
    ({"dynamic_obstacles": [{"radius": 0.3, "waypoints": [[0, 0]], "speed": 1, "loop": "yes"}]},
     "dynamic_obstacles[0].loop", "true or false"),
    ({"dynamic_obstacles": [{"radius": 0.3, "waypoints": [[0, 0]], "speed": -1}]},
     "dynamic_obstacles[0].speed", ">= 0"),
    ({"lidar": {"resolution": 1.0}}, "lidar.resolution", "0.25"),
    ({"lidar": {"frequency": 10}}, "lidar.frequency", "one of"),
    ({"set": ["robot.radius=1"]}, "set", "mapping"),
])
def test_errors_name_file_and_key(tmp_path, change, key, words):
    doc = dict(BASE)
    doc.update(change)
    p = write(tmp_path, doc)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: {key}: "), msg
    assert words in msg
    assert "\n" not in msg


def test_missing_required_key_and_bad_yaml(tmp_path):
    doc = dict(BASE)
    del doc["time_limit"]
    with pytest.raises(ScenarioError, match=r"time_limit: required key is missing"):
        load_scenario(write(tmp_path, doc))
    bad = tmp_path / "bad.yaml"
    bad.write_text("map: [1, 2\n")
    with pytest.raises(ScenarioError, match=r"bad.yaml: invalid YAML at line \d+, column \d+"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_bad_config_override_is_reported_on_the_set_key(tmp_path):
    doc = dict(BASE, set={"robot.radius": -1.0})
    p = write(tmp_path, doc)
    with pytest.raises(ScenarioError) as exc:
        scenario_config(load_scenario(p))
    assert str(exc.value).startswith(f"{p}: set.robot.radius: ")


def test_summary_json_has_the_issue_fields_in_order():
    s = SimSummary(True, False, 12.5, 20.1, math.inf, 250, 0.1, 0.3, 1, 0)
    d = s.to_json()
    # The issue-7 keys in their order, then the keys added since (never renamed).
    assert list(d) == ["reached", "collision", "time_s", "path_length_m", "min_clearance_m", "ticks",
                       "tick_ms_p50", "tick_ms_p99", "replans", "stop_events", "collision_moving"]
    assert d["min_clearance_m"] is None and d["collision_moving"] is None
    assert SimSummary(False, True, 3.0, 1.0, -0.01, 60, 0.1, 0.3, 0, 1,
                      extra={"collision_moving": True}).to_json()["collision_moving"] is True
    json.dumps(d, allow_nan=False)


@pytest.mark.parametrize("path", SUITE, ids=lambda p: p.stem)
def test_suite_is_plannable_with_the_safe_astar(path):
    from agv_runtime.config import load_config
    from agv_runtime.planning.global_planner import GlobalPlanner

    scn = load_scenario(path)
    cfg = load_config(REPO / "config" / "sim.yaml")
    planner = GlobalPlanner(read_map(scn.map_path), cfg.robot.radius, cfg.planner.global_)
    start = (scn.start.x, scn.start.y)
    for goal in scn.goals:
        plan = planner.plan(start, goal)
        assert plan.length_m > 5.0
        start = goal


def test_key_point_scenarios_put_their_obstacle_where_they_say():
    import numpy as np

    from agv_runtime.config import load_config
    from agv_runtime.devtools.sim.collision import ClearanceField
    from agv_runtime.planning.global_planner import GlobalPlanner

    cfg = load_config(REPO / "config" / "sim.yaml")
    where = {}
    for kind in ("front", "on", "behind"):
        scn = load_scenario(REPO / "config" / "scenarios" / f"paper_kp_{kind}.yaml")
        grid = read_map(scn.map_path)
        plan = GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_).plan((scn.start.x, scn.start.y), scn.goals[0])
        assert len(plan.key_points_xy) == 3  # S, the corner, G
        kp = plan.key_points_xy[1]
        c = np.array(scn.circles[0].center)
        # The obstacle blocks the planned path (the robot disk following it would touch it) ...
        clear = ClearanceField(scn.world(grid), cfg.robot.radius).clearance(plan.path_xy, 0.0)
        assert clear.min() < 0.0
        # ... before, at, or after the key point along the path.
        hit = int(np.argmin(np.hypot(*(plan.path_xy - c).T)))
        kp_index = int(plan.key_point_indices[1])
        where[kind] = hit - kp_index
        if kind == "on":
            assert np.hypot(*(kp - c)) < 0.1
    assert where["front"] < -20 and abs(where["on"]) <= 3 and where["behind"] > 20


def test_astar_pursuit_plugs_into_the_global_planner():
    from agv_runtime.devtools.sim.baselines import AStarPursuit
    from agv_runtime.devtools.sim.fast import run_scenario_fast, settings_for
    from agv_runtime.planning.global_planner import GlobalPlanner

    scn = load_scenario(REPO / "config" / "scenarios" / "paper_round_trip.yaml")
    cfg = scenario_config(scn, REPO / "config" / "sim.yaml")
    grid = read_map(scn.map_path)
    planner = GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_)
    free = dataclasses.replace(scn, boxes=(), circles=())  # the same trip without unknown obstacles
    res = run_scenario_fast(free, grid, AStarPursuit(planner.plan), settings_for(free, cfg))
    assert res.summary.reached and not res.summary.collision and len(res.goal_times) == 2
    blind = run_scenario_fast(scn, grid, AStarPursuit(planner.plan), settings_for(scn, cfg))
    assert blind.summary.collision  # the raw A* path runs through the unknown box


# ------------------------------------------------------------------ obstacles against the map

HALL = REPO / "config" / "scenarios" / "maps" / "hall.yaml"  # pillars 0.4 m at (6, 11), (12, 3.5), ...


def hall_scenario(tmp_path, **extra):
    from agv_runtime.devtools.sim.scenario import load_scenario_map

    doc = {"map": str(HALL), "start": [2.0, 8.0, 0.0], "goal": [22.0, 8.0], "time_limit": 60, **extra}
    p = tmp_path / "o.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p, (lambda: load_scenario_map(load_scenario(p)))


@pytest.mark.parametrize("extra, key, where", [
    ({"unknown_obstacles": [{"type": "box", "center": [6.0, 11.4], "size": [1.0, 0.6]}]},  # 0.1 m into it
     "unknown_obstacles[0]", "overlaps a map obstacle at ("),
    ({"unknown_obstacles": [{"type": "circle", "center": [3, 3], "radius": 0.2},
                            {"type": "circle", "center": [12.0, 3.0], "radius": 0.4}]},
     "unknown_obstacles[1]", "(12.00, 3.00)"),
    ({"dynamic_obstacles": [{"radius": 0.3, "waypoints": [[6.0, 2.0], [6.0, 14.0]], "speed": 0.5, "loop": True}]},
     "dynamic_obstacles[0].waypoints", "(6.00, 10.51)"),
])
def test_obstacles_and_routes_through_the_map_are_one_error_naming_the_key(tmp_path, extra, key, where):
    p, load = hall_scenario(tmp_path, **extra)
    with pytest.raises(ScenarioError) as exc:
        load()
    msg = str(exc.value)
    assert msg.startswith(f"{p}: {key}: ") and where in msg and "allow_overlap" in msg and "\n" not in msg


def test_touching_is_fine_and_allow_overlap_opts_out_per_obstacle_or_for_the_scenario(tmp_path):
    # A box flush with the pillar's face (x = 6.2) and a route that stops short of it load.
    flush = {"type": "box", "center": [6.7, 11.0], "size": [1.0, 0.4]}
    short = {"radius": 0.3, "waypoints": [[6.0, 2.0], [6.0, 10.49]], "speed": 0.5, "loop": True}
    hall_scenario(tmp_path, unknown_obstacles=[flush], dynamic_obstacles=[short])[1]()
    inside = {"type": "box", "center": [6.0, 11.0], "size": [0.3, 0.3]}
    through = {"radius": 0.3, "waypoints": [[6.0, 2.0], [6.0, 14.0]], "speed": 0.5}
    hall_scenario(tmp_path, unknown_obstacles=[{**inside, "allow_overlap": True}],
                  dynamic_obstacles=[{**through, "allow_overlap": True}])[1]()
    hall_scenario(tmp_path, allow_overlap=True, unknown_obstacles=[inside], dynamic_obstacles=[through])[1]()
    with pytest.raises(ScenarioError, match=r"dynamic_obstacles\[0\]\.waypoints"):
        hall_scenario(tmp_path, unknown_obstacles=[{**inside, "allow_overlap": True}], dynamic_obstacles=[through])[1]()
    with pytest.raises(ScenarioError, match=r"allow_overlap: expected true or false"):
        hall_scenario(tmp_path, allow_overlap="yes please")[1]()


def test_the_shipped_scenarios_keep_their_obstacles_and_people_off_the_map():
    from agv_runtime.devtools.sim.scenario import load_scenario_map, parse_scenario

    for p in SUITE:
        load_scenario_map(load_scenario(p))  # raises on an overlap
    # The demo's person used to walk through the pillar at (26.3-26.7, 18.6-19.0).
    raw = yaml.safe_load((REPO / "config" / "scenarios" / "demo.yaml").read_text())
    raw["dynamic_obstacles"][0]["waypoints"] = [[26.6, 11.5], [26.6, 19.5]]
    with pytest.raises(ScenarioError, match=r"demo.yaml: dynamic_obstacles\[0\]\.waypoints: .*\(26\.60, 18\.31\)"):
        load_scenario_map(parse_scenario(raw, REPO / "config" / "scenarios" / "demo.yaml"))


def test_agv_sim_refuses_an_overlapping_scenario_in_one_line(tmp_path, capsys):
    from agv_runtime.cli import main

    p, _ = hall_scenario(tmp_path, unknown_obstacles=[{"type": "box", "center": [6.0, 11.4], "size": [1.0, 0.6]}])
    assert main(["sim", "--fast", "--scenario", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("agv sim: ") and "unknown_obstacles[0]: overlaps a map obstacle" in err and "\n" not in err
