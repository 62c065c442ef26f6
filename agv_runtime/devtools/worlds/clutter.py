"""`clutter`: fields of small obstacles after the cluttered-field benchmarks (a cellular automaton).

The arena is a walled strip along x: a free start pad, the field, a free goal pad. The field is a
grid of 0.15 m cells (three map cells) spanning the full width between the side walls, so there
is no way round it. Cells are filled at random with probability ``fill`` and smoothed
``iterations`` times (a filled cell survives with >= ``survive`` filled 8-neighbours, an empty
one fills with >= ``birth``); the difficulty settings in :data:`SETTINGS` give about 10-25 %
final density. Filled cells merge into axis-aligned rectangles (row runs, stacked where equal).
A field without a C-space path for the robot (radius + cspace.CHECK_MARGIN) gets a corridor
carved: the cheapest 8-connected way across the field (a filled cell costs 30, a free one 1) is
cleared of every cell whose centre lies within radius + 0.15 m of it (at least 2 (radius + 0.15)
- 0.15 m wide), so dense settings stay in the mix instead of being filtered out; ``carved`` in the
world's params says so. The solvability check (base.check_solvable) then runs as for every
family.

Variants (by the seed's parity, so a batch is half and half): ``mapless`` (even seeds): the map is
an empty free area and every obstacle, the walls included, is an unknown box seen only by the
LiDAR; ``map`` (odd seeds): the same geometry drawn into the map, no unknown obstacles. Robot
radius 0.22 m (0.20-0.26 in a quarter of the worlds), time limit 100 s, goal 8-12 m from the
start.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from agv_runtime.devtools.sim.world import BoxObstacle
from agv_runtime.devtools.worlds.base import RES, WALL, Canvas, Draft, pick_radius
from agv_runtime.devtools.worlds.cspace import CHECK_MARGIN, StaticField
from agv_runtime.types import Pose2D

CELL = 0.15  # m, field cell (3 map cells)
# name: (fill, iterations, birth, survive)
SETTINGS = {
    "sparse": (0.20, 1, 5, 2),
    "medium": (0.25, 2, 5, 2),
    "blobby": (0.20, 2, 4, 2),
    "dense": (0.25, 1, 5, 1),
}
TIME_LIMIT = 100.0


def automaton(rng: np.random.Generator, rows: int, cols: int, fill: float, iterations: int, birth: int,
              survive: int) -> np.ndarray:
    """bool [rows, cols]: the smoothed random field."""
    g = rng.random((rows, cols)) < fill
    kernel = np.ones((3, 3), dtype=np.int64)
    kernel[1, 1] = 0
    for _ in range(iterations):
        n = ndimage.convolve(g.astype(np.int64), kernel, mode="constant", cval=0)
        g = np.where(g, n >= survive, n >= birth)
    return g


def rectangles(cells: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Filled cells as disjoint rectangles (r0, c0, r1, c1), half-open: runs along each row r
    (c0..c1), stacked over consecutive rows where the run is the same."""
    open_: dict[tuple[int, int], int] = {}
    out: list[tuple[int, int, int, int]] = []
    rows, cols = cells.shape
    for r in range(rows + 1):
        runs = set()
        if r < rows:
            c = 0
            while c < cols:
                if cells[r, c]:
                    c0 = c
                    while c < cols and cells[r, c]:
                        c += 1
                    runs.add((c0, c))
                else:
                    c += 1
        for run in sorted(set(open_) - runs):
            out.append((open_.pop(run), run[0], r, run[1]))
        for run in sorted(runs - set(open_)):
            open_[run] = r
    return sorted(out)


def carve(cells: np.ndarray, half_width_cells: float) -> np.ndarray:
    """``cells`` with a corridor cleared along the cheapest way from the first row to the last
    (cells whose centre is within ``half_width_cells`` of a cell on it)."""
    import heapq

    rows, cols = cells.shape
    cost = np.where(cells, 30.0, 1.0)
    # The side walls bound the field: a corridor hugging them would be clipped to half width.
    k = int(math.ceil(half_width_cells))
    cost[:, :k] += 30.0
    cost[:, cols - k:] += 30.0
    dist = np.full(cells.shape, np.inf)
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(float(cost[0, c]), 0, c) for c in range(cols)]
    for d, r, c in heap:
        dist[r, c] = d
    heapq.heapify(heap)
    end = None
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        if r == rows - 1:
            end = (r, c)
            break
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < rows and 0 <= cc < cols:
                    nd = d + cost[rr, cc] * (1.4142135623730951 if dr and dc else 1.0)
                    if nd < dist[rr, cc]:
                        dist[rr, cc] = nd
                        parent[(rr, cc)] = (r, c)
                        heapq.heappush(heap, (nd, rr, cc))
    assert end is not None  # every cell has a finite cost, so the last row is always reached
    path = [end]
    while path[-1] in parent:
        path.append(parent[path[-1]])
    out = cells.copy()
    rr, cc = np.mgrid[0:rows, 0:cols]
    for r, c in path:
        out[(rr - r) ** 2 + (cc - c) ** 2 <= half_width_cells ** 2] = False
    return out


