"""`agv bench local`: HybridPlanner.step() time at 541 and 1081 beams, with key-point switching
over a 2000-node path, and a textbook DWA (agv_runtime.planning.dwa: 8 x 21 arcs over 1.7 s on a
3 x 3 m local costmap with its path and goal wavefronts) timed on the same scans.

The world is the simulator's 60 x 40 m warehouse (agv_runtime.devtools.bench.sim.bench_world). The path is a
2000-node polyline of cell centres (0.05 m apart, 100 m) in the aisles with a key point at every
corner; the robot poses walk along it (so switching advances), each with a ray-cast scan. Only
``step`` / ``plan`` are timed (perf_counter around the call). Targets: p99 <= 0.5 ms at 541
beams and <= 1 ms at 1081.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import numpy as np

from agv_runtime.config import load_config
from agv_runtime.planning.dwa import DwaPlanner
from agv_runtime.planning.hybrid import HybridPlanner
from agv_runtime.types import Pose2D

TARGET_P99_MS = {541: 0.5, 1081: 1.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scans", type=int, default=400, help="timed step() calls per beam count (default 400)")
    parser.add_argument("--seed", type=int, default=0)


@dataclass(frozen=True)
class BenchPlan:
    path_xy: np.ndarray
    key_point_indices: np.ndarray
    key_points_xy: np.ndarray


def bench_path(nodes: int = 2000, res: float = 0.05) -> BenchPlan:
    """A serpentine through the bench world's aisles (y = 3.025, then 6.525 + 4 k between the
    shelf rows, linked at x = 2.025 and x = 58.525): exactly ``nodes`` 4-connected cell centres,
    a key point at every corner."""
    corners = [(2.025, 3.025), (58.525, 3.025)]
    y, right = 6.525, True
    while len(corners) < 40:
        corners.append((corners[-1][0], y))
        corners.append((2.025 if right else 58.525, y))
        y, right = y + 4.0, not right
    pts = [np.array(corners[0])]
    kpi = [0]
    for ca, cb in zip(corners[:-1], corners[1:]):
        a, b = np.array(ca), np.array(cb)
        steps = int(round(float(np.abs(b - a).sum()) / res))
        for k in range(1, steps + 1):
            pts.append(a + (b - a) * k / steps)
            if len(pts) == nodes:
                break
        kpi.append(len(pts) - 1)
        if len(pts) == nodes:
            break
    path = np.array(pts)
    kpi_arr = np.array(kpi)
    return BenchPlan(path, kpi_arr, path[kpi_arr])


def _stats(ms: np.ndarray) -> dict:
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max())}


def run(args: argparse.Namespace) -> dict:
    from agv_runtime.devtools.bench.sim import bench_world
    from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan

    world = bench_world(args.seed)
    cfg = load_config(None)
    plan = bench_path()
    n = plan.path_xy.shape[0]
    # Poses along the path (every 5th node, heading along it, a little lateral offset).
    idx = np.linspace(0, n - 2, args.scans).astype(int)
    d = plan.path_xy[idx + 1] - plan.path_xy[idx]
    heading = np.arctan2(d[:, 1], d[:, 0])
    rng = np.random.default_rng(args.seed)
    off = rng.uniform(-0.1, 0.1, args.scans)
    poses = [Pose2D(float(p[0] - math.sin(h) * o), float(p[1] + math.cos(h) * o), float(h))
             for p, h, o in zip(plan.path_xy[idx], heading, off)]
    out: dict = {"path_nodes": int(n), "key_points": int(plan.key_point_indices.size), "scans": args.scans}
    ok = True
    for beams in (541, 1081):
        model = LidarModel(beams=beams, noise_std=0.01)
        scans = [simulate_scan(world, p, 0.05 * k, model, rng).scan for k, p in enumerate(poses)]
        hp = HybridPlanner(world.grid, cfg)
        hp.install_plan(plan)
        dwa = DwaPlanner.from_config(cfg)
        for k in range(20):  # warm-up (imports, caches); its switching state is then reset
            hp.step(scans[k], poses[k], 0.05 * k)
            dwa.plan(scans[k], (1.0, 0.0), hp._previous)
        hp = HybridPlanner(world.grid, cfg)
        hp.install_plan(plan)
        step_ms, dwa_ms = [], []
        switches = 0
        last_index = -1
        statuses: dict[str, int] = {}
        for k, (scan, pose) in enumerate(zip(scans, poses)):
            t = 0.05 * k
            t0 = time.perf_counter()
            res = hp.step(scan, pose, t)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            dg = res.diagnostics
            statuses[dg.status] = statuses.get(dg.status, 0) + 1
            if dg.subgoal_index != last_index:
                switches += 1
                last_index = dg.subgoal_index
            sx, sy = dg.subgoal_xy if dg.subgoal_xy is not None else (pose.x + 1.0, pose.y)
            c, s = math.cos(pose.theta), math.sin(pose.theta)
            goal_r = (c * (sx - pose.x) + s * (sy - pose.y), -s * (sx - pose.x) + c * (sy - pose.y))
            t0 = time.perf_counter()
            dwa.plan(scan, goal_r, res.command)
            dwa_ms.append((time.perf_counter() - t0) * 1e3)
        st = _stats(np.array(step_ms))
        dw = _stats(np.array(dwa_ms))
        row = {**{f"step_{k}": v for k, v in st.items()}, **{f"dwa_{k}": v for k, v in dw.items()},
               "dwa_over_step_p50": dw["p50_ms"] / st["p50_ms"], "dwa_over_step_p99": dw["p99_ms"] / st["p99_ms"],
               "target_p99_ms": TARGET_P99_MS[beams], "meets_target": st["p99_ms"] <= TARGET_P99_MS[beams],
               "subgoal_changes": switches, "statuses": statuses}
        ok = ok and row["meets_target"]
        out[f"beams_{beams}"] = row
    out["meets_targets"] = ok
    return out
