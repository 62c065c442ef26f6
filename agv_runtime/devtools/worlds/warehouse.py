"""`warehouse`: rack rows, aisles 1.2-3 m, cross aisles, unknown pallets on the planned route.

A hall of 24-36 x 16-24 m (layouts.warehouse). Start and goal lie on the centre lines of two
different aisles, at least 6 m apart. The map-only safe-A* path between them (the plan the robot
will make) carries 1-3 unknown boxes/pallets (0.4-1.2 m) at straight stretches at least 3 m
apart and 2.5 m from either end, each placed by obstacles.place: ``beside`` the path, ``on`` it,
``narrow`` (a single passage of 2 (r + 0.05)..2 (r + 0.15) m left) or, in about one world in
six, ``block`` (a row of pallets across the aisle: the detour through a cross aisle is what the
solvability check then proves). A small unknown disk (0.1-0.2 m) stands further on.
"""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.devtools.worlds import layouts, obstacles
from agv_runtime.devtools.worlds.base import Draft, Reject, pick_radius
from agv_runtime.types import Pose2D

MODES = ("beside", "on", "narrow")


def endpoints(rng: np.random.Generator, wh: layouts.Warehouse) -> tuple[tuple[float, float], tuple[float, float]]:
    """Start and goal on two different aisles' centre lines, >= 6 m apart."""
    if len(wh.aisles) < 2:
        raise Reject("fewer than two aisles")
    for _ in range(20):
        a, b = rng.choice(len(wh.aisles), size=2, replace=False)
        s = layouts.aisle_point(rng, wh, int(a))
        g = layouts.aisle_point(rng, wh, int(b))
        if math.hypot(g[0] - s[0], g[1] - s[1]) >= 6.0:
            return s, g
    raise Reject("no start/goal pair 6 m apart")


def build(rng: np.random.Generator, seed: int) -> Draft:
    radius = pick_radius(rng)
    wh = layouts.warehouse(rng)
    grid = wh.canvas.grid("warehouse")
    (sx, sy), goal = endpoints(rng, wh)
    heading = 0.0 if rng.random() < 0.5 else math.pi
    path = layouts.PathWalk(layouts.planned_path(grid, radius, (sx, sy), goal))
    boxes, placed = [], []
    stations = path.straight_stations(2.5, path.length - 2.5)
    n_boxes = int(rng.integers(1, 4))
    block_done = False
    last = -math.inf
    for _ in range(n_boxes):
        cand = stations[stations >= last + 3.0]
        if cand.size == 0:
            break
        s = float(cand[int(rng.integers(min(cand.size, 12)))])  # the nearer stations first
        p, t = path.point(s), path.tangent(s)
        n, left, right = layouts.cross_section(grid, p, t)
        mode = "block" if (not block_done and rng.random() < 0.17) else str(rng.choice(MODES))
        if left + right > 3.2 and mode in ("block", "narrow"):
            mode = "beside"  # an open area, not an aisle: nothing to narrow or block
        new, info = obstacles.place(rng, mode, p, t, n, left, right, radius)
        if not new:
            new, info = obstacles.place(rng, "on", p, t, n, left, right, radius)
        if not new:
            continue
        block_done |= mode == "block"
        boxes += new
        placed.append({**info, "s": round(s, 2), "boxes": len(new)})
        last = s
    if not boxes:
        raise Reject("no box placed on the path")
    circles = []
    cand = path.straight_stations(last + 2.5, path.length - 1.5)
    if cand.size:
        s = float(cand[int(rng.integers(cand.size))])
        p, t = path.point(s), path.tangent(s)
        n, left, right = layouts.cross_section(grid, p, t)
        disk = obstacles.disk_on_path(rng, p, n, left, right, radius)
        if disk is not None:
            circles.append(disk)
    modes = ", ".join(f"{d['mode']} ({d['passage']:.2f} m)" for d in placed)
    params = {**wh.params, "placements": placed, "disk": bool(circles), "planned_length": round(path.length, 2)}
    desc = (f"warehouse {wh.params['hall'][0]:.1f} x {wh.params['hall'][1]:.1f} m, aisles "
            f"{min(params['aisles']):.2f}-{max(params['aisles']):.2f} m; pallets: {modes}"
            f"{'; a small disk further on' if circles else ''}; radius {radius}")
    return Draft(grid=grid, start=Pose2D(sx, sy, heading), goals=(goal,), radius=radius, boxes=tuple(boxes),
                 circles=tuple(circles), params=params, description=desc)
