"""Issue 13 §5: the CLI never surprises a new user. Every bad input is one line on stderr naming
the file or key and why, exit code 2, no traceback; no flag is accepted and then ignored."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from agv_runtime.cli import main
from agv_runtime.shipped import data_dir

DATA = data_dir()
WAREHOUSE = DATA / "maps" / "warehouse.yaml"
DEMO = DATA / "scenarios" / "demo.yaml"


def one_line_error(capsys, argv, *words) -> str:
    """Run ``agv argv``; assert exit 2, nothing on stdout, one stderr line holding ``words``."""
    rc = main(list(argv))
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert rc == 2, out.err
    assert len(lines) == 1, out.err
    assert "Traceback" not in out.err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@pytest.fixture()
def binary_files(tmp_path):
    """A PGM (what a new user hands to --map) and random bytes, neither UTF-8."""
    pgm = tmp_path / "warehouse.pgm"
    pgm.write_bytes(b"P5\n2 2\n255\n\x00\xff\x80\x10")
    noise = tmp_path / "noise.bin"
    noise.write_bytes(bytes(range(128, 256)) * 3)
    return pgm, noise


def test_binary_files_for_map_scenario_and_config_are_one_line(capsys, binary_files, tmp_path):
    pgm, noise = binary_files
    for f in (pgm, noise):
        line = one_line_error(capsys, ["plan", "--map", str(f), "--start", "1,1", "--goal", "2,2"], str(f), "not a text file")
        assert "byte offset" in line
        one_line_error(capsys, ["sim", "--fast", "--scenario", str(f)], str(f), "not a text file")
        one_line_error(capsys, ["sim", "--fast", "--config", str(f)], str(f), "not a text file")
        one_line_error(capsys, ["plan", "--map", str(WAREHOUSE), "--start", "1,1", "--goal", "2,2", "--config", str(f)],
                       str(f), "not a text file")
        one_line_error(capsys, ["config", "show", str(f)], str(f))
    # A folder, and a YAML file holding a control character (PyYAML's ReaderError).
    one_line_error(capsys, ["plan", "--map", str(tmp_path), "--start", "1,1", "--goal", "2,2"], str(tmp_path), "cannot read")
    ctl = tmp_path / "ctl.yaml"
    ctl.write_bytes(b"robot:\n  radius: \x01\n")
    one_line_error(capsys, ["plan", "--map", str(WAREHOUSE), "--start", "1,1", "--goal", "2,2", "--config", str(ctl)],
                   str(ctl), "invalid YAML")


def test_a_scenario_whose_map_is_binary_names_the_map(capsys, binary_files, tmp_path):
    pgm, _ = binary_files
    scn = yaml.safe_load(DEMO.read_text())
    scn["map"] = str(pgm)
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(scn))
    one_line_error(capsys, ["sim", "--fast", "--scenario", str(f)], str(pgm), "not a text file")


def test_set_with_broken_yaml_is_one_line(capsys):
    line = one_line_error(capsys, ["plan", "--map", str(WAREHOUSE), "--start", "1,1", "--goal", "2,2",
                                   "--set", "robot.radius=[1"], "--set", "robot.radius", "not valid YAML")
    assert "'[1'" in line


@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_bench_help_lists_the_benchmarks(capsys, flag):
    assert main(["bench", flag]) == 0
    out = capsys.readouterr().out
    assert "benchmarks:" in out and "drives" in out and "loop" in out
    # After the name, --help is the benchmark's own (argparse exits 0 on it).
    with pytest.raises(SystemExit) as exc:
        main(["bench", "plan", flag])
    assert exc.value.code == 0
    assert "--sizes" in capsys.readouterr().out


@pytest.mark.parametrize("module", ["agv_runtime.devtools.maps.generate", "agv_runtime.devtools.sim.make_scenario_maps"])
def test_map_generators_take_help_and_write_nothing(tmp_path, module):
    r = subprocess.run([sys.executable, "-m", module, "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "usage:" in r.stdout
    assert list(tmp_path.iterdir()) == []


def _scenario(tmp_path, **changes) -> Path:
    scn = yaml.safe_load(DEMO.read_text())
    scn["map"] = str(WAREHOUSE)
    scn.update(changes)
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(scn))
    return f


# (scenario change, the key the line names, why): a corner of a shelf is a map obstacle at
# (25.0, 0.1); the demo's pallet (unknown_obstacles[0]) stands at (20, 15.4).
BAD_POSES = [
    ({"start": [-3.0, 7.8, 0.0]}, "start", "outside the map"),
    ({"start": [25.0, 0.1, 0.0]}, "start", "map obstacle"),
    ({"goal": [56.0, 240.0]}, "goal", "outside the map"),
    ({"goal": [20.0, 15.4]}, "goal", "unknown_obstacles[0]"),
    ({"goal": None, "goals": [[56.0, 24.0], [25.0, 0.1]]}, "goals[1]", "map obstacle"),
]


@pytest.mark.parametrize("change,key,why", BAD_POSES)
def test_sim_refuses_a_bad_start_or_goal_before_running_in_fast_mode(capsys, tmp_path, change, key, why):
    change = {k: v for k, v in change.items() if v is not None}
    f = _scenario(tmp_path, **change)
    if "goals" in change:
        raw = yaml.safe_load(f.read_text())
        del raw["goal"]
        f.write_text(yaml.safe_dump(raw))
    one_line_error(capsys, ["sim", "--fast", "--scenario", str(f)], f"{f}: {key}: ", why)


@pytest.mark.parametrize("change,key,why", BAD_POSES[:2])
def test_sim_refuses_a_bad_start_before_running_in_real_time(tmp_path, change, key, why):
    """Real time: refused before anything starts (no mock, no log folder), from a folder that is
    not the checkout."""
    f = _scenario(tmp_path, **change)
    work = tmp_path / "elsewhere"
    work.mkdir()
    r = subprocess.run([sys.executable, "-m", "agv_runtime", "sim", "--scenario", str(f), "--quiet"], cwd=work,
                       capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": ""})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert f"{key}: " in lines[0] and why in lines[0]
    assert list(work.iterdir()) == []  # no sim-out folder: nothing ran