def build(rng: np.random.Generator, seed: int) -> Draft:
    variant = "mapless" if seed % 2 == 0 else "map"
    radius = pick_radius(rng, 0.22, 0.20, 0.26)
    level = list(SETTINGS)[int(rng.integers(len(SETTINGS)))]
    fill, iterations, birth, survive = SETTINGS[level]
    rows = int(rng.integers(45, 66))  # along x: 6.75-9.75 m
    cols = int(rng.integers(30, 41))  # across: 4.5-6 m
    pad_s = round(float(rng.uniform(1.5, 2.0)) / RES) * RES
    pad_g = round(float(rng.uniform(1.5, 2.0)) / RES) * RES
    field_x0 = round(WALL + pad_s, 6)
    length = round(field_x0 + rows * CELL + pad_g + WALL, 6)
    width = round(2 * WALL + cols * CELL, 6)
    cells = automaton(rng, rows, cols, fill, iterations, birth, survive)
    carved = not _crossable(cells, radius)
    if carved:
        cells = carve(cells, (radius + 0.15) / CELL)

    rects = [(round(field_x0 + r0 * CELL, 6), round(WALL + c0 * CELL, 6),
              round(field_x0 + r1 * CELL, 6), round(WALL + c1 * CELL, 6))
             for r0, c0, r1, c1 in rectangles(cells)]
    walls = [(0.0, 0.0, length, WALL), (0.0, width - WALL, length, width),
             (0.0, WALL, WALL, width - WALL), (length - WALL, WALL, length, width - WALL)]
    canvas = Canvas(length, width)
    boxes: tuple[BoxObstacle, ...] = ()
    if variant == "map":
        for x0, y0, x1, y1 in walls + rects:
            canvas.rect(x0, y0, x1, y1)
    else:
        boxes = tuple(BoxObstacle((round(0.5 * (x0 + x1), 6), round(0.5 * (y0 + y1), 6)),
                                  (round(x1 - x0, 6), round(y1 - y0, 6)), 0.0) for x0, y0, x1, y1 in walls + rects)
    mid = 0.5 * width
    sx = round(WALL + 0.9, 3)
    gx = round(length - WALL - 0.9, 3)
    sy = round(mid + float(rng.uniform(-1.0, 1.0)), 3)
    gy = round(mid + float(rng.uniform(-1.0, 1.0)), 3)
    heading = round(math.atan2(gy - sy, gx - sx) + float(rng.uniform(-0.3, 0.3)), 4)
    params = {"variant": variant, "level": level, "fill": fill, "iterations": iterations, "birth": birth,
              "survive": survive, "rows": rows, "cols": cols, "density": round(float(cells.mean()), 4),
              "obstacles": len(rects), "carved": carved}
    desc = (f"{variant} clutter field ({level}: fill {fill}, {iterations} smoothing, density "
            f"{params['density']:.2f}), {rows * CELL:.2f} x {cols * CELL:.2f} m, {len(rects)} obstacles"
            f"{', corridor carved' if carved else ''}, radius {radius}")
    return Draft(grid=canvas.grid("clutter"), start=Pose2D(sx, sy, heading), goals=((gx, gy),), radius=radius,
                 boxes=boxes, params=params, description=desc, time_limit=TIME_LIMIT)


def _crossable(cells: np.ndarray, radius: float) -> bool:
    """Can a disk of radius + CHECK_MARGIN cross the field from its first row to its last (walls
    at both sides, free pads beyond the ends)?"""
    rows, cols = cells.shape
    canvas = Canvas(rows * CELL + 2.0, cols * CELL + 2 * WALL)
    canvas.rect(0.0, 0.0, canvas.width, WALL)
    canvas.rect(0.0, canvas.height - WALL, canvas.width, canvas.height)
    for r0, c0, r1, c1 in rectangles(cells):
        canvas.rect(1.0 + r0 * CELL, WALL + c0 * CELL, 1.0 + r1 * CELL, WALL + c1 * CELL)
    r = radius + CHECK_MARGIN
    f = StaticField(canvas.grid("field"), spacing=0.5 * RES, r_max=r + 0.05)
    free = f.free(r)
    labels, _ = ndimage.label(free)
    i0, i1 = f.lattice.index(0.5, 0.0)[0], f.lattice.index(canvas.width - 0.5, 0.0)[0]
    return bool(set(np.unique(labels[:, i0])) & set(np.unique(labels[:, i1])) - {0})
