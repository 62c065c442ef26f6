"""Issue 13 §5: the CLI never surprises a new user. Every bad input is one line on stderr naming
the file or key and why, exit code 2, no traceback; no flag is accepted and then ignored."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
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


@pytest.mark.parametrize("argv,words", [
    (["sim", "--planner", "dwa"], ("--planner", "--fast")),
    (["sim", "--fast", "--can", "remote"], ("--can", "real-time")),
    (["sim", "--fast", "--out-dir", "x"], ("--out-dir", "real-time")),
    (["sim", "--set", "recorder.dir=/tmp/logs"], ("--set recorder.dir=/tmp/logs", "--out-dir")),
    (["sim", "--fast", "--set", "map.file=maps/office.yaml"], ("map.file", "scenario's `map:`")),
    (["sim", "--fast", "--set", "lidar.frequency=25"], ("lidar.frequency", "scenario's `lidar:")),
    (["sim", "--set", "telemetry.zenoh.listen=[tcp/127.0.0.1:1]"], ("telemetry.zenoh.listen", "free port")),
])
def test_sim_refuses_flags_and_keys_it_would_ignore(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, argv, *words)
    assert list(tmp_path.iterdir()) == []  # refused before anything ran


def test_a_scenario_set_of_a_key_the_simulator_owns_is_refused(capsys, tmp_path):
    f = _scenario(tmp_path, set={"recorder.dir": "elsewhere"})
    one_line_error(capsys, ["sim", "--fast", "--scenario", str(f)], f"{f}: set.recorder.dir: ", "--out-dir")


@pytest.mark.parametrize("command", ["sim", "bench-nav"])
def test_sim_help_names_the_default_config(capsys, command):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "default: the shipped sim.yaml" in text and "built-in defaults" not in text


def test_summary_says_why_each_stop_happened():
    """The real-time demo on a loaded machine logged stops without saying why: the summary line
    counts them per reason (both modes fill extra["stop_reasons"])."""
    import io

    from agv_runtime.devtools.sim.cli import print_summary
    from agv_runtime.devtools.sim.scenario import SimSummary, load_scenario

    s = SimSummary(reached=True, collision=False, time_s=1.0, path_length_m=1.0, min_clearance_m=0.5, ticks=10,
                   tick_ms_p50=1.0, tick_ms_p99=2.0, replans=0, stop_events=7,
                   extra={"stop_reasons": {"obstacle": 1, "stale_scan": 6}})
    buf = io.StringIO()
    print_summary(s, load_scenario(DEMO), stream=buf)
    assert "stop events 7 (obstacle 1, stale_scan 6)" in buf.getvalue()


def test_fast_mode_counts_stop_events_per_reason():
    from agv_runtime.devtools.sim.fast import core_settings_for, run_core
    from agv_runtime.devtools.sim.scenario import load_scenario, load_scenario_map, scenario_config

    # Pure pursuit is blind to the unknown box on its path: the supervisor stops it (obstacle).
    scn = load_scenario(DATA / "scenarios" / "paper_unknown_static.yaml")
    cfg = scenario_config(scn, DATA / "sim.yaml")
    grid = load_scenario_map(scn)
    res = run_core(scn.world(grid), scn.start, scn.goals, cfg, grid, core_settings_for(scn, cfg, "astar_pursuit"), 20.0)
    s = res.summary
    assert s.stop_events >= 1
    assert sum(s.extra["stop_reasons"].values()) >= s.stop_events and s.extra["stop_reasons"].get("obstacle", 0) >= 1


def test_runtime_counts_stop_events_per_reason(tmp_path):
    import asyncio

    from agv_runtime.control.safety import StopReason
    from tests.runtime_rig import AppRig, wait_for

    async def body():
        async with AppRig(tmp_path, "mission.goal=[14.0, 8.0]") as rig:
            assert await rig.driving(), "the robot never started driving"
            rig.lidar.faults.stall_stream = True
            assert await rig.until(lambda r: StopReason.STALE_SCAN in r.output.safety.reasons, 10.0) is not None
            assert await wait_for(lambda: rig.app.counters.stop_reasons.get("stale_scan", 0) >= 1, 10.0)
            counters = rig.app.diagnostics()["counters"]
            assert counters["stop_reasons"]["stale_scan"] >= 1
            assert counters["stop_events"] >= counters["stop_reasons"]["stale_scan"] >= 1
            rig.lidar.faults.stall_stream = False
    asyncio.run(body())


def test_png_legend_names_unknown_obstacles_and_people(tmp_path):
    from PIL import Image

    from agv_runtime.devtools.sim.plot import plot_run
    from agv_runtime.devtools.sim.scenario import load_scenario, load_scenario_map

    scn = load_scenario(DEMO)
    grid = load_scenario_map(scn)
    png = plot_run(tmp_path / "demo.png", grid, world=scn.world(grid), start=(scn.start.x, scn.start.y),
                   goals=scn.goals, t_end=12.0)
    legend = Image.open(png).info["Legend"]
    assert "unknown obstacle (not on the map)" in legend
    assert "person's route" in legend and "person at t = 12.0 s" in legend


def test_progress_speed_is_the_true_motion_over_a_window_not_one_bursty_step():
    """Out of process the encoder positions arrive in bursts: per 10 ms world step the robot moves
    0 or several steps' worth. The progress speed is the motion over the last second."""
    from agv_runtime.devtools.sim.hil import track_motion

    v, omega, dt = 0.5, 0.2, 0.01
    track, x, y, th = [], 0.0, 0.0, 0.0
    pending = 0.0
    for k in range(300):
        pending += dt
        if k % 4 == 3:  # a burst every 4th step carries 40 ms of motion
            x += v * pending * np.cos(th)
            y += v * pending * np.sin(th)
            th += omega * pending
            pending = 0.0
        track.append((k * dt, x, y, th))
    steps = np.hypot(np.diff([p[1] for p in track]), np.diff([p[2] for p in track])) / dt
    assert steps.max() > 3.5 * v  # what the old progress line showed
    got_v, got_omega = track_motion(track)
    assert got_v == pytest.approx(v, rel=0.06) and got_omega == pytest.approx(omega, rel=0.06)
    # Reversing is negative.
    back = [(t, -px, py, ph) for t, px, py, ph in track]
    assert track_motion(back)[0] < 0.0
    assert track_motion(track[:1]) == (0.0, 0.0)


