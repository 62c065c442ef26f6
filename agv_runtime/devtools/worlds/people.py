"""`people`: aisles and corridors with 1-5 people who do not avoid the robot.

Layouts (half each): a warehouse (layouts.warehouse, start and goal in different aisles) or a
corridor 2.4-3 m wide and 24-30 m long with side rooms and doorways (layouts.corridor, start and
goal near its two ends). The map is known and holds no unknown obstacle: the static world is
solvable by the check like every family's. People are disks of radius 0.2-0.3 m on routes that
are out-and-back loops (so none stands forever anywhere, least of all in the only route):

- ``crossing``: back and forth across the robot's aisle or corridor at a point of its planned
  path, wall to wall, 0.2-1.2 m/s;
- ``head_on``: toward the robot along its planned path (within 0.3 m of it), 0.4-1.2 m/s, from
  far ahead to 2.5-4 m from the start and back;
- ``along``: ahead of the robot, the same way, 0.2-0.5 m/s, to 2-3 m before the goal and back;
- ``stand_walk``: stands beside or on the path until 5-25 s, then crosses or walks along;
- ``doorway`` (corridors): steps out of a doorway 0.8-1.5 m into the corridor and back,
  0.3-1.0 m/s.

The first person of a corridor walks head-on, of a warehouse crosses. Every route is checked
against the map (the loader's overlap check) and starts at least radius + person + 1 m from the
robot; no route comes within radius + person + 0.3 m of the goal.
"""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.devtools.sim.overlap import route_points
from agv_runtime.devtools.sim.world import DynamicObstacle
from agv_runtime.devtools.worlds import layouts
from agv_runtime.devtools.worlds.base import WALL, Draft, Reject, pick_radius
from agv_runtime.devtools.worlds.warehouse import endpoints
from agv_runtime.types import Pose2D

BEHAVIOURS = ("crossing", "head_on", "along", "stand_walk", "doorway")


def _r(v: float) -> float:
    return round(float(v), 3)


def _out_and_back(pts: list) -> tuple:
    """Waypoints that walk ``pts`` forward and back again as a loop."""
    fwd = [(_r(x), _r(y)) for x, y in pts]
    return tuple(fwd + fwd[-2:0:-1]) if len(fwd) > 2 else tuple(fwd)


def _along_path(path: layouts.PathWalk, s0: float, s1: float, offset: float) -> list:
    """Points every ~1 m of the path from arc length s0 to s1, shifted ``offset`` m to its left."""
    n = max(2, int(abs(s1 - s0)) + 1)
    out = []
    for s in np.linspace(s0, s1, n):
        p, t = path.point(float(s)), path.tangent(float(s))
        out.append((p[0] - t[1] * offset, p[1] + t[0] * offset))
    return out


def crossing(rng, grid, path: layouts.PathWalk, rp: float, lo: float, hi: float, start_time: float = 0.0):
    if hi <= lo:
        return None
    s = float(rng.uniform(lo, hi))
    p, t = path.point(s), path.tangent(s)
    n, left, right = layouts.cross_section(grid, p, t, half_depth=rp, limit=4.0)
    m = rp + 0.05
    if left + right < 2 * m + 0.6:
        return None
    a, b = p + n * (left - m), p - n * (right - m)
    if rng.random() < 0.5:
        a, b = b, a
    return DynamicObstacle(rp, _out_and_back([a, b]), _r(rng.uniform(0.2, 1.2)), True, _r(start_time))


def head_on(rng, grid, path: layouts.PathWalk, rp: float):
    far = float(rng.uniform(0.6, 0.95)) * path.length
    near = float(rng.uniform(2.5, 4.0))
    if far - near < 4.0:
        return None
    pts = _along_path(path, far, near, float(rng.uniform(-0.3, 0.3)))
    return DynamicObstacle(rp, _out_and_back(pts), _r(rng.uniform(0.4, 1.2)), True, 0.0)


def along(rng, grid, path: layouts.PathWalk, rp: float, s0=None, speed=None, start_time: float = 0.0):
    s0 = float(rng.uniform(2.0, 3.5)) if s0 is None else s0
    s1 = path.length - float(rng.uniform(2.0, 3.0))
    if s1 - s0 < 4.0:
        return None
    pts = _along_path(path, s0, s1, float(rng.uniform(-0.3, 0.3)))
    v = float(rng.uniform(0.2, 0.5)) if speed is None else speed
    return DynamicObstacle(rp, _out_and_back(pts), _r(v), True, _r(start_time))


