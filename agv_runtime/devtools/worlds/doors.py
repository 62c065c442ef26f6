"""`doors`: a row of 2-4 walls, each with one doorway barely wider than the robot.

A hall 4-7 m wide; walls across it 0.1-0.3 m thick, 2.5-4 m apart; each wall's doorway is
2 (r + 0.05)..2 (r + 0.15) m wide (on the 0.05 m map grid, rounded inwards), its centre at
least 1 m across from the previous one's, so the robot zig-zags from door to door. Everything
is in the map (no unknown obstacle). Start before the first wall, goal after the last.
"""

from __future__ import annotations

import numpy as np

from agv_runtime.devtools.worlds import layouts
from agv_runtime.devtools.worlds.base import WALL, Canvas, Draft, Reject, pick_radius, snap
from agv_runtime.types import Pose2D


def build(rng: np.random.Generator, seed: int) -> Draft:
    radius = pick_radius(rng)
    width = snap(rng.uniform(4.0, 7.0))
    n_walls = int(rng.integers(2, 5))
    gaps = [snap(rng.uniform(2.5, 4.0)) for _ in range(n_walls + 1)]
    thick = [snap(rng.uniform(0.1, 0.3)) for _ in range(n_walls)]
    length = snap(WALL + sum(gaps) + sum(thick) + WALL)
    c = Canvas(length, width)
    c.border()
    g_lo, g_hi = layouts.res_ceil(2 * (radius + 0.05)), layouts.res_floor(2 * (radius + 0.15))
    if g_hi < g_lo:
        raise Reject("no doorway width on the grid")
    x = WALL
    doors = []
    prev = None
    for k in range(n_walls):
        x = snap(x + gaps[k])
        g = snap(rng.uniform(g_lo, g_hi))
        g = min(max(g, g_lo), g_hi)
        lo, hi = WALL + 0.4 + 0.5 * g, width - WALL - 0.4 - 0.5 * g
        for _ in range(20):
            yc = float(rng.uniform(lo, hi))
            if prev is None or abs(yc - prev) >= 1.0:
                break
        else:
            raise Reject("no doorway position 1 m from the previous one")
        y0 = snap(yc - 0.5 * g)
        c.rect(x, 0.0, snap(x + thick[k]), width)
        c.clear(x, y0, snap(x + thick[k]), snap(y0 + g))
        doors.append({"x": x, "width": g, "y": round(y0 + 0.5 * g, 3), "thickness": thick[k]})
        prev = y0 + 0.5 * g
        x = snap(x + thick[k])
    start = (round(WALL + float(rng.uniform(1.0, 1.5)), 3), round(float(rng.uniform(WALL + 0.8, width - WALL - 0.8)), 3))
    goal = (round(length - WALL - float(rng.uniform(1.0, 1.5)), 3), round(float(rng.uniform(WALL + 0.8, width - WALL - 0.8)), 3))
    heading = round(float(rng.uniform(-0.5, 0.5)), 4)
    params = {"hall": [length, width], "doors": doors}
    widths = ", ".join(f"{d['width']:.2f}" for d in doors)
    desc = (f"{n_walls} walls with doorways {widths} m wide "
            f"(robot {2 * radius:.2f} m) in a {length:.1f} x {width:.1f} m hall; radius {radius}")
    return Draft(grid=c.grid("doors"), start=Pose2D(start[0], start[1], heading), goals=(goal,), radius=radius,
                 params=params, description=desc)
