"""`agv bench loop`: the live runtime's tick compute time, jitter and CPU with recorder and telemetry on.

Set-up (all on 127.0.0.1): the real :class:`~agv_runtime.runtime.app.RuntimeApp` with the MCAP
recorder (zstd, temp dir) and Zenoh telemetry (a subscriber session on ``agv/<id>/**`` in this
process); a mock LMS111 over TCP streaming 541-beam scans at 50 Hz, ray-cast on the hall map
at the runtime's own pose estimate (so scans match the map as the robot drives); the mock
drive on a python-can virtual bus. The robot drives back and forth across the hall (a new goal
over Zenoh whenever it arrives), so every tick runs the planner, safety and kinematics.

Two phases:

1. **real time** at ``--period`` (default 0.08 s) for ``--rt-seconds``: compute, jitter, scan
   age and CPU. CPU% is of one core: the process's CPU time minus the mock devices' own threads
   (mock LiDAR thread, mock drive ticker and receiver), read from /proc per thread.
2. **accelerated**: ``--ticks`` (default 10 000) ticks at ``--fast-period`` (default 0.01 s,
   i.e. faster than real time; scans still arrive at 50 Hz, so several ticks share one scan):
   compute and jitter over the 10 000 ticks.

Compute = from wake-up to the end of the tick, recording and publishing included; jitter =
wake-up minus deadline. Targets (issue 6): p99 compute <= 2 ms, p99 jitter <= 2 ms, CPU <= 10 %
of one core at T = 80 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--period", type=float, default=0.08, help="real-time phase control period (s)")
    parser.add_argument("--rt-seconds", type=float, default=60.0, help="real-time phase length (s); 0 skips it")
    parser.add_argument("--ticks", type=int, default=10_000, help="accelerated phase ticks; 0 skips it")
    parser.add_argument("--fast-period", type=float, default=0.01, help="accelerated phase control period (s)")


_CLK = os.sysconf("SC_CLK_TCK")


def _thread_cpu(tid: int) -> float:
    """CPU seconds (user + system) of one thread of this process."""
    try:
        with open(f"/proc/self/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _CLK
    except (OSError, IndexError, ValueError):
        return 0.0


def _process_cpu() -> float:
    t = os.times()
    return t.user + t.system


class _LidarThread:
    """The mock LMS111 on its own event loop thread, so its ray casting is not the runtime's CPU."""

    def __init__(self, source):
        from tools.mock_lidar import MockLms111

        self.loop = asyncio.new_event_loop()
        self.mock = MockLms111("127.0.0.1", 0, "cola-a", 50.0, 0.5, source=source)
        self.thread = threading.Thread(target=self.loop.run_forever, name="bench-mock-lidar", daemon=True)

    def start(self) -> int:
        self.thread.start()
        asyncio.run_coroutine_threadsafe(self.mock.start(), self.loop).result(5)
        return self.mock.port

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(self.mock.stop(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


def _phase(period: float, ticks: int | None, seconds: float | None, log_dir: str) -> dict:
    import can
    import zenoh

    from agv_runtime.config import load_config
    from agv_runtime.planning.map_io import load_map
    from agv_runtime.runtime.app import RuntimeApp
    from agv_runtime.types import Pose2D
    from tools.mock_drive import MockDrive
    from tools.sim.feed import LidarFeed
    from tools.sim.hil import free_port
    from tools.sim.raycast import LidarModel
    from tools.sim.world import World

    grid = load_map(REPO / "config" / "scenarios" / "maps" / "hall.yaml")
    pose = {"p": Pose2D(2.0, 8.0, 0.0)}
    feed = LidarFeed(World(grid), LidarModel.lms111(0.5, 50.0, 0.01), lambda t: pose["p"], seed=0)
    lidar = _LidarThread(feed)
    port = lidar.start()
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    zport = free_port()
    cfg = load_config(REPO / "config" / "sim.yaml", [
        f"control.period={period}", "control.phase_lock=true", f"lidar.port={port}", f"can.channel={channel}",
        f"telemetry.zenoh.listen=[tcp/127.0.0.1:{zport}]", "telemetry.accept_commands=true",
        "telemetry.robot_id=bench", f"recorder.dir={log_dir}", "recorder.fsync=false",
        "mission.initial_pose=[2.0, 8.0, 0.0]", "mission.goal=[22.0, 8.0]"])
    mock_bus = can.Bus(interface="virtual", channel=channel)
    drive = MockDrive.from_config(mock_bus, cfg.drives, own_bus=True).start()
    zc = zenoh.Config()
    zc.insert_json5("mode", '"peer"')
    zc.insert_json5("scouting/multicast/enabled", "false")
    zc.insert_json5("scouting/gossip/enabled", "false")
    zc.insert_json5("listen/endpoints", "[]")
    zc.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zport}"]))
    client = zenoh.open(zc)
    received = {"n": 0}
    sub = client.declare_subscriber("agv/bench/**", lambda s: received.__setitem__("n", received["n"] + 1))
    goals = [(2.0, 8.0), (22.0, 8.0)]
    state = {"goal": 0, "measuring": False, "cpu0": 0.0, "mock0": 0.0, "t0": 0.0, "driving_ticks": 0}
    reports = []

    def mock_tids() -> list[int]:
        tids = [lidar.thread.native_id]
        if drive._thread is not None:
            tids.append(drive._thread.native_id)
        notifier = drive._notifier
        for r in getattr(notifier, "_readers", []):
            if isinstance(r, threading.Thread):
                tids.append(r.native_id)
        return [t for t in tids if t]

    def observer(rep) -> None:
        out = rep.output
        if out.pose is not None:
            pose["p"] = out.pose.pose
        if out.mode == "arrived":
            g = goals[state["goal"] % 2]
            state["goal"] += 1
            client.put("agv/bench/cmd/goal", json.dumps({"x": g[0], "y": g[1]}))
        if state["measuring"]:
            reports.append((rep.timing.compute, rep.timing.jitter, rep.scan_age, rep.timing.overrun))
            if out.command.v > 0.0:
                state["driving_ticks"] += 1

    app = RuntimeApp(cfg, grid=grid, observer=observer, install_signals=False, env={})

    async def main() -> dict:
        loop = asyncio.get_running_loop()
        task = loop.create_task(app.run())
        # Warm-up: wait until the robot drives, then measure.
        end = time.monotonic() + 20
        while time.monotonic() < end and not (app.last_output is not None and app.last_output.command.v > 0.2):
            await asyncio.sleep(0.05)
        if app.last_output is None or app.last_output.command.v <= 0.2:
            raise RuntimeError("bench loop: the robot never started driving")
        tids = mock_tids()
        state.update(measuring=True, cpu0=_process_cpu(), mock0=sum(_thread_cpu(t) for t in tids), t0=time.monotonic())
        if ticks is not None:
            while len(reports) < ticks and not task.done():
                await asyncio.sleep(0.05)
        else:
            await asyncio.sleep(seconds)
        state["measuring"] = False
        wall = time.monotonic() - state["t0"]
        cpu = _process_cpu() - state["cpu0"]
        mock_cpu = sum(_thread_cpu(t) for t in tids) - state["mock0"]
        rec_status = app.recorder.status
        app.request_stop("bench done")
        await task
        return {"wall": wall, "cpu": cpu, "mock_cpu": mock_cpu, "recorder": rec_status}

    try:
        res = asyncio.run(main())
    finally:
        sub.undeclare()
        client.close()
        drive.stop()
        lidar.stop()
    arr = np.array([(c, j, np.nan if a is None else a, o) for c, j, a, o in reports], dtype=float)
    n = ticks if ticks is not None else len(arr)
    arr = arr[:n]
    comp, jit, age = arr[:, 0] * 1e3, arr[:, 1] * 1e3, arr[:, 2] * 1e3
    age = age[np.isfinite(age)]

    def pct(a):
        return {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
                "max": round(float(a.max()), 3)}

    rs = res["recorder"]
    return {
        "period_s": period,
        "ticks": int(len(arr)),
        "wall_s": round(res["wall"], 2),
        "compute_ms": pct(comp),
        "jitter_ms": pct(jit),
        "scan_age_ms": pct(age),
        "overruns": int(arr[:, 3].sum()),
        "driving_ticks": int(state["driving_ticks"]),
        "cpu_pct_process": round(100.0 * res["cpu"] / res["wall"], 2),
        "cpu_pct_runtime": round(100.0 * (res["cpu"] - res["mock_cpu"]) / res["wall"], 2),
        "recorder_messages": rs.messages,
        "recorder_dropped": rs.dropped,
        "zenoh_samples_received": received["n"],
    }


def run(args: argparse.Namespace) -> dict:
    out: dict = {"beams": 541, "scan_hz": 50}
    with tempfile.TemporaryDirectory() as d:
        if args.rt_seconds > 0:
            out["realtime"] = _phase(args.period, None, args.rt_seconds, os.path.join(d, "rt"))
        if args.ticks > 0:
            out["accelerated"] = _phase(args.fast_period, args.ticks, None, os.path.join(d, "fast"))
    targets = {}
    for name in ("realtime", "accelerated"):
        if name in out:
            targets[f"{name}_compute_p99_le_2ms"] = out[name]["compute_ms"]["p99"] <= 2.0
            targets[f"{name}_jitter_p99_le_2ms"] = out[name]["jitter_ms"]["p99"] <= 2.0
    if "realtime" in out:
        targets["realtime_cpu_le_10pct"] = out["realtime"]["cpu_pct_runtime"] <= 10.0
    out["targets_met"] = targets
    return out
