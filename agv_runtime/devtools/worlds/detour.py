"""`detour`: the route the robot plans on its map is blocked; the goal is reachable another way.

Two layouts (half each):

- ``aisle``: a warehouse (layouts.warehouse); start and goal in different aisles; a row of
  unknown pallets spans the aisle from rack to rack where the map-only plan runs straight
  through it (1 cm gaps: no robot passes), so the robot has to leave through the aisle's other
  end or another aisle;
- ``doorway``: a hall split by 1-2 walls across it, each with 2-3 doorways 1-2 m wide; unknown
  pallets stacked against the wall in front of the doorway the plan uses (1 cm from the wall,
  0.3 m past the doorway's edges), so the robot must use another doorway.

The solvability check proves the detour exists; :func:`extra_check` proves the plan is really
blocked: some point of the map-only plan is within the robot radius of an unknown obstacle.
"""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.devtools.worlds import layouts, obstacles
from agv_runtime.devtools.worlds.base import RES, WALL, Canvas, Draft, Reject, pick_radius, snap
from agv_runtime.devtools.worlds.cspace import StaticField
from agv_runtime.devtools.worlds.warehouse import endpoints
from agv_runtime.types import Pose2D


def _aisle(rng, radius):
    wh = layouts.warehouse(rng)
    grid = wh.canvas.grid("warehouse")
    start, goal = endpoints(rng, wh)
    path = layouts.PathWalk(layouts.planned_path(grid, radius, start, goal))
    stations = []
    for s in path.straight_stations(2.0, path.length - 2.0):
        p = path.point(float(s))
        in_aisle = any(a0 < p[1] < a1 for a0, a1 in wh.aisles)
        in_block = any(b0 + 0.8 < p[0] < b1 - 0.8 for b0, b1 in wh.blocks)
        t = path.tangent(float(s))
        if in_aisle and in_block and abs(t[1]) < 0.1:
            stations.append(float(s))
    if not stations:
        raise Reject("the plan runs through no rack aisle")
    s = stations[int(rng.integers(len(stations)))]
    p, t = path.point(s), path.tangent(s)
    n, left, right = layouts.cross_section(grid, p, t)
    boxes, _ = obstacles.place(rng, "block", p, t, n, left, right, radius)
    params = {**wh.params, "layout": "aisle", "blocked_at": [round(float(p[0]), 2), round(float(p[1]), 2)],
              "blocked_width": round(left + right, 2), "planned_length": round(path.length, 2)}
    desc = (f"warehouse {wh.params['hall'][0]:.1f} x {wh.params['hall'][1]:.1f} m; the planned aisle is blocked "
            f"by {len(boxes)} unknown pallets across its {left + right:.2f} m at ({p[0]:.1f}, {p[1]:.1f})")
    return grid, start, goal, boxes, path, params, desc


def _doorway(rng, radius):
    W, H = snap(rng.uniform(18.0, 30.0)), snap(rng.uniform(10.0, 18.0))
    c = Canvas(W, H)
    c.border()
    n_walls = int(rng.integers(1, 3))
    xs = [snap(W * (k + 1) / (n_walls + 1) + rng.uniform(-1.0, 1.0)) for k in range(n_walls)]
    doors = []
    for x in xs:
        c.rect(x, 0.0, snap(x + WALL), H)
        count = int(rng.integers(2, 4))
        lo, hi = WALL + 1.5, H - WALL - 1.5
        pitch = (hi - lo) / count  # doorways spread along the wall, one per stretch of it
        ys = lo + pitch * (np.arange(count) + 0.5 + rng.uniform(-0.25, 0.25, count))
        for y in ys:
            dw = snap(rng.uniform(1.0, 2.0))
            y0 = snap(y - 0.5 * dw)
            c.clear(x, y0, snap(x + WALL), snap(y0 + dw))
            doors.append((x, y0, snap(y0 + dw)))
    grid = c.grid("doorways")
    start = (round(float(rng.uniform(WALL + 1.0, xs[0] - 1.5)), 3), round(float(rng.uniform(WALL + 1.0, H - WALL - 1.0)), 3))
    goal = (round(float(rng.uniform(xs[-1] + WALL + 1.5, W - WALL - 1.0)), 3),
            round(float(rng.uniform(WALL + 1.0, H - WALL - 1.0)), 3))
    path = layouts.PathWalk(layouts.planned_path(grid, radius, start, goal))
    # The doorway the plan uses in one of the walls (drawn at random).
    x = xs[int(rng.integers(n_walls))]
    k = int(np.argmin(np.abs(path.pts[:, 0] - (x + 0.5 * WALL))))
    py = float(path.pts[k, 1])
    hits = [d for d in doors if d[0] == x and d[1] <= py <= d[2]]
    if not hits:
        raise Reject("the plan's doorway was not found")
    _, y0, y1 = hits[0]
    depth = float(rng.uniform(*obstacles.PALLET))
    came_from_left = start[0] < x
    face = x - obstacles.WALL_GAP if came_from_left else x + WALL + obstacles.WALL_GAP
    xc = face - 0.5 * depth if came_from_left else face + 0.5 * depth
    boxes = obstacles.boxes_across((xc, 0.5 * (y0 + y1)), (1.0, 0.0), (0.0, 1.0), -(0.5 * (y1 - y0) + 0.3),
                                   0.5 * (y1 - y0) + 0.3, depth)
    params = {"hall": [W, H], "walls": len(xs), "doorways": len(doors), "layout": "doorway",
              "blocked_at": [round(x, 2), round(0.5 * (y0 + y1), 2)], "blocked_width": round(y1 - y0, 2),
              "planned_length": round(path.length, 2)}
    desc = (f"hall {W:.1f} x {H:.1f} m, {len(xs)} walls with {len(doors)} doorways; the planned doorway "
            f"({y1 - y0:.2f} m at x {x:.1f}) is blocked by {len(boxes)} unknown pallets")
    return grid, start, goal, boxes, path, params, desc


def build(rng: np.random.Generator, seed: int) -> Draft:
    radius = pick_radius(rng)
    layout = "aisle" if rng.random() < 0.5 else "doorway"
    grid, start, goal, boxes, path, params, desc = (_aisle if layout == "aisle" else _doorway)(rng, radius)
    # Kept for extra_check (every 0.2 m; a leading underscore keeps it out of the reports).
    params["_planned_path"] = [[round(float(x), 3), round(float(y), 3)] for x, y in path.pts[::4]]
    heading = math.atan2(goal[1] - start[1], goal[0] - start[0]) if layout == "doorway" else (
        0.0 if rng.random() < 0.5 else math.pi)
    return Draft(grid=grid, start=Pose2D(start[0], start[1], round(heading, 4)), goals=(goal,), radius=radius,
                 boxes=tuple(boxes), params=params, description=f"{desc}; radius {radius}")


def extra_check(draft: Draft) -> None:
    """Reject unless the map-only plan passes within the robot radius of an unknown obstacle."""
    field = StaticField(draft.grid.__class__(np.zeros_like(draft.grid.occupancy), RES, draft.grid.origin_x,
                                             draft.grid.origin_y), draft.boxes, draft.circles, r_max=1.0)
    pts = np.asarray(draft.params["_planned_path"], dtype=np.float64)
    d = [field.distance_at(x, y) for x, y in pts]
    if min(d, default=np.inf) >= draft.radius:
        raise Reject("the map-only plan is not blocked")
