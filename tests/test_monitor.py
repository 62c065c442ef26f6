"""`agv monitor`, `agv goal`, `agv stop`, `agv release` against a robot's real Telemetry node.

The robot side is agv_runtime.telemetry.Telemetry, run in a thread with its own asyncio loop and
publishing state every 50 ms, listening on tcp/127.0.0.1 at a free port (scouting off). The
CLI runs as a subprocess (`python -m agv_runtime ...`), the way an operator runs it.
"""

from __future__ import annotations

import asyncio
import io
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.config.sections.telemetry import TelemetryConfig, ZenohSessionConfig
from agv_runtime.devtools.loopback import free_port
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.telemetry import GoalCommand, ReleaseCommand, StopCommand, Telemetry, map_goal_validator, payloads
from agv_runtime.types import Pose2D, VelocityCommand

REPO = Path(__file__).resolve().parents[1]


class Robot:
    """A Telemetry node publishing a fixed state every 50 ms; received commands in ``commands``."""

    def __init__(self, robot_id: str, port: int, accept_commands: bool, health: dict | None = None,
                 connect: list[str] | None = None):
        z = ZenohSessionConfig(listen=[f"tcp/127.0.0.1:{port}"], connect=connect or [])
        self.cfg = TelemetryConfig(robot_id=robot_id, accept_commands=accept_commands, zenoh=z)
        self.health = health or {"state": "ok", "allowed": True, "reasons": [], "estop_latched": False}
        self.commands: list = []
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self._ready = threading.Event()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, daemon=True)

    def __enter__(self) -> Robot:
        self._thread.start()
        assert self._ready.wait(10.0), "robot telemetry did not open"
        if self._error:
            raise self._error
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(10.0)

    def _main(self) -> None:
        try:
            asyncio.run(self._run())
        except BaseException as exc:  # surfaced in __enter__
            self._error = exc
            self._ready.set()

    async def _run(self) -> None:
        occ = np.zeros((40, 40), dtype=np.int8)  # 4 m x 4 m at 0.1 m, a wall at y = 2.0
        occ[20, 10:30] = 100
        grid = GridMap(occ, 0.1, 0.0, 0.0)
        with Telemetry(self.cfg, goal_validator=map_goal_validator(grid)) as tel:
            self._ready.set()
            k = 0
            while not self._stop.is_set():
                k += 1
                tel.publish_state(payloads.state_payload(
                    self.cfg.robot_id, 0.05 * k, time.time(), Pose2D(1.25, -0.5, np.pi / 2),
                    VelocityCommand(0.4, -0.1), "driving", self.health, subgoal=3, goal=(3.0, 1.0, None)))
                while not tel.commands.empty():
                    self.commands.append(tel.commands.get_nowait())
                await asyncio.sleep(0.05)


