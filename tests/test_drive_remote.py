"""Across processes: the mock drive in one process, a python-can-remote server in another, the
controller (and `agv drive-jog`) here, all on 127.0.0.1 (can_drive.md §4.3)."""

import asyncio
import json
import math
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from agv_runtime.config import load_config
from agv_runtime.devtools.loopback import free_port, wait_port
from agv_runtime.drivers.cia402 import DriveController, DriveState
from agv_runtime.runtime.device_settings import bus_settings, drive_settings

pytest.importorskip("can_remote", reason="python-can-remote is not installed (pip install python-can-remote)")

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def remote_mock():
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    server = subprocess.Popen(
        [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"shared-{uuid.uuid4().hex[:6]}", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=REPO,
    )
    procs = [server]
    try:
        assert wait_port(port, 10), "python-can-remote server did not listen"
        url = f"ws://127.0.0.1:{port}/"
        mock = subprocess.Popen(
            [sys.executable, "-m", "agv_runtime", "mock-drive", "--profile", "cia402", "--interface", "remote",
             "--channel", url, "--seconds", "30", "--set", "drives.heartbeat_ms=100"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
        )
        procs.append(mock)
        line = mock.stdout.readline()
        assert "ready" in line, mock.stderr.read() if mock.poll() is not None else line
        yield url
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def test_controller_drives_a_mock_in_another_process(remote_mock):
    url = remote_mock
    cfg = load_config(None, ["can.interface=remote", f"can.channel={url}", "drives.heartbeat_ms=100"])

    async def body():
        ctl = DriveController(bus_settings(cfg.can), drive_settings(cfg.drives))
        try:
            await ctl.start()
            sup = asyncio.create_task(ctl.run())
            w = 50 * 2 * math.pi / 60

            def settled():
                fb = ctl.feedback()
                return (fb.left_rad_s == pytest.approx(w, rel=0.05) and fb.right_rad_s == pytest.approx(w, rel=0.05)
                        and fb.left_pos_rad > 0.5 and fb.right_pos_rad > 0.5)

            end = time.monotonic() + 15.0  # a deadline for a failing test; under load it takes longer
            while not settled() and time.monotonic() < end:
                ctl.command_wheels(w, w)
                await asyncio.sleep(0.05)  # the control period
            fb = ctl.feedback()
            assert ctl.healthy
            assert fb.left_rad_s == pytest.approx(50 * 2 * math.pi / 60, rel=0.05)
            assert fb.right_rad_s == pytest.approx(50 * 2 * math.pi / 60, rel=0.05)
            assert fb.left_pos_rad > 0.5 and fb.right_pos_rad > 0.5
            sup.cancel()
            await ctl.stop()
            assert ctl.state is DriveState.STOPPED
        finally:
            ctl.close()

    asyncio.run(asyncio.wait_for(body(), 40))
    # And the field engineer's bench test, as a process of its own.
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-m", "agv_runtime", "drive-jog", "--set", "can.interface=remote", "--set", f"can.channel={url}",
         "--set", "drives.heartbeat_ms=100", "--left", "20", "--right", "20", "--seconds", "0.5", "--json"],
        capture_output=True, text=True, timeout=30, env=env, cwd=REPO,
    )
    assert out.returncode == 0, out.stderr
    rows = [json.loads(x) for x in out.stdout.splitlines()]
    assert len(rows) >= 5 and rows[-1]["left_rpm"] == pytest.approx(20, abs=1.5) and rows[-1]["state"] == "enabled"
