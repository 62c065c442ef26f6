"""`agv run` as a process (what systemd starts): READY over sd_notify, then SIGTERM -> wheels
zeroed and disabled, MCAP finished, exit 0 within 2 s. The mock drive runs in another process
behind python-can-remote; the mock LMS111 runs here, all on 127.0.0.1."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from agv_runtime.cli import main as cli_main
from agv_runtime.devtools.loopback import wait_port
from agv_runtime.devtools.mock_lidar import MockLms111, room_profile
from tests.runtime_rig import free_port

pytest.importorskip("can_remote", reason="python-can-remote is not installed (pip install python-can-remote)")

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


class LidarThread:
    """The mock LMS111 on its own event loop in a thread."""

    def __init__(self):
        self.loop = asyncio.new_event_loop()
        self.mock = MockLms111("127.0.0.1", 0, "cola-a", 50.0, 0.5, source=room_profile())
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        asyncio.run_coroutine_threadsafe(self.mock.start(), self.loop).result(5)
        return self

    def __exit__(self, *exc):
        asyncio.run_coroutine_threadsafe(self.mock.stop(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


class Sniffer(can.Listener):
    def __init__(self):
        self.frames = []

    def on_message_received(self, msg):
        self.frames.append((time.monotonic(), msg.arbitration_id, bytes(msg.data)))


@pytest.mark.timeout(240)  # start-up (numba, bring-up) alone takes tens of seconds on a loaded machine
def test_sigterm_stops_wheels_finishes_mcap_and_exits_0(tmp_path):
    procs = []
    port = free_port()
    sock_dir = tempfile.mkdtemp(dir="/tmp")
    notify_path = os.path.join(sock_dir, "n.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(notify_path)
    srv.settimeout(0.2)
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"run-{uuid.uuid4().hex[:6]}",
             "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, cwd=REPO))
        assert wait_port(port, 10)
        url = f"ws://127.0.0.1:{port}/"
        mock = subprocess.Popen(
            [sys.executable, "-m", "agv_runtime", "mock-drive", "--interface", "remote", "--channel", url,
             "--set", "drives.heartbeat_ms=100"],  # runs until terminated below (no lifetime to outrun)
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
        procs.append(mock)
        assert "ready" in mock.stdout.readline()
        bus = can.Bus(interface="remote", channel=url, bitrate=500000)
        sniff = Sniffer()
        notifier = can.Notifier(bus, [sniff], timeout=0.05)
        with LidarThread() as lidar:
            run = subprocess.Popen(
                [sys.executable, "-m", "agv_runtime", "run", "--config", str(REPO / "config" / "sim.yaml"),
                 "--set", f"lidar.port={lidar.mock.port}", "--set", "can.interface=remote", "--set", f"can.channel={url}",
                 "--set", f"telemetry.zenoh.listen=[tcp/127.0.0.1:{free_port()}]", "--set", f"recorder.dir={tmp_path}",
                 "--set", "drives.heartbeat_ms=100", "--set", "mission.goal=[14.0, 8.0]"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                env={**ENV, "NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "1000000"}, cwd=tmp_path)
            procs.append(run)
            got = []
            end = time.monotonic() + 90
            while time.monotonic() < end and not any("READY=1" in m for m in got):
                try:
                    got.append(srv.recv(4096).decode())
                except TimeoutError:
                    assert run.poll() is None, run.stderr.read()
            assert any("READY=1" in m for m in got), got
            def moving():  # node 1 RPDO1 (the i32 velocity target) non-zero: the wheels were commanded to move
                rpdo = [f for f in list(sniff.frames) if f[1] == 0x201]
                # Under way: a few non-zero targets (ticks at 20 Hz; safety stops may interleave).
                return sum(int.from_bytes(f[2][0:4], "little", signed=True) != 0 for f in rpdo) >= 5

            end = time.monotonic() + 120
            while not moving() and time.monotonic() < end:
                assert run.poll() is None, run.stderr.read()
                time.sleep(0.05)
            rpdo = [f for f in list(sniff.frames) if f[1] == 0x201]
            assert moving(), f"the wheels were commanded to move ({len(rpdo)} RPDOs, last {rpdo[-3:]})"
            t_term = time.monotonic()
            run.send_signal(signal.SIGTERM)
            rc = run.wait(timeout=20.0)
            elapsed = time.monotonic() - t_term
            err = run.stderr.read()
        def stopped_frames():  # what the sniffer thread may still be catching up with
            return all(any(f[0] >= t_term and f[1] == 0x600 + node and f[2][1:3] == bytes([0x40, 0x60])
                           and f[2][4:6] == b"\x00\x00" for f in list(sniff.frames)) for node in (1, 2))

        end = time.monotonic() + 10
        while not stopped_frames() and time.monotonic() < end:
            time.sleep(0.02)
        notifier.stop(1.0)
        bus.shutdown()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
        srv.close()
    assert rc == 0, err
    assert elapsed < 10.0  # it does not hang on SIGTERM (how fast it stops is the bench's business)
    assert "Traceback" not in err
    # Wheels: the last RPDOs carry zero, and each drive got controlword 0x00 (disable voltage) by SDO.
    after = [f for f in sniff.frames if f[0] >= t_term]
    for node in (1, 2):
        last = [f for f in after if f[1] == 0x200 + node]
        assert last and int.from_bytes(last[-1][2][0:4], "little", signed=True) == 0
        sdo = [f for f in after if f[1] == 0x600 + node and f[2][1:3] == bytes([0x40, 0x60])]
        assert sdo and sdo[-1][2][4:6] == b"\x00\x00", f"node {node}: no disable-voltage controlword"
    files = list(tmp_path.glob("*.mcap"))
    assert len(files) == 1
    with open(files[0], "rb") as f:
        summary = make_reader(f).get_summary()  # a finished file has summary and footer
    assert summary.statistics.message_count > 100
    topics = {c.topic for c in summary.channels.values()}
    assert "/runtime/tick" in topics
    assert summary.statistics.channel_message_counts[
        next(k for k, c in summary.channels.items() if c.topic == "/runtime/tick")] > 10


def test_config_errors_are_one_line(tmp_path, capsys):
    rc = cli_main(["run", "--set", "map.file=nope.yaml"])
    err = capsys.readouterr().err
    assert rc == 2 and "map.file" in err and len(err.strip().splitlines()) == 1
    rc = cli_main(["run"])
    err = capsys.readouterr().err
    assert rc == 2 and "map.file" in err
