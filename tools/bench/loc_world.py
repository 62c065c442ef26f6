"""A generated floor map and a small vectorised grid ray caster, for localization tests and bench.

This is a stand-in until the simulator's own ray caster (tools/sim) is in main: it needs only a
GridMap. Frames and units: map frame, metres, radians (REP-103).

Ray casting is sphere tracing on the map's Euclidean distance transform: every ray advances by
the clearance to the nearest occupied cell (always safe), switching to quarter-cell steps near
surfaces, and the hit is refined by bisection to ~1 mm. All beams of a scan move together.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from agv_runtime.planning.grid_map import FREE, OCCUPIED, GridMap
from agv_runtime.types import Pose2D, Scan

LMS111_ANGLE_MIN = -math.radians(135.0)
LMS111_INCREMENT = math.radians(0.5)  # 541 beams over 270 degrees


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


class GridRayCaster:
    """Casts LiDAR beams against a GridMap's occupied cells (unknown cells are transparent)."""

    def __init__(self, grid: GridMap):
        self.grid = grid
        self.occupied = grid.occupancy >= grid.occupied_thresh
        # Clearance from a point to the nearest occupied cell's boundary is at least the distance
        # between centres minus half a cell diagonal.
        self.clearance = ndimage.distance_transform_edt(~self.occupied) * grid.resolution - grid.resolution * 0.71

    def _lookup(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = self.grid
        i = np.floor((x - g.origin_x) / g.resolution).astype(np.int64)
        j = np.floor((y - g.origin_y) / g.resolution).astype(np.int64)
        inside = (i >= 0) & (i < g.width) & (j >= 0) & (j < g.height)
        flat = np.where(inside, j * g.width + i, 0)
        return inside, self.occupied.ravel()[flat] & inside, self.clearance.ravel()[flat]

    def cast(self, x: float, y: float, angles: np.ndarray, range_max: float = 20.0, range_min: float = 0.05) -> np.ndarray:
        """Ranges (m) from (x, y) along map-frame ``angles``; NaN where nothing is hit."""
        angles = np.asarray(angles, dtype=np.float64)
        dx, dy = np.cos(angles), np.sin(angles)
        r = np.full(angles.shape, range_min)
        hit_r = np.full(angles.shape, np.nan)
        active = np.arange(angles.size)
        quarter = self.grid.resolution * 0.25
        for _ in range(20000):
            if active.size == 0:
                break
            ra = r[active]
            inside, occ, clear = self._lookup(x + ra * dx[active], y + ra * dy[active])
            hit_r[active[occ]] = ra[occ]
            keep = ~(occ | ~inside | (ra > range_max))
            active = active[keep]
            r[active] += np.maximum(clear[keep], quarter)
        # Bisection between the last free sample (at most a quarter cell back) and the hit.
        h = np.flatnonzero(np.isfinite(hit_r))
        hi = hit_r[h]
        lo = np.maximum(hi - quarter, range_min)
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            _, o, _ = self._lookup(x + mid * dx[h], y + mid * dy[h])
            hi = np.where(o, mid, hi)
            lo = np.where(o, lo, mid)
        out = np.full(angles.shape, np.nan)
        out[h] = hi
        out[out > range_max] = np.nan
        return out

    def scan(
        self,
        pose: Pose2D,
        stamp: float = 0.0,
        rng: np.random.Generator | None = None,
        noise_std: float = 0.0,
        angle_min: float = LMS111_ANGLE_MIN,
        angle_increment: float = LMS111_INCREMENT,
        count: int = 541,
        range_max: float = 20.0,
    ) -> Scan:
        """An LMS111-like scan (robot frame) taken at ``pose``, with Gaussian range noise."""
        beam = angle_min + angle_increment * np.arange(count)
        ranges = self.cast(pose.x, pose.y, beam + pose.theta, range_max=range_max)
        if rng is not None and noise_std > 0:
            ranges = ranges + rng.normal(0.0, noise_std, ranges.shape)
        return Scan.from_ranges(stamp, angle_min, angle_increment, ranges, range_max=range_max)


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
