"""`agv bench soak --minutes N [--json]`: what hours of running do to the unmodified service.

Set-up, every part its own process, all on 127.0.0.1:

* ``python -m can_remote`` (a python-can-remote server on a virtual bus) and ``agv mock-drive``
  on it (the two CiA 402 wheel drives of the config);
* ``agv mock-lidar`` (541 beams at 50 Hz, CoLa A, its built-in rectangular room);
* ``agv run --config sim.yaml`` itself: the service as systemd starts it, only addresses, the log
  folder, ``control.period`` (0.08 s, phase lock on, as the real AGV) and a shortened
  ``recorder.max_file_seconds`` set on the command line (so the run crosses >= 2 rotations);
* in this process a Zenoh client (the operator tools' connection, ``agv goal``'s sender) that
  drives the robot back and forth between two goals (the next one on each arrival) and listens
  to the runtime's ``state`` (every tick: the previous tick's compute time) and ``diagnostics``
  (1 Hz: recorder status and queue depth).

Every ``--sample-seconds`` (10) it samples the ``agv run`` process from /proc: RSS, CPU time,
threads, open file descriptors; the p99 of the tick compute times published since the previous
sample; the recorder's queue depth; the log folder's size (bytes/s written) and file count.

Targets (printed with the figures; the first rotation is the warm-up, the fit starts there):
RSS flat within 5 MB per hour (least-squares slope), threads and descriptors no higher at the
end than at the first rotation, CPU <= 10 % of one core (as `agv bench loop` at T = 80 ms), at
least two rotations; the log rate (MB per hour) is stated.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Optional

import numpy as np

from agv_runtime.cli import CliError
from agv_runtime.shipped import default_sim_config

GOALS = ((2.0, 8.0), (22.0, 8.0))  # the hall map: back and forth along its free middle
ROBOT_ID = "soak"
_CLK = os.sysconf("SC_CLK_TCK")
_PAGE = os.sysconf("SC_PAGE_SIZE")

TARGET_RSS_SLOPE_MB_H = 5.0
TARGET_CPU_PCT = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=30.0, help="length of the measured run (min)")
    parser.add_argument("--sample-seconds", type=float, default=10.0, help="sampling period (s)")
    parser.add_argument("--rotate-seconds", type=float, default=None,
                        help="recorder.max_file_seconds for the run (default: a quarter of the run, 20..600 s)")
    parser.add_argument("--period", type=float, default=0.08, help="control.period of the service (s)")
    parser.add_argument("--config", default=None, help="service config (default: the shipped sim.yaml)")
    parser.add_argument("--keep-logs", metavar="DIR", default=None,
                        help="write the service's MCAP logs and stderr here and keep them (default: a temp dir)")


# ----------------------------------------------------------------------------- /proc
def proc_sample(pid: int) -> dict:
    """RSS (bytes), CPU time (s, user + system), threads and open descriptors of ``pid``."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / _CLK
    threads = int(fields[17])
    with open(f"/proc/{pid}/statm") as f:
        rss = int(f.read().split()[1]) * _PAGE
    fds = len(os.listdir(f"/proc/{pid}/fd"))
    return {"rss": rss, "cpu_s": cpu, "threads": threads, "fds": fds}


def folder_bytes(directory: Path) -> tuple[int, int]:
    """(total size, count) of the MCAP files in ``directory``."""
    total = n = 0
    with contextlib.suppress(FileNotFoundError), os.scandir(directory) as it:
        for e in it:
            if e.name.endswith(".mcap"):
                with contextlib.suppress(FileNotFoundError):
                    total += e.stat().st_size
                    n += 1
    return total, n


# ----------------------------------------------------------------------------- processes
class _Procs:
    """Child processes, stopped in reverse order (SIGTERM, then SIGKILL after 5 s)."""

    def __init__(self) -> None:
        self.items: list[subprocess.Popen] = []

    def add(self, p: subprocess.Popen) -> subprocess.Popen:
        self.items.append(p)
        return p

    def stop(self) -> None:
        for p in reversed(self.items):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(5)


