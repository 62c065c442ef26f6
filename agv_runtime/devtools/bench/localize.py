"""`agv bench localize`: scan-match localizer update time per 541-beam scan.

A generated 30 m x 20 m floor map (5 cm cells; or ``--map``, with a safe-A* route), a robot
driving a loop through it with noisy
wheel odometry (slip included), LMS111-like scans (541 beams, 270 deg, 1.5 cm range noise)
ray cast beforehand. Timed: ``ScanMatchLocalizer.update_scan`` per scan while tracking (the
path the runtime runs for every matched scan), and separately the global search a rough reset
or a lost robot runs. Wall time is the figure against the target; CPU time of the calling thread is reported beside
it because the machine may be shared (wall p99 then includes time spent descheduled). Also
reported: the pose error against the truth (RMS, max) and the
likelihood-field build time. Target: tracking p99 <= 5 ms.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from agv_runtime.config.sections.localization import LocalizationConfig
from agv_runtime.devtools.bench.loc_world import SimLidar, generated_floor_map, waypoint_drive
from agv_runtime.devtools.sim.odometry_noise import OdometryCorruptor, OdometryNoiseParams
from agv_runtime.localization.likelihood_field import build_likelihood_field
from agv_runtime.localization.localizer import N_LEVELS, ScanMatchLocalizer
from agv_runtime.types import Pose2D, WheelOdometry

TARGET_P99_MS = 5.0
TRACK = 0.4
ROUTE = [(16.0, 18.7), (20.0, 18.7), (24.5, 17.0), (24.5, 6.0), (24.5, 2.1), (20.0, 2.1), (15.0, 2.1)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scans", type=int, default=400, help="scans to time while tracking (default 400)")
    parser.add_argument("--global-searches", type=int, default=20, help="global searches to time (default 20)")
    parser.add_argument("--seed", type=int, default=7, help="map and noise seed")
    parser.add_argument(
        "--map", metavar="YAML", help="a map_server map instead of the generated floor (route: safe A* --start -> --goal)"
    )
    parser.add_argument("--start", default="2,2", help="x,y (m) of the route's start on --map (default 2,2)")
    parser.add_argument("--goal", default="55,35", help="x,y (m) of the route's goal on --map (default 55,35)")


def _route(args: argparse.Namespace):
    """(grid, start pose, waypoints): the generated floor and its loop, or a planned route on --map."""
    if not args.map:
        return generated_floor_map(seed=args.seed), Pose2D(1.5, 18.7, 0.0), ROUTE
    from agv_runtime.cli import CliError
    from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
    from agv_runtime.planning.global_planner import GlobalPlanner, PlanningError
    from agv_runtime.planning.map_io import MapError, load_map

    try:
        grid = load_map(args.map)
        start, goal = (tuple(float(v) for v in text.split(",")) for text in (args.start, args.goal))
        plan = GlobalPlanner(grid, 0.35, GlobalPlannerConfig()).plan(start, goal)
    except (MapError, PlanningError) as exc:
        raise CliError(str(exc)) from None
    except ValueError:
        raise CliError(f"--start/--goal: expected x,y in metres, got {args.start!r} / {args.goal!r}") from None
    pts = plan.key_points_xy
    heading = math.atan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0])
    return grid, Pose2D(float(pts[0, 0]), float(pts[0, 1]), heading), [tuple(map(float, p)) for p in pts[1:]]


def _percentiles(ms: np.ndarray) -> dict:
    return {
        "p50": float(np.percentile(ms, 50)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
        "mean": float(ms.mean()),
    }


def run(args: argparse.Namespace) -> dict:
    n_scans = max(10, int(args.scans))
    grid, start, waypoints = _route(args)
    caster = SimLidar(grid)
    cfg = LocalizationConfig(method="scan_match")
    period = cfg.update_period
    dt = 0.02
    every = max(1, int(round(period / dt)))
    run_truth = waypoint_drive(start, waypoints, 0.8, 0.8, dt, TRACK)
    run_truth = run_truth[: n_scans * every + 1]
    rng = np.random.default_rng(args.seed)
    corruptor = OdometryCorruptor(
        OdometryNoiseParams(scale_std=0.01, track_bias=0.01, noise_std=0.005, slip_rate=0.2, slip_gain=0.2, seed=args.seed)
    )
    odometry = []
    for t, _, left, right in run_truth:
        odometry.append(WheelOdometry(t, *corruptor.update(left, right)))
    scans = {n: caster.scan(p, stamp=t, rng=rng, noise_std=0.015) for n, (t, p, _, _) in enumerate(run_truth) if n % every == 0}

    t0 = time.perf_counter()
    build_likelihood_field(grid, cfg.sigma, cfg.max_distance, N_LEVELS, 2 * int(math.ceil(cfg.global_search_linear / grid.resolution)) + 5)
    field_ms = (time.perf_counter() - t0) * 1e3

    loc = ScanMatchLocalizer(grid, cfg, TRACK)
    loc.reset(run_truth[0][1], 0.0, rough=False)
    update_ms, update_cpu_ms, errors, head_errors = [], [], [], []
    for n, (_t, pose, _, _) in enumerate(run_truth):
        loc.update_odometry(odometry[n])
        scan = scans.get(n)
        if scan is None:
            continue
        c0 = time.thread_time()
        t0 = time.perf_counter()
        loc.update_scan(scan)
        update_ms.append((time.perf_counter() - t0) * 1e3)
        update_cpu_ms.append((time.thread_time() - c0) * 1e3)
        est = loc.estimate()
        assert est is not None  # reset() gave the localizer a pose
        e = est.pose
        errors.append(math.hypot(e.x - pose.x, e.y - pose.y))
        head_errors.append(abs(math.remainder(e.theta - pose.theta, 2 * math.pi)))
    status = loc.status()

    # Global search: rough resets 0.5 m / 10 deg off at points along the route.
    global_ms, global_err = [], []
    picks = np.linspace(0, len(run_truth) - 1, max(1, int(args.global_searches))).astype(int)
    for k, n in enumerate(picks):
        t, pose, _, _ = run_truth[n]
        scan = scans.get(n - n % every) or caster.scan(pose, stamp=t)
        truth = run_truth[n - n % every][1]
        ang = 2 * math.pi * k / len(picks)
        rough = Pose2D(truth.x + 0.5 * math.cos(ang), truth.y + 0.5 * math.sin(ang), truth.theta + math.radians(10))
        g = ScanMatchLocalizer(grid, cfg, TRACK)
        g.reset(rough, scan.stamp, rough=True)
        t0 = time.perf_counter()
        g.update_scan(scan)
        global_ms.append((time.perf_counter() - t0) * 1e3)
        g_est = g.estimate()
        assert g_est is not None  # reset() gave the localizer a pose
        e = g_est.pose
        global_err.append(math.hypot(e.x - truth.x, e.y - truth.y))

    skip = 5 if len(update_ms) > 20 else 0  # first calls warm caches
    ms = np.array(update_ms[skip:])
    track = _percentiles(ms)
    err = np.array(errors)
    return {
        "beams": int(next(iter(scans.values())).count),
        "map_name": grid.name,
        "map": f"{grid.width}x{grid.height} cells @ {grid.resolution} m",
        "scans": int(ms.size),
        "update_ms": track,
        "update_cpu_ms": _percentiles(np.array(update_cpu_ms[skip:])),
        "target_p99_ms": TARGET_P99_MS,
        "within_target": bool(track["p99"] <= TARGET_P99_MS),
        "pose_error_rms_m": float(np.sqrt(np.mean(err**2))),
        "pose_error_max_m": float(err.max()),
        "heading_error_max_deg": float(np.degrees(max(head_errors))),
        "odometry_slip_events": int(corruptor.slip_events),
        "corrections": int(status.corrected),
        "rejected": int(status.rejected),
        "widened": int(status.widened),
        "global_search_ms": _percentiles(np.array(global_ms)),
        "global_search_converged": int(sum(e < 0.05 for e in global_err)),
        "global_searches": len(global_err),
        "field_build_ms": field_ms,
    }
