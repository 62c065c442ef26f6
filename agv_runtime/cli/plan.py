"""`agv plan`: a safe global path with key points on a map_server map.

``agv plan --map MAP.yaml --start X,Y --goal X,Y [--config F] [--set k=v ...] [--json]
[--plot OUT.png]``; coordinates in metres in the map frame. Planning errors (start/goal outside
the map, in an obstacle, unreachable) and bad maps print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import math

from agv_runtime.cli import CliError, add_config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", required=True, metavar="MAP.yaml", help="map_server YAML file")
    parser.add_argument("--start", required=True, metavar="X,Y", help="start position (m, map frame)")
    parser.add_argument("--goal", required=True, metavar="X,Y", help="goal position (m, map frame)")
    parser.add_argument("--json", action="store_true", help="print the plan as one JSON object")
    parser.add_argument("--plot", metavar="OUT.png", help="draw map, risk, path and key points to a PNG")
    add_config_arguments(parser)


def parse_xy(text: str, what: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise CliError(f"--{what}: expected X,Y in metres (e.g. 2,3.5), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise CliError(f"--{what}: expected finite numbers, got {text!r}")
    return x, y


def run(args: argparse.Namespace) -> int:
    from agv_runtime.planning.global_planner import GlobalPlanner, PlanningError
    from agv_runtime.planning.map_io import MapError, load_map

    start = parse_xy(args.start, "start")
    goal = parse_xy(args.goal, "goal")
    cfg = config_from_args(args)
    try:
        grid = load_map(args.map)
    except MapError as exc:
        raise CliError(f"map error: {exc}") from None
    try:
        planner = GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_)
        plan = planner.plan(start, goal)
    except PlanningError as exc:
        raise CliError(f"planning failed: {exc}") from None
    if args.plot:
        try:
            plot_plan(grid, planner.risk_map, plan, args.plot, start, goal)
        except OSError as exc:
            raise CliError(f"--plot: cannot write {args.plot!r}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(plan_to_json(plan)))
    else:
        print(f"map {grid.name}: {grid.width}x{grid.height} cells at {grid.resolution:g} m, "
              f"robot radius {cfg.robot.radius:g} m, risk mode {cfg.planner.global_.risk_mode}")
        print(f"path: {plan.path_cells.shape[0]} cells, {plan.length_m:.2f} m, cost {plan.cost:.3f}, "
              f"{plan.expanded} expanded")
        print(f"time: risk map {plan.risk_ms:.1f} ms, search + key points {plan.plan_ms:.1f} ms")
        print(f"key points ({len(plan.key_point_indices)}):")
        for x, y in plan.key_points_xy:
            print(f"  {x:.3f}, {y:.3f}")
        if args.plot:
            print(f"plot written to {args.plot}")
    return 0


def plan_to_json(plan) -> dict:
    """The stable `agv plan --json` object (see README, CLI reference)."""
    return {
        "path_cells": plan.path_cells.tolist(),
        "path": plan.path_xy.tolist(),
        "key_points": plan.key_points_xy.tolist(),
        "key_point_cells": plan.key_point_cells.tolist(),
        "cost": float(plan.cost),
        "length_m": float(plan.length_m),
        "expanded": int(plan.expanded),
        "plan_ms": float(plan.plan_ms),
        "risk_ms": float(plan.risk_ms),
    }


def plot_plan(grid, risk_map, plan, out_path, start, goal) -> None:
    """Map (grey), risk shading, C-space, path and key points, like the paper's Fig. 2-3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    extent = grid.extent
    occ = grid.occupancy
    fig_w = 10.0
    fig_h = max(3.0, fig_w * grid.height / max(grid.width, 1))
    fig, ax = plt.subplots(figsize=(fig_w, min(fig_h, 12.0)), dpi=120)
    base = np.ones(occ.shape + (3,))
    base[occ < 0] = (0.75, 0.75, 0.75)
    base[risk_map.cspace] = (0.55, 0.55, 0.62)
    base[occ >= grid.occupied_thresh] = (0.1, 0.1, 0.1)
    ax.imshow(base, origin="lower", extent=extent, interpolation="nearest")
    risk = np.where(np.isfinite(risk_map.risk), risk_map.risk, np.nan)
    shown = np.where(risk > 1e-4, risk, np.nan)
    if np.isfinite(shown).any():
        im = ax.imshow(shown, origin="lower", extent=extent, interpolation="nearest", cmap="YlOrRd",
                       norm=matplotlib.colors.LogNorm(vmin=max(np.nanmin(shown), 1e-4), vmax=np.nanmax(shown)),
                       alpha=0.6)
        fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01, label="risk R = alpha / r^2")
    ax.plot(plan.path_xy[:, 0], plan.path_xy[:, 1], "-", color="tab:blue", lw=1.2, label="safe A* path")
    ax.plot(plan.key_points_xy[:, 0], plan.key_points_xy[:, 1], "o--", color="tab:green", ms=4, lw=0.8,
            label=f"key points ({len(plan.key_point_indices)})")
    ax.plot([start[0]], [start[1]], "s", color="tab:purple", ms=6, label="start")
    ax.plot([goal[0]], [goal[1]], "*", color="tab:red", ms=9, label="goal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{grid.name}: {plan.length_m:.1f} m, cost {plan.cost:.1f}, {len(plan.key_point_indices)} key points")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(out_path)
    plt.close(fig)