@pytest.mark.timeout(240)
def test_remote_can_progress_speed_stays_within_v_max(tmp_path):
    pytest.importorskip("can_remote", reason="python-can-remote is not installed")
    from agv_runtime.devtools.sim.hil import run_hil
    from agv_runtime.devtools.sim.scenario import load_scenario, scenario_config

    scenario = Path(__file__).parent / "data" / "hil_short.yaml"
    cfg = scenario_config(load_scenario(scenario), DATA / "sim.yaml")
    seen = []
    png = tmp_path / "where" / "i-asked.png"  # `agv sim --plot` in real time
    res = run_hil(scenario, cfg, can_mode="remote", out_dir=tmp_path, progress=seen.append, png_path=png)
    assert res.png_path == png and png.stat().st_size > 10_000
    moving = [p.v for p in seen if p.v > 0.05]
    assert moving, "the robot never moved"
    assert max(p.v for p in seen) <= cfg.robot.v_max * 1.1, max(p.v for p in seen)
    assert res.summary.path_length_m > 1.0


def _readme_commands() -> list[str]:
    """The cmd/* keys the README's Zenoh table documents as 'you put'."""
    import re

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    return re.findall(r"^\| `agv/<id>/cmd/(\w+)` \| you put \|", readme, flags=re.M)


def test_the_readme_documents_the_commands_the_robot_subscribes_to():
    assert set(_readme_commands()) == {"goal", "stop", "release", "initial_pose"}