def agv(*argv: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agv_runtime", *argv], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def test_monitor_once_shows_the_robot_the_test_runs():
    port = free_port()
    health = {"state": "stopped", "allowed": False, "reasons": ["obstacle"], "estop_latched": False}
    with Robot("r1", port, accept_commands=False, health=health) as robot:
        res = agv("monitor", "--once", "--connect", robot.endpoint)
        assert res.returncode == 0, res.stderr
        rows = [line for line in res.stdout.splitlines() if line.startswith("r1 ")]
        assert len(rows) == 1, res.stdout
        row = rows[0].split()
        # ROBOT LINK X Y HDG V W MODE HEALTH AGE ALARMS...
        assert row[:9] == ["r1", "alive", "1.25", "-0.50", "90", "0.40", "-0.10", "driving", "stopped"]
        assert "stop: obstacle" in rows[0]

        res = agv("monitor", "--once", "--json", "--robot", "r1", "--connect", robot.endpoint)
        assert res.returncode == 0, res.stderr
        snap = [json.loads(line) for line in res.stdout.splitlines()]
        assert len(snap) == 1 and snap[0]["robot_id"] == "r1" and snap[0]["alive"] is True
        assert snap[0]["pose"] == {"x": 1.25, "y": -0.5, "theta": pytest.approx(np.pi / 2)}
        assert snap[0]["velocity"] == {"v": 0.4, "omega": -0.1}
        assert snap[0]["mode"] == "driving" and snap[0]["subgoal"] == 3 and snap[0]["health"] == "stopped"
        assert snap[0]["alarms"] == ["stop: obstacle"] and snap[0]["states"] >= 1

        # Another id is not there: exit 1 and a one-line message.
        res = agv("monitor", "--once", "--robot", "r2", "--wait", "0.5", "--connect", robot.endpoint)
        assert res.returncode == 1 and "robot r2 not seen" in res.stderr and res.stdout == ""


def test_monitor_sees_every_robot_and_a_robot_going_offline():
    import argparse

    from agv_runtime.devtools.monitor.connection import open_client
    from agv_runtime.devtools.monitor.monitor_cli import Monitor, add_arguments

    p1, p2 = free_port(), free_port()
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--plain"])
    out = io.StringIO()
    with Robot("r1", p1, False) as r1:
        with open_client([r1.endpoint]) as session:
            with Robot("r2", p2, False, connect=[r1.endpoint]):
                mon = Monitor(session, None, r1.endpoint, args, out)
                deadline = time.monotonic() + 8.0
                while time.monotonic() < deadline and not (
                        len(mon.fleet.robots) == 2 and mon.fleet.all_reported()):
                    mon.poll(time.monotonic())
                    time.sleep(0.02)
                assert sorted(mon.fleet.robots) == ["r1", "r2"] and mon.fleet.all_reported()
                mon.show(time.monotonic())
            # r2 closed its session: its token goes away, its row stays, marked offline.
            deadline = time.monotonic() + 8.0
            while time.monotonic() < deadline and mon.fleet.robots["r2"].alive:
                mon.poll(time.monotonic())
                time.sleep(0.02)
            now = time.monotonic()
            assert not mon.fleet.robots["r2"].alive and mon.fleet.robots["r1"].alive
            assert mon.fleet.robots["r2"].alarms(now)[0] == "offline (liveliness lost)"
            mon.show(now)
            for sub in mon.subs.values():
                sub.undeclare()
    lines = out.getvalue().splitlines()
    assert any(" r1 alive pose=(1.25,-0.50,90°) v=0.40 w=-0.10 mode=driving health=ok alarms=none" in ln
               for ln in lines), lines
    assert any(" r2 gone " in ln and "offline (liveliness lost)" in ln for ln in lines), lines


def test_goal_arrives_at_the_robot_and_refusals_carry_the_reason():
    port = free_port()
    with Robot("r1", port, accept_commands=True) as robot:
        res = agv("goal", "1.5,1.0", "--theta", "0.5", "--robot", "r1", "--connect", robot.endpoint)
        assert res.returncode == 0, res.stderr
        assert res.stdout.strip() == "goal (1.500, 1.000, 0.500 rad) accepted by r1"
        deadline = time.monotonic() + 10.0  # a deadline for a failing test only
        while time.monotonic() < deadline and not robot.commands:
            time.sleep(0.02)
        assert len(robot.commands) == 1
        cmd = robot.commands[0]
        assert isinstance(cmd, GoalCommand) and (cmd.x, cmd.y, cmd.theta) == (1.5, 1.0, 0.5)

        # Negative X as a positional; outside the 4 m map: refused by the robot's validator.
        res = agv("goal", "-1,1", "--connect", robot.endpoint)  # the only robot alive is chosen
        assert res.returncode == 1, res.stderr
        assert res.stdout.startswith("goal (-1.000, 1.000) refused by r1: goal (-1.000, 1.000) is outside the map")

        res = agv("stop", "--reason", "test", "--connect", robot.endpoint)
        assert res.returncode == 0 and res.stdout.strip() == "stop accepted by r1", res.stderr
        res = agv("release", "--connect", robot.endpoint)
        assert res.returncode == 0 and res.stdout.strip() == "release accepted by r1", res.stderr
        deadline = time.monotonic() + 10.0  # a deadline for a failing test only
        while time.monotonic() < deadline and len(robot.commands) < 3:
            time.sleep(0.02)
        assert [type(c) for c in robot.commands] == [GoalCommand, StopCommand, ReleaseCommand]
        assert robot.commands[1].reason == "test"


def test_goal_refused_while_accept_commands_is_false():
    port = free_port()
    with Robot("r1", port, accept_commands=False) as robot:
        res = agv("goal", "1.5,1.0", "--robot", "r1", "--connect", robot.endpoint)
        assert res.returncode == 1, res.stderr
        assert res.stdout.strip() == ("goal (1.500, 1.000) refused by r1: "
                                      "commands are disabled (telemetry.accept_commands is false)")
        time.sleep(0.2)  # a negative check: nothing may arrive (load can only weaken it)
        assert robot.commands == []
        # A robot id that is not alive: nothing is sent, one line, exit 2.
        res = agv("goal", "1,1", "--robot", "r7", "--connect", robot.endpoint)
        assert res.returncode == 2 and res.stdout == ""
        assert res.stderr.strip() == f"agv goal: robot r7 is not alive at {robot.endpoint} (alive: r1)"


def test_cli_errors_are_one_line_exit_2():
    port = free_port()  # nobody listens there
    res = agv("monitor", "--once", "--connect", f"tcp/127.0.0.1:{port}")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert res.stderr.startswith(f"agv monitor: cannot reach a robot or Zenoh router at tcp/127.0.0.1:{port}")
    assert "Traceback" not in res.stderr and ".rs:" not in res.stderr
    for argv, text in ((["goal", "1;2"], "expected X,Y in metres"),
                       (["goal", "1,2", "--robot", "a/b"], "bad robot id"),
                       (["monitor", "--connect", "nonsense"], "bad endpoint 'nonsense'")):
        res = agv(*argv)
        assert res.returncode == 2 and text in res.stderr and "Traceback" not in res.stderr, res.stderr


def test_fleet_alarms_from_state_diagnostics_rejections_and_silence():
    from agv_runtime.devtools.monitor.fleet import Fleet

    f = Fleet()
    f.on_alive("r1", True, 0.0)
    assert f.robots["r1"].alarms(0.5) == ["no state yet"]
    health = {"state": "estop", "allowed": False, "reasons": ["estop", "stale_scan"], "estop_latched": True}
    f.on_state("r1", {"pose": None, "velocity": {"v": 0.0, "omega": 0.0}, "mode": "driving", "health": health,
                      "planner_status": "tracking"}, 1.0)
    f.on_diagnostics("r1", {"recorder": {"state": "failed", "error": "recording stopped: disk almost full"},
                            "drives": {"fault": "drive node 2: no heartbeat for 0.300 s"},
                            "lidar": {"connected": False}}, 1.0)
    f.on_rejected("r1", {"command": "goal", "reason": "goal (9.000, 1.000) is outside the map"}, 1.0)
    r = f.robots["r1"]
    assert r.pose() is None and r.planner_status() == "tracking"
    assert r.alarms(1.2) == ["e-stop latched", "stop: stale_scan", "recorder: recording stopped: disk almost full",
                             "drives: drive node 2: no heartbeat for 0.300 s", "LiDAR not connected",
                             "goal refused: goal (9.000, 1.000) is outside the map"]
    assert r.alarms(12.0)[0] == "state stale (11.0 s)"  # and the refusal has aged out
    assert not any("refused" in a for a in r.alarms(12.0))
    f.on_alive("r1", False, 13.0)
    assert r.alarms(13.0)[0] == "offline (liveliness lost)"
    f.on_state("r1", "not a mapping", 13.1)
    assert "1 unreadable payload(s)" in r.alarms(13.2)
    only = Fleet(only="r2")
    only.on_alive("r1", True, 0.0)
    assert only.robots == {}
