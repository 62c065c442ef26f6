"""`agv bench sim`: LMS111 ray casting, clearance queries and fast-runner ticks on a 60 x 40 m
warehouse-like map (1200 x 800 cells at 0.05 m) with shelves, boxes and moving disks, and
(``clutter``) on bench-nav's map-less clutter world seed 0: an empty map and 160 unknown boxes
seen only by the LiDAR, the case that made the simulator the bottleneck."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from agv_runtime.devtools.sim.collision import ClearanceField
from agv_runtime.devtools.sim.fast import FastSettings, run_fast
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D, VelocityCommand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scans", type=int, default=500, help="scans per beam count (default 500)")
    parser.add_argument("--seed", type=int, default=0)


def bench_world(seed: int = 0) -> World:
    """60 x 40 m: border walls, 8 shelf rows with cross aisles, boxes, pillars, 6 movers."""
    res = 0.05
    occ = np.zeros((800, 1200), np.int8)
    occ[:4, :] = occ[-4:, :] = occ[:, :4] = occ[:, -4:] = 100
    for r in range(8):
        j0 = 80 + r * 80
        for i0 in (100, 500, 850):
            occ[j0:j0 + 20, i0:i0 + 300] = 100
    rng = np.random.default_rng(seed)
    boxes = tuple(BoxObstacle((float(x), float(y)), (0.8, 0.6), float(a))
                  for x, y, a in zip(rng.uniform(3, 57, 10), rng.uniform(3, 37, 10), rng.uniform(0, 3, 10)))
    circles = tuple(CircleObstacle((float(x), float(y)), 0.3) for x, y in zip(rng.uniform(3, 57, 10), rng.uniform(3, 37, 10)))
    dyn = tuple(DynamicObstacle(0.3, ((float(x), 3.0), (float(x), 37.0)), 0.5, loop=True) for x in np.linspace(8, 52, 6))
    return World(GridMap(occ, res, 0.0, 0.0, name="bench"), boxes, circles, dyn)


def _stats(ms: np.ndarray) -> dict:
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def run(args: argparse.Namespace) -> dict:
    world = bench_world(args.seed)
    rng = np.random.default_rng(args.seed)
    poses = [Pose2D(float(x), float(y), float(a)) for x, y, a in
             zip(rng.uniform(2, 58, args.scans), np.full(args.scans, 3.0) + 4.0 * rng.integers(0, 9, args.scans),
                 rng.uniform(-math.pi, math.pi, args.scans))]
    out: dict = {"map_cells": f"{world.grid.width}x{world.grid.height}"}
    for beams in (541, 1081):
        model = LidarModel(beams=beams, noise_std=0.01)
        simulate_scan(world, poses[0], 0.0, model, rng)  # compile / warm up
        ms = []
        for k, p in enumerate(poses):
            t0 = time.perf_counter()
            simulate_scan(world, p, 0.05 * k, model, rng)
            ms.append((time.perf_counter() - t0) * 1e3)
        out[f"scan_{beams}"] = _stats(np.asarray(ms))
    t0 = time.perf_counter()
    field = ClearanceField(world, 0.25)
    out["clearance_build_ms"] = (time.perf_counter() - t0) * 1e3
    xy = np.array([(p.x, p.y) for p in poses])
    t0 = time.perf_counter()
    for k in range(0, len(xy), 20):
        field.clearance(xy[k:k + 20], 0.05 * k)
    out["clearance_us_per_point"] = (time.perf_counter() - t0) * 1e6 / len(xy)

    class Straight:
        def __call__(self, scan, pose, t):
            return VelocityCommand(0.5, 0.0)

    t0 = time.perf_counter()
    res = run_fast(world, Pose2D(2.0, 5.0, 0.0), [(57.0, 5.0)], Straight(),
                   FastSettings(period=0.05, lidar=LidarModel(noise_std=0.01), stop_on_collision=False), 60.0)
    wall = time.perf_counter() - t0
    out["fast_runner"] = {"ticks": res.summary.ticks, "ms_per_tick": wall * 1e3 / max(res.summary.ticks, 1),
                          "x_real_time": res.summary.ticks * 0.05 / wall}
    out["clutter"] = clutter_case(args.scans, args.seed)
    return out


def clutter_case(scans: int, seed: int) -> dict:
    """Scan, clearance and fast-runner cost on the map-less clutter world (bench-nav seed 0)."""
    from agv_runtime.devtools.worlds import generate_world

    w = generate_world("clutter", 0)
    world = w.world()
    rng = np.random.default_rng(seed)
    x0, x1 = w.start.x, w.goals[0][0]
    y0, y1 = 0.6, w.grid.extent[3] - 0.6
    poses = [Pose2D(float(x), float(y), float(a)) for x, y, a in
             zip(rng.uniform(x0, x1, scans), rng.uniform(y0, y1, scans), rng.uniform(-math.pi, math.pi, scans))]
    model = LidarModel(beams=541, noise_std=0.01)
    simulate_scan(world, poses[0], 0.0, model, rng)
    ms = []
    for k, p in enumerate(poses):
        t0 = time.perf_counter()
        simulate_scan(world, p, 0.05 * k, model, rng)
        ms.append((time.perf_counter() - t0) * 1e3)
    field = ClearanceField(world, w.robot_radius)
    xy = np.array([(p.x, p.y) for p in poses])
    t0 = time.perf_counter()
    for k in range(0, len(xy), 5):
        field.clearance(xy[k:k + 5], 0.05 * k)
    clear_us = (time.perf_counter() - t0) * 1e6 / len(xy)

    class Weave:  # drives through the field and into its boxes: clearance near zero, contacts
        def __call__(self, scan, pose, t):
            return VelocityCommand(0.5, 0.6 * math.sin(0.5 * t))

    t0 = time.perf_counter()
    res = run_fast(world, w.start, [w.goals[0]], Weave(),
                   FastSettings(period=0.05, robot_radius=w.robot_radius, lidar=model, stop_on_collision=False), 30.0)
    wall = time.perf_counter() - t0
    return {"boxes": len(w.boxes), "scan_541": _stats(np.asarray(ms)), "clearance_us_per_point": clear_us,
            "fast_runner": {"ticks": res.summary.ticks, "ms_per_tick": wall * 1e3 / max(res.summary.ticks, 1)}}
