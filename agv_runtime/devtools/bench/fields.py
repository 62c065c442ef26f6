"""`agv bench fields`: the safety fields' per-tick cost at 541 beams.

Scans are ray-cast in the simulator's 60 x 40 m warehouse (agv_runtime.devtools.bench.sim.bench_world)
from poses along the aisles of `agv bench local` (so shelves, ends and posts are close to the
robot, as in driving). Timed, each with perf_counter around the one call:

* ``point_in_polygon``: one protective field (the 0.5 m/s one, 19 edges) against all valid points
  of the scan: the numpy half-plane test (``ConvexPolygon.contains``, for reference) and the
  compiled count the supervisor uses; target p99 <= 50 us for 541 points (the compiled one);
* ``evaluate``: ``FieldSet.evaluate`` (both directions' warning cascades, approach arc,
  protective fields) with the command v_max and a turn;
* ``max_field_speed``: the planner API, forward;
* ``supervisor``: ``SafetySupervisor.step`` with the fields and with the old stop zone.

Each case reports wall time (perf_counter) and the calling thread's CPU time
(``time.thread_time_ns``, ``*_cpu``): on a shared, loaded machine the wall p99 is the scheduler's
preemption, the CPU time is the call's own cost. The target is checked on both; ``meets_target``
is the compiled count's wall p99, ``meets_target_cpu`` its CPU p99.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

TARGET_PIP_P99_US = 50.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scans", type=int, default=300, help="scans (poses) to time on (default 300)")
    parser.add_argument("--repeat", type=int, default=5, help="timed calls per scan and case (default 5)")
    parser.add_argument("--seed", type=int, default=0)


def _stats(us: list[float], cpu_us: list[float]) -> dict:
    a, c = np.asarray(us), np.asarray(cpu_us)
    return {"p50_us": round(float(np.percentile(a, 50)), 2), "p99_us": round(float(np.percentile(a, 99)), 2),
            "max_us": round(float(a.max()), 2), "p50_us_cpu": round(float(np.percentile(c, 50)), 2),
            "p99_us_cpu": round(float(np.percentile(c, 99)), 2)}


def _timed(f, *args) -> tuple[float, float]:
    """(wall us, thread CPU us) of one call."""
    c0 = time.thread_time_ns()
    t0 = time.perf_counter()
    f(*args)
    t1 = time.perf_counter()
    c1 = time.thread_time_ns()
    return (t1 - t0) * 1e6, (c1 - c0) * 1e-3


def run(args: argparse.Namespace) -> dict:
    from agv_runtime.config import load_config
    from agv_runtime.control.fields import Direction, FieldSet
    from agv_runtime.control.safety import SafetyInputs, SafetySupervisor, stop_zone_gap
    from agv_runtime.devtools.bench.local import bench_path
    from agv_runtime.devtools.bench.sim import bench_world
    from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
    from agv_runtime.types import Pose2D, VelocityCommand

    cfg = load_config(None)
    fs = FieldSet.from_config(cfg)
    world = bench_world(args.seed)
    plan = bench_path()
    n = plan.path_xy.shape[0]
    idx = np.linspace(0, n - 2, args.scans).astype(int)
    d = plan.path_xy[idx + 1] - plan.path_xy[idx]
    heading = np.arctan2(d[:, 1], d[:, 0])
    rng = np.random.default_rng(args.seed)
    off = rng.uniform(-0.4, 0.4, args.scans)  # off the aisle centre: shelves near one side
    model = LidarModel(beams=541, noise_std=0.01)
    scans = []
    for k, (p, h, o) in enumerate(zip(plan.path_xy[idx], heading, off)):
        pose = Pose2D(float(p[0] - math.sin(h) * o), float(p[1] + math.cos(h) * o), float(h))
        scans.append(simulate_scan(world, pose, 0.05 * k, model, rng).scan)
    points = [s.points() for s in scans]
    v_max = cfg.robot.v_max
    poly = fs.protective[Direction.FORWARD][fs.range_index(v_max)]
    cmd = VelocityCommand(v_max, 0.4)
    measured = VelocityCommand(0.8 * v_max, 0.3)
    cases = {
        "point_in_polygon_numpy": lambda p: poly.contains(p),
        "point_in_polygon_compiled": lambda p: poly.count(p),
        "evaluate": lambda p: fs.evaluate(p, measured, cmd),
        "max_field_speed": lambda p: fs.max_field_speed(p, Direction.FORWARD),
    }
    for f in cases.values():  # warm-up (compiled cores load from numba's cache)
        for p in points[:5]:
            f(p)
    out: dict = {"scans": len(scans), "points_mean": round(float(np.mean([p.shape[0] for p in points])), 1),
                 "field_edges": int(poly.normals.shape[0])}
    hits = {"protective_violated": 0, "warning_capped": 0, "approach_capped": 0}
    for name, f in cases.items():
        us, cpu = [], []
        for p in points:
            for _ in range(args.repeat):
                w, c = _timed(f, p)
                us.append(w)
                cpu.append(c)
        out[name] = _stats(us, cpu)
    for p in points:
        s = fs.evaluate(p, measured, cmd)
        hits["protective_violated"] += s.protective_violated
        hits["warning_capped"] += s.warning_cap_forward < math.inf
        hits["approach_capped"] += s.approach_cap < math.inf
    out["readings"] = hits
    with_fields = SafetySupervisor(cfg.safety, fs)
    zone = SafetySupervisor(cfg.safety)
    for name, sup in (("supervisor_fields", with_fields), ("supervisor_stop_zone", zone)):
        us, cpu = [], []

        def step(k, s, p, sup=sup):
            now = 0.05 * k
            gap = stop_zone_gap(s, cfg.robot.radius, cfg.safety.lateral_margin)
            sup.step(SafetyInputs(now, now - 0.005, 0.02, now - 0.01, False, True, 0, gap,
                                  points_xy=p if sup.fields is not None else None, measured=measured, command=cmd))

        for k, (scan_k, points_k) in enumerate(zip(scans, points)):
            w, c = _timed(step, k, scan_k, points_k)
            us.append(w)
            cpu.append(c)
        out[name] = _stats(us, cpu)
    pip = out["point_in_polygon_compiled"]
    out["target_pip_p99_us"] = TARGET_PIP_P99_US
    out["meets_target"] = pip["p99_us"] <= TARGET_PIP_P99_US
    out["meets_target_cpu"] = pip["p99_us_cpu"] <= TARGET_PIP_P99_US
    return out
