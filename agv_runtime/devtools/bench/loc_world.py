"""A generated floor map, scans of it and a waypoint drive, for localization tests and bench.

Scans come from the simulator's ray caster (agv_runtime/devtools/sim/raycast.py) through :class:`SimLidar`.
Frames and units: map frame, metres, radians (REP-103).
"""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.world import World
from agv_runtime.planning.grid_map import FREE, OCCUPIED, GridMap
from agv_runtime.types import Pose2D, Scan


def generated_floor_map(width_m: float = 30.0, height_m: float = 20.0, resolution: float = 0.05, seed: int = 7) -> GridMap:
    """A walled hall with shelves, pillars and a few irregular boxes: no symmetry to fool a matcher."""
    rng = np.random.default_rng(seed)
    nx, ny = int(round(width_m / resolution)), int(round(height_m / resolution))
    occ = np.full((ny, nx), FREE, dtype=np.int8)

    def box(x0, y0, x1, y1):
        i0, i1 = int(x0 / resolution), int(math.ceil(x1 / resolution))
        j0, j1 = int(y0 / resolution), int(math.ceil(y1 / resolution))
        occ[max(j0, 0) : min(j1, ny), max(i0, 0) : min(i1, nx)] = OCCUPIED

    wall = 0.2
    box(0, 0, width_m, wall)
    box(0, height_m - wall, width_m, height_m)
    box(0, 0, wall, height_m)
    box(width_m - wall, 0, width_m, height_m)
    # Shelf rows with gaps at different places, so aisles differ from each other.
    for k, x in enumerate(np.arange(4.0, width_m - 3.0, 4.5)):
        gap = 3.0 + 2.5 * k % (height_m - 8.0)
        box(x, 2.5, x + 0.8, 2.5 + gap)
        box(x, 2.5 + gap + 1.6, x + 0.8, height_m - 2.5)
    # Pillars and boxes at random places.
    for _ in range(14):
        cx, cy = rng.uniform(1.5, width_m - 1.5), rng.uniform(1.5, height_m - 1.5)
        w, h = rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.2)
        box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
    return GridMap(occ, resolution, 0.0, 0.0, name=f"generated-{seed}")


class SimLidar:
    """LMS111 scans (541 beams over 270 deg, robot frame) of a GridMap, cast by the simulator's
    exact ray caster (:func:`agv_runtime.devtools.sim.raycast.simulate_scan` on a :class:`agv_runtime.devtools.sim.world.World`
    of the map alone; unknown cells block rays, as in the simulator)."""

    def __init__(self, grid: GridMap):
        self.grid = grid
        self.world = World(grid)

    def scan(
        self,
        pose: Pose2D,
        stamp: float = 0.0,
        rng: np.random.Generator | None = None,
        noise_std: float = 0.0,
        range_max: float = 20.0,
    ) -> Scan:
        """A scan taken at ``pose`` (map frame) stamped ``stamp`` (s), with Gaussian range noise
        of ``noise_std`` (m, drawn from ``rng``) and no return beyond ``range_max`` (m)."""
        model = LidarModel(noise_std=noise_std if rng is not None else 0.0, range_max=range_max)
        return simulate_scan(self.world, pose, stamp, model, rng if rng is not None else np.random.default_rng(0)).scan


def waypoint_drive(
    start: Pose2D, waypoints: list[tuple[float, float]], v: float, omega: float, dt: float, track_width: float
) -> list[tuple[float, Pose2D, float, float]]:
    """True motion of a differential-drive robot visiting ``waypoints``: turn in place, drive straight.

    Returns samples ``(t, pose, left_m, right_m)`` every ``dt`` seconds, with cumulative true wheel
    travel (m). Speeds: ``v`` (m/s) on straights, ``omega`` (rad/s) on turns.
    """
    out = [(0.0, start, 0.0, 0.0)]
    pose, t, left, right = start, 0.0, 0.0, 0.0
    for wx, wy in waypoints:
        heading = math.atan2(wy - pose.y, wx - pose.x)
        turn = math.remainder(heading - pose.theta, 2.0 * math.pi)
        n = max(1, int(math.ceil(abs(turn) / (omega * dt))))
        for k in range(1, n + 1):
            th = pose.theta + turn * k / n
            t += dt
            left -= 0.5 * track_width * turn / n
            right += 0.5 * track_width * turn / n
            out.append((t, Pose2D(pose.x, pose.y, math.remainder(th, 2.0 * math.pi)), left, right))
        pose = out[-1][1]
        dist = math.hypot(wx - pose.x, wy - pose.y)
        n = max(1, int(math.ceil(dist / (v * dt))))
        x0, y0 = pose.x, pose.y
        for k in range(1, n + 1):
            t += dt
            left += dist / n
            right += dist / n
            out.append((t, Pose2D(x0 + (wx - x0) * k / n, y0 + (wy - y0) * k / n, pose.theta), left, right))
        pose = out[-1][1]
    return out