@pytest.mark.skipif(__import__("shutil").which("openssl") is None, reason="needs the openssl CLI to make test certificates")
def test_mtls_acl_lets_the_dispatcher_send_every_documented_command_and_no_one_else(tmp_path):
    """The shipped mtls-acl.json5 on a loopback port: each documented cmd/* key from the
    dispatcher arrives; the same from an observer (fleet-monitor) or another robot (robot2) is
    dropped by Zenoh."""
    import asyncio
    import json

    from agv_runtime.devtools.loopback import free_port
    from agv_runtime.localization.initial_pose import parse_initial_pose
    from agv_runtime.telemetry import Telemetry
    from agv_runtime.telemetry.commands import GoalCommand, InitialPoseCommand, ReleaseCommand, StopCommand
    from tests.test_telemetry import _connected, _make_certs, _mtls_acl_robot, _tls_client

    _make_certs(tmp_path, ["robot1", "dispatcher", "fleet-monitor", "robot2"])
    port = free_port()
    cfg = _mtls_acl_robot(tmp_path, port)
    payloads = {"goal": {"x": 1.0, "y": 2.0}, "stop": {"reason": "acl test"}, "release": {},
                "initial_pose": {"x": 3.0, "y": 4.0, "theta": 0.5, "rough": False}}
    kinds = {"goal": GoalCommand, "stop": StopCommand, "release": ReleaseCommand, "initial_pose": InitialPoseCommand}
    documented = _readme_commands()
    assert set(documented) <= set(payloads)

    async def main():
        with Telemetry(cfg, initial_pose_parser=parse_initial_pose) as tel:
            dispatcher = _tls_client(tmp_path, "dispatcher", port)
            others = [_tls_client(tmp_path, "fleet-monitor", port), _tls_client(tmp_path, "robot2", port)]
            try:
                await _connected(tel, dispatcher, "agv/robot1/state")
                await _connected(tel, others[0], "agv/robot1/state")  # the observer does see state
                for name in documented:
                    body = json.dumps(payloads[name])
                    for other in others:
                        other.put(f"agv/robot1/cmd/{name}", body)
                    await asyncio.sleep(0.3)
                    dispatcher.put(f"agv/robot1/cmd/{name}", body)
                    cmd = await asyncio.wait_for(tel.commands.get(), 8.0)
                    assert isinstance(cmd, kinds[name]), (name, cmd)
                    if name == "initial_pose":
                        assert (cmd.x, cmd.y, cmd.theta) == (3.0, 4.0, 0.5)
                # Whatever the others sent would have been queued before the dispatcher's.
                await asyncio.sleep(0.5)
                assert tel.commands.empty()
                assert tel.rejected == 0  # dropped by Zenoh: the robot never saw them
            finally:
                dispatcher.close()
                for other in others:
                    other.close()

    asyncio.run(main())


README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_never_points_at_files_a_clone_does_not_have():
    text = README.read_text()
    assert "../shared" not in text and "shared/design" not in text


def test_readme_says_exactly_which_commands_take_config_and_set():
    """The README lists them by name; each listed command's parser has both options, each
    other command's (bench: before NAME) has neither."""
    import argparse
    import importlib
    import re

    from agv_runtime.cli import COMMANDS

    text = " ".join(README.read_text().split())
    m = re.search(r"Commands that take `--config FILE` and `--set`: (.*?); `agv config show`", text)
    assert m, "the README's sentence on --config/--set is gone"
    listed = set(re.findall(r"`agv ([\w-]+)`", m.group(1)))
    for name, (module, _) in COMMANDS.items():
        parser = argparse.ArgumentParser(add_help=False)
        importlib.import_module(module).add_arguments(parser)
        opts = {o for a in parser._actions for o in a.option_strings}
        if name == "config":  # `show` takes --set on its own parser
            continue
        has = {"--config", "--set"} <= opts
        assert has == (name in listed), (name, opts)


