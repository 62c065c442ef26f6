"""Config loading: typed values, defaults, --set overrides and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from agv_runtime.config import ConfigError, load_config

REPO = Path(__file__).resolve().parents[1]


def test_shipped_configs_load():
    sim = load_config(REPO / "config" / "sim.yaml")
    assert sim.robot.radius == 0.25
    assert sim.control.period == 0.05
    robot = load_config(REPO / "config" / "robot.yaml")
    assert robot.control.period == 0.08
    assert robot.lidar.host == "192.168.0.1"


def test_set_override_parsed_as_yaml():
    cfg = load_config(None, ["planner.global.risk_alpha=2.5", "planner.global.risk_mode=paper"])
    assert cfg.planner.global_.risk_alpha == 2.5
    assert cfg.planner.global_.risk_mode == "paper"


def test_unknown_key_names_file_and_path(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("robot:\n  radius: 0.3\n  wheels: 4\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    msg = str(info.value)
    assert str(f) in msg and "robot.wheels" in msg and "unknown key" in msg
    assert "\n" not in msg


def test_wrong_type_and_range_name_the_override():
    with pytest.raises(ConfigError) as info:
        load_config(None, ["robot.radius=-1"])
    msg = str(info.value)
    assert msg.startswith("--set robot.radius=-1") and "robot.radius" in msg and "> 0.0" in msg
    with pytest.raises(ConfigError) as info:
        load_config(None, ["planner.global.risk_mode=fast"])
    assert "'accumulated'" in str(info.value) and "planner.global.risk_mode" in str(info.value)
    with pytest.raises(ConfigError) as info:
        load_config(None, ["planner.global.unknown_is_obstacle=maybe"])
    assert "true or false" in str(info.value)


def test_bad_yaml_names_line(tmp_path):
    f = tmp_path / "broken.yaml"
    f.write_text("robot:\n  radius: [0.3\n")
    with pytest.raises(ConfigError) as info:
        load_config(f)
    assert str(f) in str(info.value) and "line" in str(info.value)


def test_missing_file():
    with pytest.raises(ConfigError) as info:
        load_config("/nonexistent/agv.yaml")
    assert "/nonexistent/agv.yaml" in str(info.value)


def test_cli_negative_coordinates_and_bench_dispatch(capsys):
    from agv_runtime.cli import _glue_negative_values, main

    assert _glue_negative_values(["--start", "-5,2", "--goal", "3,-1", "--json"]) == [
        "--start=-5,2",
        "--goal",
        "3,-1",
        "--json",
    ]
    assert main(["bench"]) == 2
    assert "localize" in capsys.readouterr().out
