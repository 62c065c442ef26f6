"""`agv plan` contract and GlobalPlanner errors, replans and threading."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.cli import main
from agv_runtime.config import load_config
from agv_runtime.planning.global_planner import (
    GlobalPlanner,
    GoalInObstacle,
    GoalOutsideMap,
    GoalUnreachable,
    StartInObstacle,
    StartOutsideMap,
)
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.map_io import load_map, save_map

REPO = Path(__file__).resolve().parents[1]
WAREHOUSE = str(REPO / "config" / "maps" / "warehouse.yaml")
OFFICE = str(REPO / "config" / "maps" / "office.yaml")


def _room_map(tmp_path: Path) -> str:
    """10 m x 6 m room at 0.1 m, walls, a closed box at x 7-9 m, y 2-4 m."""
    occ = np.zeros((60, 100), dtype=np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = 100
    occ[20:41, 70] = occ[20:41, 90] = 100
    occ[20, 70:91] = occ[40, 70:91] = 100
    return str(save_map(GridMap(occ, 0.1, 0.0, 0.0, name="room"), tmp_path / "room.yaml"))


def test_json_contract_on_the_readme_job(capsys):
    assert main(["plan", "--map", WAREHOUSE, "--start", "2,2", "--goal", "55,35", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["path_cells", "path", "key_points", "key_point_cells", "cost", "length_m",
                         "expanded", "plan_ms", "risk_ms"]
    cells = np.array(out["path_cells"])
    assert cells[0].tolist() == [40, 40] and cells[-1].tolist() == [1100, 700]
    assert (np.abs(np.diff(cells, axis=0)).sum(axis=1) == 1).all()
    assert np.allclose(out["path"][0], [2.025, 2.025])
    assert out["length_m"] == pytest.approx((len(cells) - 1) * 0.05)
    assert out["key_point_cells"][0] == [40, 40] and out["key_point_cells"][-1] == [1100, 700]
    assert all(kc in out["path_cells"] for kc in out["key_point_cells"])
    # cost is the search's own: sum of 1 + R over every entered cell
    cfg = load_config(None)
    risk = GlobalPlanner(load_map(WAREHOUSE), cfg.robot.radius, cfg.planner.global_).risk_map.risk
    assert out["cost"] == pytest.approx(float(np.sum(1.0 + risk[cells[1:, 1], cells[1:, 0]])), rel=1e-12)
    assert out["expanded"] > 0 and out["plan_ms"] > 0 and out["risk_ms"] > 0


def test_text_output_config_overrides_and_plot(tmp_path, capsys):
    png = tmp_path / "plan.png"
    assert main(["plan", "--map", OFFICE, "--start", "2,2", "--goal", "12,1.5", "--plot", str(png),
                 "--set", "planner.global.risk_mode=paper", "--set", "robot.radius=0.3"]) == 0
    out = capsys.readouterr().out
    assert "risk mode paper" in out and "robot radius 0.3 m" in out and "key points" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("start, goal, words", [
    ("-1,2", "5,3", "start (-1, 2) is outside the map"),
    ("2,2", "5,30", "goal (5, 30) is outside the map"),
    ("0.05,2", "5,3", "start (0.05, 2) cell (0, 20) is within the robot radius"),
    ("2,2", "7.05,3", "goal (7.05, 3) cell (70, 30) is within the robot radius"),
    ("2,2", "7.25,3", "is within the robot radius"),  # 2 cells (0.2 m) from the box wall
    ("2,2", "8,3", "goal (8, 3) is unreachable"),  # inside the closed box
    ("2;2", "5,3", "--start: expected X,Y"),
])
def test_planning_errors_are_one_line_exit_2(tmp_path, capsys, start, goal, words):
    # --start=X,Y form: argparse would take a leading "-1" for an option
    rc = main(["plan", "--map", _room_map(tmp_path), f"--start={start}", f"--goal={goal}"])
    err = capsys.readouterr().err
    assert rc == 2
    assert words in err and err.count("\n") == 1 and "Traceback" not in err


def test_bad_map_and_bad_config_are_one_line_exit_2(tmp_path, capsys):
    assert main(["plan", "--map", str(tmp_path / "none.yaml"), "--start", "1,1", "--goal", "2,2"]) == 2
    err = capsys.readouterr().err
    assert "map error" in err and "none.yaml" in err and err.count("\n") == 1
    assert main(["plan", "--map", OFFICE, "--start", "2,2", "--goal", "3,3",
                 "--set", "planner.global.risk_mode=fast"]) == 2
    err = capsys.readouterr().err
    assert "planner.global.risk_mode" in err and "--set" in err and err.count("\n") == 1


def test_planner_exceptions_are_specific(tmp_path):
    grid = load_map(_room_map(tmp_path))
    planner = GlobalPlanner(grid, 0.25, load_config(None).planner.global_)
    for start, goal, exc in [((-1, 2), (5, 3), StartOutsideMap), ((2, 2), (11, 3), GoalOutsideMap),
                             ((0.1, 2), (5, 3), StartInObstacle), ((2, 2), (7.05, 3), GoalInObstacle),
                             ((2, 2), (8, 3), GoalUnreachable)]:
        with pytest.raises(exc):
            planner.plan(start, goal)


def test_replan_with_extra_obstacles_avoids_them_and_can_block(tmp_path):
    grid = load_map(_room_map(tmp_path))
    planner = GlobalPlanner(grid, 0.25, load_config(None).planner.global_)
    base = planner.plan((1, 3), (6, 3))
    wall = np.array([[3.05, y] for y in np.arange(0.05, 4.5, 0.1)])  # leaves a gap only at the top
    replan = planner.plan((1, 3), (6, 3), extra_obstacles_xy=wall)
    assert replan.length_m > base.length_m
    rm = planner.risk_map_with(wall)
    assert not rm.cspace[replan.path_cells[:, 1], replan.path_cells[:, 0]].any()
    assert rm.cspace[30, 30] and not planner.risk_map.cspace[30, 30]  # the base map is untouched
    full_wall = np.array([[3.05, y] for y in np.arange(0.05, 6.0, 0.1)])
    with pytest.raises(GoalUnreachable):
        planner.plan((1, 3), (6, 3), extra_obstacles_xy=full_wall)
    # points outside the map and NaNs are ignored
    same = planner.plan((1, 3), (6, 3), extra_obstacles_xy=np.array([[50.0, 50.0], [np.nan, 1.0]]))
    np.testing.assert_array_equal(same.path_cells, base.path_cells)


def test_plans_in_worker_threads_equal_the_direct_plan():
    cfg = load_config(None)
    planner = GlobalPlanner(load_map(OFFICE), cfg.robot.radius, cfg.planner.global_)
    direct = planner.plan((2, 2), (12, 1.5))
    with ThreadPoolExecutor(2) as pool:
        plans = list(pool.map(lambda _: planner.plan((2, 2), (12, 1.5)), range(4)))
    for p in plans:
        np.testing.assert_array_equal(p.path_cells, direct.path_cells)
        np.testing.assert_array_equal(p.key_point_indices, direct.key_point_indices)
        assert p.cost == direct.cost