def test_monitor_plain_line_looks_like_the_readme_example():
    import re

    from agv_runtime.devtools.monitor.fleet import RobotStatus
    from agv_runtime.devtools.monitor.render import log_line

    example = re.search(r"^08:36:16\.607 r1 .*$", README.read_text(), flags=re.M).group(0)
    r = RobotStatus("r1", alive=True, state_at=0.0, state={
        "pose": {"x": 1.25, "y": -0.5, "theta": 1.5707963}, "velocity": {"v": 0.4, "omega": -0.1},
        "mode": "driving", "planner_status": "tracking", "health": {"state": "ok", "allowed": True}})
    assert log_line(r, 0.5, "08:36:16.607") == example
    idle = RobotStatus("r1", alive=True, state_at=0.0, state={"mode": "idle", "planner_status": "idle"})
    assert "mode=idle/idle" in log_line(idle, 0.5)  # what a robot without a goal shows (README)
    assert "`mode=idle/idle`" in README.read_text()


def test_agv_run_without_a_map_names_a_shipped_map_that_exists_from_anywhere(tmp_path):
    r = subprocess.run([sys.executable, "-m", "agv_runtime", "run", "--seconds", "1"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    hint = lines[0].split("--set map.file=", 1)[1].strip()
    assert Path(hint).is_absolute() and Path(hint).is_file(), hint


def _unreachable(tmp_path) -> Path:
    """The office with a robot too wide (radius 0.55 m) for its 1 m doors: the goal in the other
    room is unreachable; start and goal themselves are free."""
    f = tmp_path / "unreachable.yaml"
    f.write_text(yaml.safe_dump({"map": str(DATA / "maps" / "office.yaml"), "start": [2.0, 2.0, 0.0],
                                 "goal": [12.0, 1.5], "time_limit": 120, "set": {"robot.radius": 0.55}}))
    return f


def test_fast_mode_says_why_the_goal_was_rejected(capsys, tmp_path):
    assert main(["sim", "--fast", "--quiet", "--scenario", str(_unreachable(tmp_path))]) == 1
    out = capsys.readouterr().out
    assert "NOT REACHED" in out and "why: goal_rejected: goal (12, 1.5) is unreachable" in out


@pytest.mark.timeout(180)
def test_real_time_run_ends_at_a_rejected_goal_with_the_reason(tmp_path):
    from agv_runtime.devtools.sim.hil import run_hil

    res = run_hil(_unreachable(tmp_path), out_dir=tmp_path / "out")
    s = res.summary
    assert not s.reached and not s.collision
    assert s.extra["end"] == "goal_rejected" and "unreachable" in s.extra["failure_reason"]
    assert s.time_s < 60.0  # it did not idle to the 120 s time limit


def test_other_file_arguments_are_one_line_too(capsys, binary_files, tmp_path):
    pgm, _ = binary_files
    one_line_error(capsys, ["vda5050", "send-order", str(pgm)], str(pgm), "not a text file")
    one_line_error(capsys, ["monitor", "--zenoh-config", str(pgm), "--once"], str(pgm), "not a text file")
    one_line_error(capsys, ["replay", str(pgm)], str(pgm), "not an MCAP file")
    one_line_error(capsys, ["log-recover", str(pgm), str(tmp_path / "out.mcap")], str(pgm), "not an MCAP file")
    from agv_runtime.config import ConfigError, load_config
    from agv_runtime.telemetry.session_config import session_config

    cfg = load_config(None, [f"telemetry.zenoh.config_file={pgm}"])
    with pytest.raises(ConfigError, match="not a text file"):
        session_config(cfg.telemetry.zenoh, tmp_path)


def test_fast_run_with_its_progress_line(capsys):
    """The default (no --quiet, no --json): progress lines on stderr, the summary on stdout."""
    assert main(["sim", "--fast", "--scenario", str(Path(__file__).parent / "data" / "hil_short.yaml")]) == 0
    out = capsys.readouterr()
    assert "scenario hil_short: REACHED" in out.out and "stop events 0" in out.out
    assert out.err.startswith("t=") and "m/s" in out.err
