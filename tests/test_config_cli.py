"""`agv config list | path | show`: where the shipped files are, and the merged config as YAML that
loads back to the same config wherever it is copied."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from agv_runtime.cli import main as cli_main
from agv_runtime.config import PATH_KEYS, ConfigError, load_config
from agv_runtime.runtime.run_metadata import config_to_raw
from agv_runtime.shipped import data_dir


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = cli_main(["config", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_list_and_path(capsys):
    rc, out, _ = run(capsys, "list")
    names = out.split()
    assert rc == 0 and {"robot.yaml", "sim.yaml", "maps/warehouse.yaml", "scenarios/demo.yaml",
                        "zenoh/mtls-acl.json5", "systemd/agv-runtime.service"} <= set(names)
    assert all((data_dir() / n).is_file() for n in names)
    for name, want in (("robot", "robot.yaml"), ("maps/office.yaml", "maps/office.yaml"), ("zenoh", "zenoh")):
        rc, out, _ = run(capsys, "path", name)
        assert rc == 0 and Path(out.strip()) == data_dir() / want and Path(out.strip()).exists()
    rc, out, _ = run(capsys, "path")
    assert rc == 0 and Path(out.strip()) == data_dir()


@pytest.mark.parametrize("name", ["nope.yaml", "../pyproject.toml", "/etc/passwd"])
def test_unknown_names_are_one_line_and_exit_2(capsys, name):
    rc, out, err = run(capsys, "path", name)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and name in err


@pytest.mark.parametrize("shipped", ["sim.yaml", "robot"])
def test_show_prints_every_key_and_loads_back_anywhere(capsys, tmp_path, shipped):
    rc, out, _ = run(capsys, "show", shipped, "--set", "robot.v_max=0.3")
    assert rc == 0 and out.startswith("# agv config show ")
    copy = tmp_path / "elsewhere" / "robot.yaml"
    copy.parent.mkdir()
    copy.write_text(out)
    original = load_config(data_dir() / f"{shipped.removesuffix('.yaml')}.yaml", ["robot.v_max=0.3"])
    again = load_config(copy)
    assert again.robot.v_max == 0.3
    # Every key is written out (defaults filled in), and the copy is the same config...
    raw = yaml.safe_load(copy.read_text())
    assert raw == config_to_raw(again)
    assert set(raw) == set(config_to_raw(original))
    # ...with the path keys absolute, so they point at the same files from the copy's folder.
    for key in PATH_KEYS:
        node_a, node_b = raw, config_to_raw(original)
        for part in key.split("."):
            node_a, node_b = node_a[part], node_b[part]
        if node_b is None:
            assert node_a is None
        else:
            assert Path(node_a).is_absolute()
            assert Path(node_a) == (Path(node_b) if Path(node_b).is_absolute() else (data_dir() / node_b).resolve())


def test_show_a_file_and_its_errors(capsys, tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text("robot:\n  radius: 0.3\nmap:\n  file: maps/x.yaml\n")
    rc, out, _ = run(capsys, "show", str(mine))
    raw = yaml.safe_load(out)
    assert rc == 0 and raw["robot"]["radius"] == 0.3 and raw["map"]["file"] == str(tmp_path / "maps" / "x.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("robot:\n  radius: [0.3\n")
    binary = tmp_path / "map.pgm"
    binary.write_bytes(b"P5\n2 2\n255\n\xff\x00\xfe\x80")
    for argv, word in (([str(binary)], "UTF-8"), ([str(broken)], "invalid YAML"), ([str(mine), "--set", "robot.nope=1"], "robot.nope"),
                       ([str(mine), "--set", "robot.radius=-1"], "robot.radius"), (["missing.yaml"], "missing.yaml"),
                       ([str(tmp_path)], "not a file")):
        rc, out, err = run(capsys, "show", *argv)
        assert rc == 2 and out == "" and word in err and len(err.strip().splitlines()) == 1, (argv, err)


def test_the_run_hint_names_a_map_that_exists():
    from agv_runtime.runtime.app import load_runtime_map

    with pytest.raises(ConfigError) as err:
        load_runtime_map(load_config(None, []))
    path = re.search(r"map\.file=(\S+)", str(err.value)).group(1)
    assert Path(path).is_absolute() and Path(path).is_file()
    assert load_runtime_map(load_config(None, [f"map.file={path}"])).name


def test_shipped_configs_resolve_inside_the_package_and_log_outside_it():
    sim = load_config(data_dir() / "sim.yaml")
    from agv_runtime.config import resolve_path

    assert resolve_path(sim, sim.map.file).is_file()
    assert not resolve_path(sim, sim.recorder.dir).resolve().is_relative_to(data_dir().parent)
    robot = load_config(data_dir() / "robot.yaml")
    assert not resolve_path(robot, robot.recorder.dir).resolve().is_relative_to(data_dir().parent)
