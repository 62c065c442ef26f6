"""Do a scenario's obstacles and people overlap the map's obstacles?

A box, a circle or the disk of a moving obstacle anywhere along its route that cuts into an
occupied (or unknown) map cell by more than :data:`TOLERANCE` is an overlap: the simulator
would show a shape inside a shelf, or a person walking through a pillar. Touching (a box
flush with a shelf face) is not. Exact for boxes (separating axes against each cell square)
and circles (distance to the cell squares); a route is sampled every :data:`ROUTE_STEP` along
its polyline (the distance to the map changes by at most that much between samples).
Units: metres, map frame.
"""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.devtools.sim.collision import ClearanceField
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.planning.grid_map import GridMap

TOLERANCE = 0.005  # m of penetration below which a contact counts as touching
ROUTE_STEP = 0.01  # m between route samples


def _field(grid: GridMap, world: World | None = None) -> ClearanceField:
    return ClearanceField(world if world is not None else World(grid), 0.0)


def box_overlap(grid: GridMap, box: BoxObstacle, tol: float = TOLERANCE) -> tuple[float, float] | None:
    """The centre (m) of a map obstacle cell that ``box`` shrunk by ``tol`` intersects, or None."""
    mask = grid.obstacle_mask(True)
    corners = box.corners()
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    i0, j0 = grid.world_to_cell(lo[0], lo[1])
    i1, j1 = grid.world_to_cell(hi[0], hi[1])
    i0, j0 = max(int(i0), 0), max(int(j0), 0)
    i1, j1 = min(int(i1), grid.width - 1), min(int(j1), grid.height - 1)
    if i1 < i0 or j1 < j0:
        return None
    jj, ii = np.nonzero(mask[j0:j1 + 1, i0:i1 + 1])
    if ii.size == 0:
        return None
    cx, cy = grid.cell_to_world(ii + i0, jj + j0)
    h = 0.5 * grid.resolution
    hw, hh = 0.5 * box.size[0] - tol, 0.5 * box.size[1] - tol
    if hw <= 0.0 or hh <= 0.0:
        return None
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    dx, dy = cx - box.center[0], cy - box.center[1]
    # Separating axes: the map's x and y, and the box's own two axes.
    ex = abs(c) * hw + abs(s) * hh  # box half extent along map x
    ey = abs(s) * hw + abs(c) * hh
    sep = (np.abs(dx) >= ex + h) | (np.abs(dy) >= ey + h)
    ru = h * (abs(c) + abs(s))  # cell half extent along the box axes
    sep |= np.abs(c * dx + s * dy) >= hw + ru
    sep |= np.abs(-s * dx + c * dy) >= hh + ru
    hit = np.nonzero(~sep)[0]
    if hit.size == 0:
        return None
    return float(cx[hit[0]]), float(cy[hit[0]])


def circle_overlap(grid: GridMap, circle: CircleObstacle, tol: float = TOLERANCE,
                   field: ClearanceField | None = None) -> tuple[float, float] | None:
    """The centre (m) of ``circle`` if it cuts more than ``tol`` into a map obstacle, else None."""
    f = field or _field(grid)
    d = f.grid_distance(np.array([circle.center], dtype=np.float64))[0]
    return (float(circle.center[0]), float(circle.center[1])) if d < circle.radius - tol else None


def shape_overlaps(grid: GridMap, shape, tol: float = TOLERANCE) -> tuple[float, float] | None:
    """:func:`box_overlap` or :func:`circle_overlap` by the shape's type."""
    if isinstance(shape, BoxObstacle):
        return box_overlap(grid, shape, tol)
    return circle_overlap(grid, shape, tol)


def route_points(ob: DynamicObstacle, step: float = ROUTE_STEP) -> np.ndarray:
    """(P, 2) points every <= ``step`` m along the whole route (closed for ``loop``)."""
    pts = np.asarray(ob.waypoints, dtype=np.float64).reshape(-1, 2)
    if ob.loop and pts.shape[0] > 1:
        pts = np.vstack([pts, pts[:1]])
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(math.hypot(*(b - a)) / step)))
        f = np.arange(1, n + 1)[:, None] / n
        out.append(a + (b - a) * f)
    return np.vstack(out)


def route_overlaps(grid: GridMap, ob: DynamicObstacle, tol: float = TOLERANCE,
                   world: World | None = None) -> tuple[float, float] | None:
    """The first route point (m) where the moving disk cuts more than ``tol`` into a map
    obstacle (or, with ``world``, into that world's map cells and static shapes), else None."""
    f = _field(grid, world)
    pts = route_points(ob)
    d = f.grid_distance(pts)
    if world is not None:
        d = np.minimum(d, f.shape_distance(pts, np.zeros(pts.shape[0])))
    bad = np.nonzero(d < ob.radius - tol)[0]
    if bad.size == 0:
        return None
    return float(pts[bad[0], 0]), float(pts[bad[0], 1])