def stand_walk(rng, grid, path: layouts.PathWalk, rp: float):
    wait = float(rng.uniform(5.0, 25.0))
    if rng.random() < 0.5:
        return crossing(rng, grid, path, rp, 3.0, path.length - 3.0, start_time=wait)
    return along(rng, grid, path, rp, s0=float(rng.uniform(3.0, max(3.5, 0.5 * path.length))),
                 speed=float(rng.uniform(0.3, 1.0)), start_time=wait)


def doorway(rng, grid, path: layouts.PathWalk, rp: float, cor: layouts.Corridor, xs: float, xg: float):
    doors = [d for d in cor.doors if min(abs(0.5 * (d[0] + d[1]) - xs), abs(0.5 * (d[0] + d[1]) - xg)) > 3.0
             and d[1] - d[0] >= 2 * (rp + 0.05)]
    if not doors:
        return None
    x0, x1, side = doors[int(rng.integers(len(doors)))]
    x = 0.5 * (x0 + x1)
    if side > 0:
        inside, outside = cor.y1 + WALL + float(rng.uniform(0.6, 1.0)), cor.y1 - float(rng.uniform(0.8, 1.5))
    else:
        inside, outside = cor.y0 - WALL - float(rng.uniform(0.6, 1.0)), cor.y0 + float(rng.uniform(0.8, 1.5))
    return DynamicObstacle(rp, _out_and_back([(x, inside), (x, outside)]), _r(rng.uniform(0.3, 1.0)), True,
                           _r(rng.uniform(0.0, 10.0)))


def build(rng: np.random.Generator, seed: int) -> Draft:
    radius = pick_radius(rng)
    layout = "corridor" if rng.random() < 0.5 else "warehouse"
    cor = None
    if layout == "corridor":
        cor = layouts.corridor(rng)
        grid = cor.canvas.grid("corridor")
        mid = 0.5 * (cor.y0 + cor.y1)
        start = (_r(WALL + rng.uniform(1.0, 1.5)), _r(mid + rng.uniform(-0.3, 0.3)))
        goal = (_r(cor.length - WALL - rng.uniform(1.0, 1.5)), _r(mid + rng.uniform(-0.3, 0.3)))
        heading = 0.0
        params = dict(cor.params)
    else:
        wh = layouts.warehouse(rng)
        grid = wh.canvas.grid("warehouse")
        start, goal = endpoints(rng, wh)
        heading = 0.0 if rng.random() < 0.5 else math.pi
        params = dict(wh.params)
    path = layouts.PathWalk(layouts.planned_path(grid, radius, start, goal))
    if path.length < 8.0:
        raise Reject("planned path shorter than 8 m")
    count = int(rng.integers(1, 6))
    people, kinds = [], []
    for k in range(count):
        rp = _r(rng.uniform(0.2, 0.3))
        if k == 0:
            kind = "head_on" if layout == "corridor" else "crossing"
        else:
            options = BEHAVIOURS if layout == "corridor" else BEHAVIOURS[:-1]
            kind = str(options[int(rng.integers(len(options)))])
        if kind == "crossing":
            person = crossing(rng, grid, path, rp, 3.0, path.length - 3.0)
        elif kind == "head_on":
            person = head_on(rng, grid, path, rp)
        elif kind == "along":
            person = along(rng, grid, path, rp)
        elif kind == "stand_walk":
            person = stand_walk(rng, grid, path, rp)
        else:
            assert cor is not None  # doorways are drawn only in the corridor layout
            person = doorway(rng, grid, path, rp, cor, start[0], goal[0])
        if person is None:
            continue
        first = person.waypoints[0]
        if math.hypot(first[0] - start[0], first[1] - start[1]) < radius + rp + 1.0:
            continue
        pts = route_points(person, 0.05)
        if np.min(np.hypot(pts[:, 0] - goal[0], pts[:, 1] - goal[1])) < radius + rp + 0.3:
            continue
        people.append(person)
        kinds.append(kind)
    if not people:
        raise Reject("no person placed")
    params.update({"layout": layout, "people": kinds, "speeds": [p.speed for p in people],
                   "planned_length": round(path.length, 2)})
    desc = (f"{layout} with {len(people)} people ({', '.join(kinds)}; {', '.join(f'{p.speed:.2f}' for p in people)} "
            f"m/s) who do not avoid the robot; radius {radius}")
    return Draft(grid=grid, start=Pose2D(start[0], start[1], heading), goals=(goal,), radius=radius,
                 dynamic=tuple(people), params=params, description=desc, static=False)
