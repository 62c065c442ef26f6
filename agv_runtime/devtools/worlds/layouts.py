"""Static layouts the families build on, and geometry helpers along a planned path.

Every rectangle is on the 0.05 m map grid (base.snap), so the map's squares are exactly the
drawn geometry. Units: metres, radians; map frame with the origin at the lower-left corner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.devtools.worlds.base import RES, WALL, Canvas, Reject, snap
from agv_runtime.planning.grid_map import GridMap

# The global planner's settings the generator plans with, pinned so that a change of the
# runtime's defaults does not move the generated obstacles (they are placed on this plan).
PLANNER = GlobalPlannerConfig(risk_alpha=20.0, risk_mode="accumulated", key_point_eps=0.8,
                              unknown_is_obstacle=True, risk_cutoff=None)


@dataclass
class Warehouse:
    """A drawn warehouse: the canvas, the aisles between rack rows (y0, y1) with the x span of
    the rack region, the cross aisles (x0, x1), the rack blocks (x0, x1) and the main aisles
    around the racks (front/back along x, bottom/top along y)."""

    canvas: Canvas
    aisles: list[tuple[float, float]]
    rack_x: tuple[float, float]
    cross: list[tuple[float, float]]
    blocks: list[tuple[float, float]]
    params: dict = field(default_factory=dict)


def warehouse(rng: np.random.Generator, width: tuple[float, float] = (24.0, 36.0),
              height: tuple[float, float] = (16.0, 24.0), aisle: tuple[float, float] = (1.2, 3.0)) -> Warehouse:
    """A hall of ``width`` x ``height`` m (drawn from the ranges) with rack rows along x (racks
    0.8-1.4 m deep, aisles ``aisle`` m wide, each drawn), 1-2 cross aisles 1.8-3 m wide splitting
    the rows into blocks, main aisles 2-3.5 m wide round the racks and, in wide cross aisles,
    0.4 m pillars in line with the racks."""
    W, H = snap(rng.uniform(*width)), snap(rng.uniform(*height))
    c = Canvas(W, H)
    c.border()
    front, back = snap(rng.uniform(2.0, 3.5)), snap(rng.uniform(2.0, 3.5))
    x0, x1 = snap(WALL + front), snap(W - WALL - back)
    n_cross = 1 if x1 - x0 < 16.0 else int(rng.integers(1, 3))
    widths = [snap(rng.uniform(1.8, 3.0)) for _ in range(n_cross)]
    block_len = (x1 - x0 - sum(widths)) / (n_cross + 1)
    blocks, cross = [], []
    x = x0
    for k in range(n_cross + 1):
        jitter = rng.uniform(-0.15, 0.15) * block_len if k < n_cross else 0.0
        end = snap(x + block_len + jitter) if k < n_cross else x1
        blocks.append((x, end))
        if k < n_cross:
            cross.append((end, snap(end + widths[k])))
            x = snap(end + widths[k])
    bottom, top = snap(rng.uniform(1.5, 3.0)), snap(rng.uniform(1.5, 3.0))
    y = snap(WALL + bottom)
    racks, aisles = [], []
    while True:
        depth = snap(rng.uniform(0.8, 1.4))
        if y + depth > H - WALL - top:
            break
        racks.append((y, snap(y + depth)))
        y = snap(y + depth)
        gap = snap(rng.uniform(*aisle))
        if y + gap + 0.8 > H - WALL - top:
            break
        aisles.append((y, snap(y + gap)))
        y = snap(y + gap)
    if len(racks) < 3:
        raise Reject("hall too small for three rack rows")
    if racks[-1][1] < aisles[-1][1] if aisles else False:
        aisles.pop()
    for ry0, ry1 in racks:
        for bx0, bx1 in blocks:
            c.rect(bx0, ry0, bx1, ry1)
    pillars = 0
    for cx0, cx1 in cross:
        if cx1 - cx0 >= 2.6:
            mid = snap(0.5 * (cx0 + cx1))
            for ry0, ry1 in racks:
                if rng.random() < 0.5:
                    py = snap(0.5 * (ry0 + ry1))
                    c.rect(mid - 0.2, py - 0.2, mid + 0.2, py + 0.2)
                    pillars += 1
    params = {"hall": [W, H], "aisles": [round(a1 - a0, 2) for a0, a1 in aisles],
              "cross_aisles": [round(b - a, 2) for a, b in cross], "pillars": pillars}
    return Warehouse(c, aisles, (x0, x1), cross, blocks, params)


def aisle_point(rng: np.random.Generator, wh: Warehouse, aisle: int, margin: float = 1.0) -> tuple[float, float]:
    """A point on the centre line of aisle ``aisle``, inside a rack block, ``margin`` m from its ends."""
    a0, a1 = wh.aisles[aisle]
    bx0, bx1 = wh.blocks[int(rng.integers(len(wh.blocks)))]
    if bx1 - bx0 < 2 * margin + 0.5:
        raise Reject("rack block too short")
    return round(float(rng.uniform(bx0 + margin, bx1 - margin)), 3), round(0.5 * (a0 + a1), 3)


@dataclass
class Corridor:
    """A corridor along x (y0..y1, from x = WALL to length - WALL) with side rooms; ``doors``
    are (x0, x1, side) with side +1 (rooms above) or -1 (below), each a doorway in the corridor
    wall; ``rooms`` (x0, x1, y0, y1)."""

    canvas: Canvas
    y0: float
    y1: float
    length: float
    doors: list[tuple[float, float, int]]
    rooms: list[tuple[float, float, float, float]]
    params: dict = field(default_factory=dict)


def corridor(rng: np.random.Generator) -> Corridor:
    """A corridor 2.4-3 m wide and 24-30 m long with rooms 2.5-4 m deep on one or both sides,
    each with a 0.9-1.2 m doorway into the corridor; walls 0.2 m."""
    width = snap(rng.uniform(2.4, 3.0))
    length = snap(rng.uniform(24.0, 30.0)) + 2 * WALL
    sides = [+1, -1] if rng.random() < 0.6 else [int(rng.choice([+1, -1]))]
    depth = {s: snap(rng.uniform(2.5, 4.0)) for s in (+1, -1)}
    below = depth[-1] + WALL if -1 in sides else 0.0
    above = depth[+1] + WALL if +1 in sides else 0.0
    H = snap(WALL + below + width + above + WALL)
    c = Canvas(length, H)
    c.border()
    y0 = snap(WALL + below)
    y1 = snap(y0 + width)
    doors, rooms = [], []
    for side in sides:
        wy0, wy1 = (y1, y1 + WALL) if side > 0 else (y0 - WALL, y0)
        c.rect(0.0, wy0, length, wy1)
        ry0, ry1 = (wy1, H - WALL) if side > 0 else (WALL, wy0)
        x = WALL
        while True:
            room = snap(rng.uniform(3.0, 6.0))
            if x + room > length - WALL - 0.5:
                break
            rooms.append((x, snap(x + room), ry0, ry1))
            dw = snap(rng.uniform(0.9, 1.2))
            dx = snap(rng.uniform(x + 0.5, x + room - dw - 0.5))
            c.clear(dx, wy0, snap(dx + dw), wy1)
            doors.append((dx, snap(dx + dw), side))
            x = snap(x + room)
            c.rect(x, ry0, snap(x + WALL), ry1)  # wall between rooms
            x = snap(x + WALL)
    params = {"corridor": [round(length - 2 * WALL, 2), round(width, 2)], "sides": len(sides), "doors": len(doors)}
    return Corridor(c, y0, y1, length, doors, rooms, params)


# ------------------------------------------------------------------------------ along a path


def planned_path(grid: GridMap, radius: float, start, goal) -> np.ndarray:
    """(N, 2) the map-only safe-A* path (agv_runtime.planning.global_planner, settings
    :data:`PLANNER`) from ``start`` to ``goal``; Reject when there is none."""
    from agv_runtime.planning.global_planner import GlobalPlanner, PlanningError

    try:
        plan = GlobalPlanner(grid, radius, PLANNER).plan(tuple(start), tuple(goal))
    except PlanningError as exc:
        raise Reject(f"map-only plan failed: {exc}") from None
    return np.asarray(plan.path_xy, dtype=np.float64)


class PathWalk:
    """Arc-length access to a polyline (N, 2) m: points, unit tangents, straight stretches."""

    def __init__(self, pts: np.ndarray):
        self.pts = np.asarray(pts, dtype=np.float64)
        seg = np.hypot(*np.diff(self.pts, axis=0).T)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def point(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        return np.array([np.interp(s, self.s, self.pts[:, 0]), np.interp(s, self.s, self.pts[:, 1])])

    def tangent(self, s: float, span: float = 0.6) -> np.ndarray:
        d = self.point(s + span) - self.point(s - span)
        n = math.hypot(*d)
        return d / n if n > 1e-9 else np.array([1.0, 0.0])

    def straight(self, s: float, span: float = 1.5, tol_deg: float = 8.0) -> bool:
        """Is the path within ``tol_deg`` of one direction over [s - span, s + span]?"""
        t0 = self.tangent(s)
        for q in np.linspace(s - span, s + span, 7):
            t = self.tangent(q, 0.3)
            if abs(math.atan2(t0[0] * t[1] - t0[1] * t[0], t0 @ t)) > math.radians(tol_deg):
                return False
        return True

    def straight_stations(self, lo: float, hi: float, step: float = 0.25, **kw) -> np.ndarray:
        """Arc lengths in [lo, hi] every ``step`` m where the path runs straight."""
        if hi <= lo:
            return np.zeros(0)
        cand = np.arange(lo, hi, step)
        return np.array([s for s in cand if self.straight(float(s), **kw)])


def free_extent(grid: GridMap, p: np.ndarray, direction: np.ndarray, limit: float = 6.0, step: float = 0.01) -> float:
    """Distance (m) from ``p`` along unit ``direction`` to the first map obstacle cell (or the
    map's edge), at most ``limit``."""
    mask = grid.obstacle_mask(True)
    n = int(limit / step) + 1
    d = np.arange(1, n + 1) * step
    xs = p[0] + direction[0] * d
    ys = p[1] + direction[1] * d
    i, j = grid.world_to_cell(xs, ys)
    inb = grid.in_bounds(i, j)
    hit = ~inb
    hit[inb] = mask[j[inb], i[inb]]
    k = np.nonzero(hit)[0]
    return float(d[k[0]] - step) if k.size else float(limit)


def cross_section(grid: GridMap, p, tangent, half_depth: float = 0.65, limit: float = 4.0
                  ) -> tuple[np.ndarray, float, float]:
    """(unit normal n = tangent turned left, free extent along +n, along -n) at ``p`` (m): the
    smallest extents over offsets up to ``half_depth`` along the tangent (so a box that deep
    along the path fits), each at most ``limit``."""
    n = np.array([-tangent[1], tangent[0]])
    t = np.asarray(tangent, dtype=np.float64)
    left = right = limit
    for off in np.linspace(-half_depth, half_depth, 9):
        q = np.asarray(p, dtype=np.float64) + off * t
        left = min(left, free_extent(grid, q, n, limit))
        right = min(right, free_extent(grid, q, -n, limit))
    return n, left, right


def rng_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def res_ceil(v: float) -> float:
    """``v`` (m) rounded up to the map grid."""
    return round(math.ceil(v / RES - 1e-9) * RES, 6)


def res_floor(v: float) -> float:
    """``v`` (m) rounded down to the map grid."""
    return round(math.floor(v / RES + 1e-9) * RES, 6)
