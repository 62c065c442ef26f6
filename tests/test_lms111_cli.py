"""`agv lidar-dump` and `agv mock-lidar` (the CLI contract of issue 4), over TCP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import threading

import numpy as np
import pytest

from agv_runtime.cli import main
from agv_runtime.devtools.mock_lidar import MockLms111, fixed_profile

FAST = ["--set", "lidar.reply_timeout=0.5", "--set", "lidar.connect_timeout=0.5", "--set", "lidar.startup_timeout=2"]
KEYS = ["scan_counter", "telegram_counter", "device_time_us", "frequency_hz", "start_angle_rad", "angle_step_rad",
        "ranges", "intensities"]


class ThreadMock:
    """A mock LMS111 on its own event loop thread, so the CLI can run asyncio.run in the test thread."""

    def __init__(self, **kw):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.kw = kw

    def __enter__(self) -> MockLms111:
        self.thread.start()
        self.mock = asyncio.run_coroutine_threadsafe(self._make(), self.loop).result(5)
        return self.mock

    async def _make(self):
        return await MockLms111(**self.kw).start()

    def __exit__(self, *exc):
        asyncio.run_coroutine_threadsafe(self.mock.stop(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        self.loop.close()


@pytest.mark.parametrize("dialect", ["cola-a", "cola-b"])
def test_lidar_dump_json_lines(dialect, capsys):
    r = np.full(541, 2.5)
    r[10] = np.nan
    with ThreadMock(dialect=dialect, source=fixed_profile(r)) as mock:
        code = main(["lidar-dump", "--host", "127.0.0.1", "--port", str(mock.port), "--dialect", dialect,
                     "--count", "3", "--json", *FAST])
        assert code == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 3
    objs = [json.loads(line) for line in out]
    for o in objs:
        assert list(o) == KEYS
        assert o["frequency_hz"] == 50.0
        assert o["start_angle_rad"] == pytest.approx(math.radians(-135))
        assert o["angle_step_rad"] == pytest.approx(math.radians(0.5))
        assert len(o["ranges"]) == 541 and o["ranges"][10] is None and o["ranges"][11] == 2.5
        assert o["intensities"] is None
    # Consecutive scans as sent: the counter goes up by 1 per scan, or more where the mock (like
    # the scanner, whose mirror keeps turning) skipped scans on a loaded host.
    steps = [b["scan_counter"] - a["scan_counter"] for a, b in zip(objs, objs[1:])]
    assert all(step >= 1 for step in steps), steps
    assert [b["telegram_counter"] - a["telegram_counter"] for a, b in zip(objs, objs[1:])] == [1, 1]
    dev = [b["device_time_us"] - a["device_time_us"] for a, b in zip(objs, objs[1:])]
    assert dev == pytest.approx([20000 * k for k in steps], abs=2)  # whole 20 ms periods


def test_lidar_dump_text_and_config_mount(capsys):
    with ThreadMock(dialect="cola-a") as mock:
        code = main(["lidar-dump", "--port", str(mock.port), "--count", "1", *FAST, "--set", "lidar.mount_yaw=1.0",
                     "--set", "lidar.intensities=true"])
        assert code == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and "541 beams" in out[0]


def test_lidar_dump_unreachable_is_one_line_exit_2(capsys):
    with ThreadMock() as mock:
        port = mock.port
    code = main(["lidar-dump", "--host", "127.0.0.1", "--port", str(port), "--count", "1", *FAST])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert f"cannot reach 127.0.0.1:{port}" in err[0]


def test_lidar_dump_device_error_is_one_line_exit_2(capsys):
    with ThreadMock(dialect="cola-b") as mock:
        code = main(["lidar-dump", "--port", str(mock.port), "--dialect", "cola-a", "--count", "1", *FAST])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no reply to sMN SetAccessMode" in err[0]


def test_lidar_dump_bad_config_is_one_line_exit_2(capsys):
    code = main(["lidar-dump", "--port", "2111", "--set", "lidar.frequency=30"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "lidar.frequency" in err[0] and "25 or 50" in err[0]


def test_mock_lidar_process_serves_lidar_dump(repo_root, capsys):
    proc = subprocess.Popen(
        [sys.executable, "-m", "agv_runtime", "mock-lidar", "--port", "0", "--dialect", "cola-b", "--frequency", "25",
         "--resolution", "0.25", "--duration", "8"],
        cwd=repo_root, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = proc.stdout.readline()
        assert "mock LMS111 listening on 127.0.0.1:" in line and "cola-b, 25 Hz, 0.25 deg" in line, proc.stderr.read()
        port = int(line.split("127.0.0.1:")[1].split()[0])
        code = main(["lidar-dump", "--port", str(port), "--dialect", "cola-b", "--count", "2", "--json", *FAST,
                     "--set", "lidar.frequency=25", "--set", "lidar.resolution=0.25"])
        assert code == 0
        objs = [json.loads(s) for s in capsys.readouterr().out.splitlines()]
        assert len(objs) == 2 and all(len(o["ranges"]) == 1081 and o["frequency_hz"] == 25.0 for o in objs)
    finally:
        proc.terminate()
        proc.wait(5)


def test_mock_lidar_rejects_bad_frequency(capsys):
    assert main(["mock-lidar", "--frequency", "30"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "25 or 50" in err[0]
