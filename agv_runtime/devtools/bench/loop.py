"""`agv bench loop`: the live runtime's tick compute time, jitter and CPU with recorder and telemetry on.

Set-up (all on 127.0.0.1): the real :class:`~agv_runtime.runtime.app.RuntimeApp` with the MCAP
recorder (zstd, temp dir) and Zenoh telemetry (a subscriber session on ``agv/<id>/**`` in this
process); a mock LMS111 over TCP streaming 541-beam scans at 50 Hz, ray-cast on the hall map
at the runtime's own pose estimate (so scans match the map as the robot drives); the mock
drive on a python-can virtual bus. The robot drives back and forth across the hall (a new goal
over Zenoh whenever it arrives), so every tick runs the planner, safety and kinematics.

Two phases:

1. **real time** at ``--period`` (default 0.08 s) for ``--rt-seconds``: compute, jitter, scan
   age and CPU. CPU% is of one core over the measured wall time: the runtime = this process's
   CPU time minus the mock drive's own threads (its ticker and its python-can receiver), read
   per thread from /proc; the mock LMS111 (ray casting and CoLa A encoding) runs in a separate
   process, so neither its CPU nor its GIL holding is in the runtime's figures. The per-thread
   split of the runtime's CPU is reported too (``cpu_pct_by_thread``).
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
import multiprocessing
import os
import queue
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from agv_runtime.shipped import default_sim_config, shipped


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--period", type=float, default=0.08, help="real-time phase control period (s)")
    parser.add_argument("--rt-seconds", type=float, default=60.0, help="real-time phase length (s); 0 skips it")
    parser.add_argument("--ticks", type=int, default=10_000, help="accelerated phase ticks; 0 skips it")
    parser.add_argument("--fast-period", type=float, default=0.01, help="accelerated phase control period (s)")
    parser.add_argument("--vda5050", nargs="?", const="auto", metavar="HOST:PORT",
                        help="run the VDA 5050 interface too (default rates: state 1 Hz + events, visualization "
                             "10 Hz) against this MQTT broker; without a value a mosquitto is started on "
                             "127.0.0.1 (a free port) for the run")
    parser.add_argument("--can", choices=("virtual", "remote"), default="virtual",
                        help="virtual: the mock drive on an in-process python-can virtual bus (its threads' CPU "
                             "subtracted); remote: the mock drive in its own process behind a python-can-remote "
                             "server on 127.0.0.1, the runtime a remote-bus client")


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


def _peer_process(shared, port_out, result_out, stop, map_yaml: str, zport: int) -> None:
    """The bench's other side, in its own (spawned) process: the mock LMS111 streaming 541-beam
    scans at 50 Hz, ray-cast at the runtime's pose estimate (``shared.pose``, written by the
    bench's tick observer), and a Zenoh peer that counts what the runtime publishes on
    ``agv/bench/**`` and sends the next goal whenever ``shared.goal_req`` changes."""
    import zenoh

    from agv_runtime.devtools.mock_lidar import MockLms111
    from agv_runtime.devtools.sim.feed import LidarFeed
    from agv_runtime.devtools.sim.raycast import LidarModel
    from agv_runtime.devtools.sim.world import World
    from agv_runtime.planning.map_io import load_map
    from agv_runtime.types import Pose2D

    pose = shared["pose"]
    feed = LidarFeed(World(load_map(map_yaml)), LidarModel.lms111(0.5, 50.0, 0.01),
                     lambda t: Pose2D(pose[0], pose[1], pose[2]), seed=0)
    goals = [(2.0, 8.0), (22.0, 8.0)]
    received = [0]

    async def main() -> None:
        mock = MockLms111("127.0.0.1", 0, "cola-a", 50.0, 0.5, source=feed)
        await mock.start()
        port_out.put(mock.port)
        client = sub = None
        sent = 0
        while not stop.is_set():
            if client is None and shared["zenoh_up"].value:
                zc = zenoh.Config()
                zc.insert_json5("mode", '"peer"')
                zc.insert_json5("scouting/multicast/enabled", "false")
                zc.insert_json5("scouting/gossip/enabled", "false")
                zc.insert_json5("listen/endpoints", "[]")
                zc.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zport}"]))
                client = zenoh.open(zc)
                sub = client.declare_subscriber("agv/bench/**", lambda s: received.__setitem__(0, received[0] + 1))
            req = shared["goal_req"].value
            if client is not None and req != sent:
                sent = req
                g = goals[req % 2]
                client.put("agv/bench/cmd/goal", json.dumps({"x": g[0], "y": g[1]}))
            await asyncio.sleep(0.02)
        await mock.stop()
        if sub is not None:
            sub.undeclare()
        if client is not None:
            client.close()

    asyncio.run(main())
    result_out.put({"zenoh_samples_received": received[0]})


class _PeerProcess:
    """The mock LMS111 and a Zenoh peer in a separate process (multiprocessing, spawn)."""

    def __init__(self, map_yaml: Path, x: float, y: float, theta: float, zport: int):
        ctx = multiprocessing.get_context("spawn")
        self.shared = {"pose": ctx.Array("d", [x, y, theta], lock=False), "goal_req": ctx.Value("i", 0, lock=False),
                       "zenoh_up": ctx.Value("i", 0, lock=False)}
        self._port = ctx.Queue()
        self._result = ctx.Queue()
        self._stop = ctx.Event()
        self.proc = ctx.Process(target=_peer_process, args=(self.shared, self._port, self._result, self._stop,
                                                            str(map_yaml), zport), name="bench-peer", daemon=True)

    def start(self) -> int:
        """Starts the process; the mock LMS111's TCP port."""
        self.proc.start()
        try:
            return int(self._port.get(timeout=60))
        except queue.Empty:
            self.stop()
            raise RuntimeError("bench loop: the mock LMS111 process did not start") from None

    def set_pose(self, p) -> None:
        pose = self.shared["pose"]
        pose[0], pose[1], pose[2] = p.x, p.y, p.theta

    def zenoh_up(self) -> None:
        self.shared["zenoh_up"].value = 1

    def request_goal(self) -> None:
        self.shared["goal_req"].value += 1

    def stop(self) -> dict:
        """Stops the process; what it counted."""
        self._stop.set()
        res: dict = {}
        with contextlib.suppress(queue.Empty):
            res = self._result.get(timeout=10)
        self.proc.join(5)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(2)
        return res


def _thread_names() -> dict[int, str]:
    """native id -> Python thread name (threads Python did not start keep their OS name)."""
    return {t.native_id: t.name for t in threading.enumerate() if t.native_id}


def _threads_cpu() -> dict[int, tuple[str, float]]:
    """Every thread of this process: tid -> (name, CPU s)."""
    names = _thread_names()
    out = {}
    for entry in os.listdir("/proc/self/task"):
        tid = int(entry)
        name = names.get(tid)
        if name is None:
            try:
                with open(f"/proc/self/task/{tid}/comm") as f:
                    name = f.read().strip()
            except OSError:
                name = "?"
        out[tid] = (name, _thread_cpu(tid))
    return out


def _group(name: str) -> str:
    """Thread name -> the group reported in cpu_pct_by_thread."""
    if name == "MainThread":
        return "event loop (main thread)"
    if name.startswith("Notifier for bus"):
        return "python-can receiver (runtime bus)"
    if name.startswith("asyncio_") or name.startswith("ThreadPoolExecutor"):
        return "asyncio default executor (SDO)"
    if name.startswith("Thread-") and "pyo3" in name or name.startswith("rx-") or name.startswith("tx-") or name in ("?",):
        return "zenoh (native threads)"
    if name.startswith("paho-mqtt-client"):
        return VDA_NETWORK
    if name.startswith("vda5050-"):
        return VDA_PUBLISHER if name == "vda5050-publisher" else "vda5050 route checks"
    return name


VDA_NETWORK = "vda5050 MQTT network (paho thread)"
VDA_PUBLISHER = "vda5050 publisher"


def _start_remote_can(cfg, procs: list) -> str:
    """A python-can-remote server (virtual bus) and `agv mock-drive` on it, each in its own
    process; the websocket URL the runtime connects to."""
    import subprocess
    import sys

    from agv_runtime.devtools.loopback import free_port, wait_port
    from agv_runtime.devtools.sim.hil import _spawn_mock_drive

    port = free_port()
    procs.append(subprocess.Popen(
        [sys.executable, "-m", "can_remote", "-i", "virtual", "-c", f"bench-{uuid.uuid4().hex[:6]}",
         "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    if not wait_port(port, 10.0):
        raise RuntimeError(f"bench loop: python-can-remote server did not listen on 127.0.0.1:{port}")
    url = f"ws://127.0.0.1:{port}/"
    _spawn_mock_drive("remote", url, cfg, procs)
    return url


def _phase(period: float, ticks: int | None, seconds: float | None, log_dir: str, can_mode: str = "virtual",
           vda5050: tuple[str, int] | None = None) -> dict:
    import can

    from agv_runtime.config import load_config
    from agv_runtime.devtools.loopback import free_port
    from agv_runtime.devtools.mock_drive import MockDrive
    from agv_runtime.planning.map_io import load_map
    from agv_runtime.runtime.app import RuntimeApp

    map_yaml = shipped("scenarios/maps/hall.yaml")
    grid = load_map(map_yaml)
    zport = free_port()
    peer = _PeerProcess(map_yaml, 2.0, 8.0, 0.0, zport)
    port = peer.start()
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    cfg = load_config(default_sim_config(), [
        f"control.period={period}", "control.phase_lock=true", f"lidar.port={port}", f"can.channel={channel}",
        f"telemetry.zenoh.listen=[tcp/127.0.0.1:{zport}]", "telemetry.accept_commands=true",
        "telemetry.robot_id=bench", f"recorder.dir={log_dir}", "recorder.fsync=false",
        "mission.initial_pose=[2.0, 8.0, 0.0]", "mission.goal=[22.0, 8.0]",
        *([] if vda5050 is None else ["vda5050.enabled=true", f"vda5050.broker_host={vda5050[0]}",
                                      f"vda5050.broker_port={vda5050[1]}", "vda5050.serial_number=bench"])])
    procs: list = []
    drive = None
    if can_mode == "remote":
        from dataclasses import replace

        url = _start_remote_can(cfg, procs)
        cfg = replace(cfg, can=replace(cfg.can, interface="remote", channel=url))
    else:
        mock_bus = can.Bus(interface="virtual", channel=channel)
        drive = MockDrive.from_config(mock_bus, cfg.drives, own_bus=True).start()
    state: dict[str, Any] = {"measuring": False, "t0": 0.0, "driving_ticks": 0, "arrived_at": None}
    reports = []

    def mock_tids() -> list[int]:
        tids: list[int | None] = []
        if drive is None:
            return []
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
            peer.set_pose(out.pose.pose)
        if out.mode == "arrived":
            # The next goal on arrival (again after 1 s if it did not take).
            if state["arrived_at"] is None or rep.timing.woke - state["arrived_at"] > 1.0:
                state["arrived_at"] = rep.timing.woke
                peer.request_goal()
        else:
            state["arrived_at"] = None
        if state["measuring"]:
            reports.append((rep.timing.compute, rep.timing.jitter, rep.scan_age, rep.timing.overrun))
            if out.command.v > 0.0:
                state["driving_ticks"] += 1

    app = RuntimeApp(cfg, grid=grid, observer=observer, install_signals=False, env={})

    async def main() -> dict:
        loop = asyncio.get_running_loop()
        task = loop.create_task(app.run())
        while app.telemetry is None and not task.done():
            await asyncio.sleep(0.01)
        peer.zenoh_up()
        # Warm-up: wait until the robot drives, then measure.
        end = time.monotonic() + 20
        while time.monotonic() < end and not (app.last_output is not None and app.last_output.command.v > 0.2):
            await asyncio.sleep(0.05)
        if app.last_output is None or app.last_output.command.v <= 0.2:
            raise RuntimeError("bench loop: the robot never started driving")
        if app.vda5050 is not None:
            end = time.monotonic() + 10
            while time.monotonic() < end and not app.vda5050.transport.connected:
                await asyncio.sleep(0.05)
            if not app.vda5050.transport.connected:
                raise RuntimeError("bench loop: the VDA 5050 client did not connect to the broker")
        tids = set(mock_tids())
        threads0 = _threads_cpu()
        state.update(measuring=True, t0=time.monotonic())
        cpu0 = _process_cpu()
        vda0 = None if app.vda5050 is None else (app.vda5050.bridge.cost_s, app.vda5050.bridge.calls,
                                                   app.vda5050.transport.published)
        if ticks is not None:
            while len(reports) < ticks and not task.done():
                await asyncio.sleep(0.05)
        elif seconds is not None:
            await asyncio.sleep(seconds)
        state["measuring"] = False
        wall = time.monotonic() - state["t0"]
        cpu = _process_cpu() - cpu0
        threads1 = _threads_cpu()
        by_thread: dict[str, float] = {}
        mock_cpu = 0.0
        for tid, (name, c1) in threads1.items():
            used = c1 - threads0.get(tid, (name, 0.0))[1]
            if tid in tids:
                mock_cpu += used
                continue
            group = _group(name)
            by_thread[group] = by_thread.get(group, 0.0) + used
        recorder = app.recorder
        assert recorder is not None  # this bench runs with the recorder on
        rec_status = recorder.status
        vda = None
        if vda0 is not None:
            b = app.vda5050.bridge
            vda = {"loop_s": b.cost_s - vda0[0], "calls": b.calls - vda0[1],
                   "published": app.vda5050.transport.published - vda0[2],
                   "dropped_out": app.vda5050.transport.dropped_out}
        app.request_stop("bench done")
        await task
        return {"wall": wall, "cpu": cpu, "mock_cpu": mock_cpu, "recorder": rec_status, "by_thread": by_thread,
                "vda": vda}

    try:
        res = asyncio.run(main())
    finally:
        if drive is not None:
            drive.stop()
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(5)
            except Exception:
                p.kill()
                p.wait(5)
        peer_res = peer.stop()
    arr = np.array([(c, j, np.nan if a is None else a, o) for c, j, a, o in reports], dtype=float)
    n = ticks if ticks is not None else len(arr)
    arr = arr[:n]
    comp, jit, age = arr[:, 0] * 1e3, arr[:, 1] * 1e3, arr[:, 2] * 1e3
    age = age[np.isfinite(age)]

    def pct(a):
        return {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
                "max": round(float(a.max()), 3)}

    rs = res["recorder"]
    vda = None
    if res["vda"] is not None:
        v = res["vda"]
        threads = {k: round(100.0 * res["by_thread"].get(k, 0.0) / res["wall"], 3) for k in (VDA_NETWORK, VDA_PUBLISHER)}
        loop_pct = 100.0 * v["loop_s"] / res["wall"]
        vda = {"cpu_pct_total": round(loop_pct + sum(threads.values()), 3), "cpu_pct_threads": threads,
               "cpu_pct_loop_side": round(loop_pct, 3),
               "loop_side_us_per_tick": round(1e6 * v["loop_s"] / max(1, v["calls"]), 1),
               "messages_published": v["published"], "messages_per_s": round(v["published"] / res["wall"], 1),
               "dropped": v["dropped_out"]}
    out = {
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
        "cpu_pct_mock_drive": round(100.0 * res["mock_cpu"] / res["wall"], 2),
        "cpu_pct_by_thread": {k: round(100.0 * v / res["wall"], 2)
                              for k, v in sorted(res["by_thread"].items(), key=lambda kv: -kv[1])},
        "recorder_messages": rs.messages,
        "recorder_dropped": rs.dropped,
        "zenoh_samples_received": peer_res.get("zenoh_samples_received"),
    }
    if vda is not None:
        out["vda5050"] = vda
    return out


def _broker(spec: str | None, directory: str, procs: list) -> tuple[str, int] | None:
    """The broker of --vda5050: (host, port) as given, or a mosquitto started here ("auto")."""
    if spec is None:
        return None
    from agv_runtime.cli import CliError

    if spec != "auto":
        host, sep, port_text = spec.rpartition(":")
        if not sep or not host or not port_text.isdigit():
            raise CliError(f"--vda5050: expected HOST:PORT, got {spec!r}")
        return host, int(port_text)
    import getpass
    import shutil
    import subprocess

    from agv_runtime.devtools.loopback import free_port, wait_port

    exe = shutil.which("mosquitto") or next((p for p in ("/usr/sbin/mosquitto",) if os.path.exists(p)), None)
    if exe is None:
        raise CliError("--vda5050 without HOST:PORT starts mosquitto, which is not installed (apt-get install mosquitto)")
    port = free_port()
    conf = Path(directory) / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\npersistence false\nallow_anonymous true\nuser {getpass.getuser()}\n")
    procs.append(subprocess.Popen([exe, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    if not wait_port(port, 10.0):
        raise CliError(f"mosquitto did not listen on 127.0.0.1:{port}")
    return "127.0.0.1", port


def run(args: argparse.Namespace) -> dict:
    out: dict = {"beams": 541, "scan_hz": 50, "can": args.can, "vda5050": args.vda5050 is not None}
    procs: list = []
    with tempfile.TemporaryDirectory() as d:
        try:
            broker = _broker(getattr(args, "vda5050", None), d, procs)
            if args.rt_seconds > 0:
                out["realtime"] = _phase(args.period, None, args.rt_seconds, os.path.join(d, "rt"), args.can, broker)
            if args.ticks > 0:
                out["accelerated"] = _phase(args.fast_period, args.ticks, None, os.path.join(d, "fast"), args.can,
                                            broker)
        finally:
            for p in procs:
                p.terminate()
                p.wait(5)
    targets = {}
    for name in ("realtime", "accelerated"):
        if name in out:
            targets[f"{name}_compute_p99_le_2ms"] = out[name]["compute_ms"]["p99"] <= 2.0
            targets[f"{name}_jitter_p99_le_2ms"] = out[name]["jitter_ms"]["p99"] <= 2.0
    if "realtime" in out:
        targets["realtime_cpu_le_10pct"] = out["realtime"]["cpu_pct_runtime"] <= 10.0
        if "vda5050" in out["realtime"]:
            targets["realtime_vda5050_cpu_le_1pct"] = out["realtime"]["vda5050"]["cpu_pct_total"] <= 1.0
    out["targets_met"] = targets
    return out