def _start_mock_lidar(procs: _Procs) -> int:
    p = procs.add(subprocess.Popen([sys.executable, "-m", "agv_runtime", "mock-lidar", "--port", "0",
                                    "--frequency", "50", "--resolution", "0.5"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    assert p.stdout is not None and p.stderr is not None  # both piped above
    line = p.stdout.readline()
    try:
        return int(line.split("127.0.0.1:", 1)[1].split()[0])
    except (IndexError, ValueError):
        err = p.stderr.read() if p.poll() is not None else line
        raise CliError(f"agv mock-lidar did not start: {err.strip()[:300]}") from None


def _start_can(cfg, procs: _Procs) -> str:
    from agv_runtime.devtools.loopback import free_port, wait_port
    from agv_runtime.devtools.sim.hil import HilError, _spawn_mock_drive

    port = free_port()
    procs.add(subprocess.Popen([sys.executable, "-m", "can_remote", "-i", "virtual", "-c",
                                f"soak-{uuid.uuid4().hex[:6]}", "-H", "127.0.0.1", "-p", str(port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    if not wait_port(port, 10.0):
        raise CliError(f"python-can-remote did not listen on 127.0.0.1:{port}")
    url = f"ws://127.0.0.1:{port}/"
    try:
        _spawn_mock_drive("remote", url, cfg, procs.items)
    except HilError as exc:
        raise CliError(str(exc)) from None
    return url


class _Listener:
    """The runtime's state and diagnostics, as they arrive (Zenoh callback threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.compute_ms: list[float] = []
        self.mode: Optional[str] = None
        self.states = 0
        self.diagnostics: Optional[dict] = None
        self.subscribers: list = []  # kept: a dropped subscriber stops receiving

    def on_state(self, sample) -> None:
        try:
            body = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        c = (body.get("loop") or {}).get("compute_ms")
        with self.lock:
            self.states += 1
            self.mode = body.get("mode")
            if isinstance(c, (int, float)) and math.isfinite(c):
                self.compute_ms.append(float(c))

    def on_diagnostics(self, sample) -> None:
        with contextlib.suppress(ValueError):
            body = json.loads(sample.payload.to_bytes())
            with self.lock:
                self.diagnostics = body

    def take_compute(self) -> list[float]:
        with self.lock:
            out, self.compute_ms = self.compute_ms, []
        return out


# ----------------------------------------------------------------------------- the run
def run(args: argparse.Namespace) -> dict:
    from agv_runtime.config import load_config
    from agv_runtime.devtools.loopback import free_port

    if not args.minutes > 0 or not args.sample_seconds > 0 or not args.period > 0:
        raise CliError("--minutes, --sample-seconds and --period must be > 0")
    duration = args.minutes * 60.0
    rotate = args.rotate_seconds if args.rotate_seconds is not None else min(600.0, max(20.0, duration / 4.0))
    config = args.config or str(default_sim_config())
    cfg = load_config(config)
    tmp = None
    if args.keep_logs:
        out_dir = Path(args.keep_logs)
        out_dir.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="agv-soak-")
        out_dir = Path(tmp)
    log_dir = out_dir / "logs"
    procs = _Procs()
    session = None
    try:
        url = _start_can(cfg, procs)
        lidar_port = _start_mock_lidar(procs)
        zport = free_port()
        sets = ["lidar.host=127.0.0.1", f"lidar.port={lidar_port}", "lidar.frequency=50", "lidar.resolution=0.5",
                "can.interface=remote", f"can.channel={url}", f"control.period={args.period}",
                "control.phase_lock=true", f"telemetry.zenoh.listen=[tcp/127.0.0.1:{zport}]",
                "telemetry.zenoh.connect=[]", "telemetry.accept_commands=true", f"telemetry.robot_id={ROBOT_ID}",
                f"recorder.dir={log_dir}", f"recorder.max_file_seconds={rotate}",
                f"mission.initial_pose=[{GOALS[0][0]}, {GOALS[0][1]}, 0.0]",
                f"mission.goal=[{GOALS[1][0]}, {GOALS[1][1]}]"]
        cmd = [sys.executable, "-m", "agv_runtime", "run", "--config", config]
        for s in sets:
            cmd += ["--set", s]
        stderr_path = out_dir / "agv-run.stderr"
        err_file = open(stderr_path, "w")
        service = procs.add(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_file))
        listener = _Listener()
        session, goals_sent = _connect(zport, service, stderr_path, listener)
        result = _measure(service, listener, session, log_dir, duration, args.sample_seconds, goals_sent)
        service.terminate()
        try:
            result["exit_code"] = service.wait(10)
        except subprocess.TimeoutExpired:
            result["exit_code"] = None
        err_file.close()
        lines = stderr_path.read_text(errors="replace").splitlines()
        result["service_warnings"] = sum(1 for ln in lines if " WARNING " in ln)
        result["service_errors"] = sum(1 for ln in lines if " ERROR " in ln or "Traceback" in ln)
    finally:
        if session is not None:
            with contextlib.suppress(Exception):
                session.close()
        procs.stop()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    result.update(period_s=args.period, rotate_seconds=rotate, minutes=args.minutes, config=config,
                  logs=None if tmp is not None else str(log_dir))
    return _analyse(result, rotate)


def _connect(zport: int, service: subprocess.Popen, stderr_path: Path, listener: _Listener):
    """The Zenoh client, once the service listens and publishes state; waits for driving."""
    from agv_runtime.devtools.loopback import wait_port
    from agv_runtime.devtools.monitor import connection

    deadline = time.monotonic() + 90.0
    while not wait_port(zport, 0.5):
        _check_alive(service, stderr_path)
        if time.monotonic() > deadline:
            raise CliError("agv run never listened on Zenoh")
    import zenoh

    session = zenoh.open(connection.client_config([f"tcp/127.0.0.1:{zport}"]))
    listener.subscribers = [session.declare_subscriber(f"agv/{ROBOT_ID}/state", listener.on_state),
                            session.declare_subscriber(f"agv/{ROBOT_ID}/diagnostics", listener.on_diagnostics)]
    while listener.mode != "driving":
        _check_alive(service, stderr_path)
        if time.monotonic() > deadline:
            raise CliError(f"the robot never started driving (mode {listener.mode}); "
                               f"see {stderr_path}")
        time.sleep(0.1)
    return session, 1


def _check_alive(service: subprocess.Popen, stderr_path: Path) -> None:
    if service.poll() is not None:
        tail = stderr_path.read_text(errors="replace").strip().splitlines()[-5:]
        raise CliError(f"agv run exited with code {service.returncode}: " + " | ".join(tail))


def _measure(service, listener: _Listener, session, log_dir: Path, duration: float, every: float,
             goals_sent: int) -> dict:
    from agv_runtime.devtools.monitor.remote import goal_payload, send_command

    pid = service.pid
    t0 = time.monotonic()
    prev = proc_sample(pid)
    prev_t = t0
    prev_bytes, _ = folder_bytes(log_dir)
    listener.take_compute()
    samples = []
    arrivals = 0
    refused = 0
    next_goal = 0  # GOALS index of the next goal to send on arrival (the first goal is mission.goal)
    last_goal_at = -math.inf
    next_sample = t0 + every
    while True:
        now = time.monotonic()
        if service.poll() is not None:
            raise CliError(f"agv run exited with code {service.returncode} during the run")
        # On arrival the next goal (again after 2 s if the state still says arrived).
        if listener.mode == "arrived" and now - last_goal_at > 2.0:
            last_goal_at = now
            out = send_command(session, ROBOT_ID, "goal", goal_payload(*GOALS[next_goal]), timeout=3.0)
            if out.status == "accepted":
                arrivals += 1
                goals_sent += 1
                next_goal = 1 - next_goal
            else:
                refused += 1
        if now >= next_sample:
            cur = proc_sample(pid)
            size, files = folder_bytes(log_dir)
            comp = listener.take_compute()
            with listener.lock:
                diag = listener.diagnostics or {}
            rec = diag.get("recorder") or {}
            loop = (diag.get("loop") or {}).get("compute_ms") or {}
            dt = now - prev_t
            samples.append({
                "t_s": round(now - t0, 2),
                "rss_mb": round(cur["rss"] / 1e6, 3),
                "cpu_pct": round(100.0 * (cur["cpu_s"] - prev["cpu_s"]) / dt, 2),
                "threads": cur["threads"],
                "fds": cur["fds"],
                "compute_p99_ms": round(float(np.percentile(comp, 99)), 3) if comp else None,
                "compute_ticks": len(comp),
                "diag_compute_p99_ms": None if loop.get("p99") is None else round(loop["p99"], 3),
                "recorder_queued": rec.get("queued"),
                "recorder_state": rec.get("state"),
                "recorder_dropped": rec.get("dropped"),
                "bytes_per_s": round((size - prev_bytes) / dt, 1) if size >= prev_bytes else None,
                "log_bytes": size,
                "log_files": files,
                "arrivals": arrivals,
                "load_1min": round(os.getloadavg()[0], 2),
            })
            prev, prev_t, prev_bytes = cur, now, size
            next_sample += every
            if now - t0 >= duration - 1e-6:
                break
        time.sleep(0.05)
    return {"samples": samples, "arrivals": arrivals, "goals_sent": goals_sent, "goals_refused": refused,
            "wall_s": round(time.monotonic() - t0, 1)}


def _analyse(result: dict, rotate: float) -> dict:
    samples = result["samples"]
    files = np.array([s["log_files"] for s in samples])
    first_rot = next((s["t_s"] for s in samples if s["log_files"] >= 2), None)
    after = [s for s in samples if first_rot is not None and s["t_s"] >= first_rot]
    rss_slope = None
    if len(after) >= 3 and after[-1]["t_s"] > after[0]["t_s"]:
        th = np.array([s["t_s"] for s in after]) / 3600.0
        rss_slope = float(np.polyfit(th, [s["rss_mb"] for s in after], 1)[0])
    cpu = [s["cpu_pct"] for s in after] or [s["cpu_pct"] for s in samples]
    p99 = [s["compute_p99_ms"] for s in samples if s["compute_p99_ms"] is not None]
    queued = [s["recorder_queued"] for s in samples if s["recorder_queued"] is not None]
    rates = [s["bytes_per_s"] for s in samples if s["bytes_per_s"] is not None]
    rotations = int(files.max() - 1) if len(files) else 0
    base = after[0] if after else (samples[0] if samples else None)
    last = samples[-1] if samples else None
    mb_h = None if not rates else float(np.mean(rates)) * 3600.0 / 1e6
    summary = {
        "samples": len(samples),
        "first_rotation_s": first_rot,
        "rotations": rotations,
        "rss_mb": {"first": samples[0]["rss_mb"] if samples else None,
                   "at_first_rotation": None if base is None else base["rss_mb"],
                   "last": None if last is None else last["rss_mb"],
                   "slope_mb_per_h_after_first_rotation": None if rss_slope is None else round(rss_slope, 3)},
        "threads": {"at_first_rotation": None if base is None else base["threads"],
                    "last": None if last is None else last["threads"],
                    "min": min(s["threads"] for s in samples) if samples else None,
                    "max": max(s["threads"] for s in samples) if samples else None},
        "fds": {"at_first_rotation": None if base is None else base["fds"],
                "last": None if last is None else last["fds"],
                "min": min(s["fds"] for s in samples) if samples else None,
                "max": max(s["fds"] for s in samples) if samples else None},
        "cpu_pct": {"mean": round(float(np.mean(cpu)), 2) if cpu else None,
                    "max": round(float(np.max(cpu)), 2) if cpu else None},
        "compute_p99_ms": {"median": round(float(np.median(p99)), 3) if p99 else None,
                           "max": round(float(np.max(p99)), 3) if p99 else None},
        "recorder_queued": {"mean": round(float(np.mean(queued)), 1) if queued else None,
                            "max": int(max(queued)) if queued else None},
        "log_rate": {"bytes_per_s": round(float(np.mean(rates)), 1) if rates else None,
                     "mb_per_hour": None if mb_h is None else round(mb_h, 1),
                     "gb_per_day": None if mb_h is None else round(mb_h * 24 / 1e3, 2)},
        "recorder_dropped": None if last is None else last["recorder_dropped"],
        # The host's 1-min load average (2 cores here): contention shows in CPU and compute p99.
        "load_1min": {"mean": round(float(np.mean([s["load_1min"] for s in samples])), 2) if samples else None,
                      "max": round(float(np.max([s["load_1min"] for s in samples])), 2) if samples else None},
    }
    targets = {
        "rotations_ge_2": rotations >= 2,
        "rss_slope_le_5mb_per_h": rss_slope is not None and rss_slope <= TARGET_RSS_SLOPE_MB_H,
        "threads_no_growth": base is not None and last is not None and last["threads"] <= base["threads"],
        "fds_no_growth": base is not None and last is not None and last["fds"] <= base["fds"],
        "cpu_le_10pct": bool(cpu) and float(np.mean(cpu)) <= TARGET_CPU_PCT,
    }
    out = {k: v for k, v in result.items() if k != "samples"}
    out.update(summary=summary, targets={
        "rss": f"slope after the first rotation <= {TARGET_RSS_SLOPE_MB_H:g} MB/h",
        "threads_fds": "no higher at the end than at the first rotation",
        "cpu": f"mean <= {TARGET_CPU_PCT:g} % of one core (agv bench loop's target at T = 80 ms)",
        "rotations": ">= 2 (recorder.max_file_seconds shortened for the run)",
        "log_rate": "stated (MB per hour)"}, targets_met=targets, samples=samples)
    return out
