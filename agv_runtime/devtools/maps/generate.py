"""Deterministic generators of the shipped maps (and of the benchmark's warehouse maps).

``python -m agv_runtime.devtools.maps.generate [OUT_DIR]`` writes ``warehouse.{pgm,yaml}`` (60 m x 40 m at
0.05 m) and ``office.{pgm,yaml}`` (14 m x 9 m at 0.05 m) into ``config/maps/`` (or OUT_DIR).
Same code, same bytes: no randomness except a fixed-seed generator.

Frames: metres in the map frame, origin (0, 0) at the lower-left corner; rectangles are given
as (x0, y0, x1, y1) metres and stamped on every cell whose centre lies inside.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agv_runtime.planning.grid_map import OCCUPIED, GridMap

WALL = 0.2  # m, wall thickness


class _Canvas:
    def __init__(self, width_m: float, height_m: float, resolution: float):
        self.res = resolution
        self.nx = int(round(width_m / resolution))
        self.ny = int(round(height_m / resolution))
        self.occ = np.zeros((self.ny, self.nx), dtype=np.int8)
        self.xc = (np.arange(self.nx) + 0.5) * resolution
        self.yc = (np.arange(self.ny) + 0.5) * resolution

    def _span(self, c: np.ndarray, a: float, b: float) -> slice:
        lo, hi = min(a, b), max(a, b)
        idx = np.nonzero((c >= lo) & (c <= hi))[0]
        return slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)

    def rect(self, x0: float, y0: float, x1: float, y1: float, value: int = OCCUPIED) -> None:
        self.occ[self._span(self.yc, y0, y1), self._span(self.xc, x0, x1)] = value

    def clear(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.rect(x0, y0, x1, y1, 0)

    def border(self) -> None:
        w, h = self.nx * self.res, self.ny * self.res
        self.rect(0, 0, w, WALL)
        self.rect(0, h - WALL, w, h)
        self.rect(0, 0, WALL, h)
        self.rect(w - WALL, 0, w, h)

    def grid(self, name: str) -> GridMap:
        return GridMap(self.occ, self.res, 0.0, 0.0, name=name)


def warehouse(width_m: float = 60.0, height_m: float = 40.0, resolution: float = 0.05,
              seed: int = 7, name: str = "warehouse") -> GridMap:
    """A warehouse: outer walls, a loading zone behind a wall with doors, rack rows with aisles
    and cross aisles, pillars, pallets in the loading zone and an office room with a door.

    Kept free for any size: the loading zone (y < 6 m), a 5 m top aisle and a 6 m right-hand
    aisle, so (2, 2) and (width - 5, height - 5) are always free and connected.
    """
    rng = np.random.default_rng(seed)
    c = _Canvas(width_m, height_m, resolution)
    w, h = c.nx * resolution, c.ny * resolution
    c.border()
    # Wall between the loading zone and the racks, with 2.4 m doors every 12 m.
    wall_y = 6.0
    c.rect(0, wall_y, w, wall_y + WALL)
    for x in np.arange(8.0, w - 4.0, 12.0):
        c.clear(x, wall_y - 0.01, x + 2.4, wall_y + WALL + 0.01)
    # Rack rows: 1.2 m deep, 9 m long blocks, 2.8 m aisles, 3 m cross aisles.
    rack_x0, rack_x1 = 4.0, w - 6.0
    rack_y0, rack_y1 = wall_y + 3.0, h - 5.0
    y = rack_y0
    while y + 1.2 <= rack_y1:
        x = rack_x0
        while x + 3.0 <= rack_x1:
            c.rect(x, y, min(x + 9.0, rack_x1), y + 1.2)
            x += 12.0
        y += 1.2 + 2.8
    # Pillars (0.4 m) on a 12 m grid inside the cross aisles.
    for px in np.arange(rack_x0 + 10.3, rack_x1 - 1.0, 12.0):
        for py in np.arange(rack_y0 + 1.6, rack_y1 - 1.0, 8.0):
            c.rect(px, py, px + 0.4, py + 0.4)
    # Pallets (1.2 x 0.8 m) scattered along the loading zone's back, clear of the doors' fronts.
    for x in np.arange(6.0, w - 8.0, 5.0):
        if rng.random() < 0.6:
            px = x + rng.uniform(0.0, 1.5)
            c.rect(px, 4.4, px + 1.2, 5.2)
    # Office room in the top-left corner with a 1.0 m door in its lower wall.
    ox1, oy0 = min(10.0, w / 3), h - 4.5
    c.rect(0, oy0, ox1, oy0 + WALL)
    c.rect(ox1, oy0, ox1 + WALL, h)
    c.clear(ox1 - 2.5, oy0 - 0.01, ox1 - 1.5, oy0 + WALL + 0.01)
    c.rect(1.0, h - 2.0, 3.0, h - 1.2)  # desk
    return c.grid(name)


def office(resolution: float = 0.05, name: str = "office") -> GridMap:
    """A small office (14 m x 9 m) like the paper's experiments: two rooms joined by a 1.0 m door,
    a corridor behind a second door, furniture. Suggested run: start (2, 2), goal (12, 1.5),
through both doors."""
    c = _Canvas(14.0, 9.0, resolution)
    c.border()
    # Wall between the left room and the right side, with a 1.0 m door at y 3.5-4.5.
    c.rect(6.0, 0, 6.0 + WALL, 9.0)
    c.clear(6.0 - 0.01, 3.5, 6.0 + WALL + 0.01, 4.5)
    # Right side: a corridor (y < 3) below a room; the room's door at x 10-11.
    c.rect(6.0, 3.0, 14.0, 3.0 + WALL)
    c.clear(10.0, 3.0 - 0.01, 11.0, 3.0 + WALL + 0.01)
    # Furniture.
    c.rect(1.0, 6.5, 3.5, 7.5)  # table, left room
    c.rect(4.0, 1.0, 5.0, 2.0)  # cabinet
    c.rect(8.0, 5.5, 9.5, 7.5)  # desk, right room
    c.rect(12.0, 4.0, 13.5, 5.0)  # shelf
    return c.grid(name)


def main(argv: list[str] | None = None) -> int:
    import argparse

    from agv_runtime.planning.map_io import save_map
    from agv_runtime.shipped import shipped

    parser = argparse.ArgumentParser(prog="python -m agv_runtime.devtools.maps.generate",
                                     description="write the shipped warehouse and office maps (PGM + YAML)")
    parser.add_argument("out_dir", nargs="?", help="output folder (default: the package's data/maps)")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    out = Path(args.out_dir) if args.out_dir else shipped("maps")
    out.mkdir(parents=True, exist_ok=True)
    for grid in (warehouse(), office()):
        path = save_map(grid, out / f"{grid.name}.yaml")
        print(f"wrote {path} ({grid.width}x{grid.height} cells at {grid.resolution} m)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
