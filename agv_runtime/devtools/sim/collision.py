"""Collision and clearance of the robot disk against the map and the extra obstacles.

Definitions (issue 7): *collision* = the robot disk overlaps an occupied map cell or an obstacle;
*clearance* = distance from the disk to the nearest obstacle = D - r_rob, where D is the
distance from the disk centre to the nearest obstacle point (0 when the centre is inside one).
Collision is therefore clearance < 0; touching (clearance = 0) is not a collision.

Map obstacles are the occupied cells as full squares. D to them is exact: a compiled search of
the thin annulus of cells that can hold the nearest square, known from the exact
centre-to-centre distance transform (agv_runtime.planning.risk.edt_squared). Boxes, circles and the
moving disks (at each sample's own time) are exact analytic distances, in one compiled loop.
Units: metres, map frame; times in simulated seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from agv_runtime.devtools.sim.world import World
from agv_runtime.planning.risk import edt_squared


@njit(cache=True, nogil=True, inline="always")
def _square_distance(x, y, ox, oy, res, ii, jj):  # pragma: no cover - compiled
    h = 0.5 * res
    dx = abs(x - (ox + (ii + 0.5) * res)) - h
    dy = abs(y - (oy + (jj + 0.5) * res)) - h
    return math.hypot(dx if dx > 0.0 else 0.0, dy if dy > 0.0 else 0.0)


@njit(cache=True, nogil=True)
def _grid_distance_kernel(mask, d_c, ox, oy, res, xy, out):  # pragma: no cover - compiled
    """Exact distance from each point to the nearest obstacle cell square (0 inside one).

    For a point in free cell c, ``d_c[c]`` is the distance (cells) from c's centre to the
    nearest obstacle cell centre. The nearest *square* to the point has its centre q with
    d_c <= |q - c| <= d_c + 1.5 sqrt(2) (the point is within sqrt(2)/2 of c's centre, a square's
    nearest point within sqrt(2)/2 of its centre), so only the lattice annulus between those
    radii is searched. Points off the map search square rings outwards instead."""
    ny, nx = mask.shape
    slack = 1.5 * math.sqrt(2.0) + 1e-9
    for p in range(xy.shape[0]):
        x = xy[p, 0]
        y = xy[p, 1]
        i = int(math.floor((x - ox) / res))
        j = int(math.floor((y - oy) / res))
        best = np.inf
        if 0 <= i < nx and 0 <= j < ny:
            if mask[j, i]:
                out[p] = 0.0
                continue
            r_in = d_c[j, i] - 1e-9
            r_out = d_c[j, i] + slack
            ro = int(math.floor(r_out))
            for dj in range(-ro, ro + 1):
                jj = j + dj
                if jj < 0 or jj >= ny:
                    continue
                a = r_out * r_out - dj * dj
                if a < 0.0:
                    continue
                hi = int(math.floor(math.sqrt(a)))
                b = r_in * r_in - dj * dj
                lo = int(math.ceil(math.sqrt(b))) if b > 0.0 else 0
                for di in range(lo, hi + 1):
                    for ii in (i + di, i - di):
                        if 0 <= ii < nx and mask[jj, ii]:
                            d = _square_distance(x, y, ox, oy, res, ii, jj)
                            if d < best:
                                best = d
                        if di == 0:
                            break
            out[p] = best
            continue
        k = 0
        while True:
            if (k - 1) * res >= best:
                break
            if i - k < 0 and i + k >= nx and j - k < 0 and j + k >= ny:
                break
            for jj in range(max(j - k, 0), min(j + k, ny - 1) + 1):
                edge = jj == j - k or jj == j + k
                step = 1 if edge else max(2 * k, 1)  # a ring's top and bottom rows whole, else its two ends
                for ii in range(i - k, i + k + 1, step):
                    if 0 <= ii < nx and mask[jj, ii]:
                        d = _square_distance(x, y, ox, oy, res, ii, jj)
                        if d < best:
                            best = d
            k += 1
        out[p] = best


@njit(cache=True, nogil=True)
def _shape_distance_kernel(xy, boxes, box_cs, circles, dyn_pos, dyn_r, out):  # pragma: no cover - compiled
    """Distance from point p to the nearest box, circle or dynamic disk (dyn_pos[p] is where the
    disks are at that point's time); 0 inside; inf when there are none. ``box_cs`` (K, 2): the
    cosine and sine of each box's yaw."""
    for p in range(xy.shape[0]):
        x = xy[p, 0]
        y = xy[p, 1]
        best = np.inf
        for m in range(circles.shape[0]):
            d = math.hypot(x - circles[m, 0], y - circles[m, 1]) - circles[m, 2]
            if d < best:
                best = d
        for m in range(boxes.shape[0]):
            px = x - boxes[m, 0]
            py = y - boxes[m, 1]
            c = box_cs[m, 0]
            s = box_cs[m, 1]
            lx = abs(c * px + s * py) - boxes[m, 2]
            ly = abs(-s * px + c * py) - boxes[m, 3]
            d = math.hypot(lx if lx > 0.0 else 0.0, ly if ly > 0.0 else 0.0)
            if d < best:
                best = d
        for m in range(dyn_r.shape[0]):
            d = math.hypot(x - dyn_pos[p, m, 0], y - dyn_pos[p, m, 1]) - dyn_r[m]
            if d < best:
                best = d
        out[p] = best if best > 0.0 else 0.0


@dataclass(frozen=True, eq=False)
class ClearanceField:
    """Distances from points to the world's obstacles for a disk robot of ``robot_radius`` (m)."""

    world: World
    robot_radius: float
    _d_c: np.ndarray = field(init=False, repr=False)  # set by __post_init__
    _any: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        mask = self.world.mask
        any_obstacle = bool(mask.any())
        object.__setattr__(self, "_any", any_obstacle)
        # Cells from each cell centre to the nearest obstacle cell centre (exact EDT, compiled).
        d_c = np.sqrt(edt_squared(np.ascontiguousarray(mask))) if any_obstacle else np.zeros(mask.shape)
        object.__setattr__(self, "_d_c", d_c)

    def grid_distance(self, xy: np.ndarray) -> np.ndarray:
        """(P,) exact distance (m) from points ``xy`` (P, 2) to the nearest obstacle cell square
        (0 inside one; inf if the map has no obstacle)."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        p = xy.shape[0]
        if not self._any or p == 0:
            return np.full(p, np.inf)
        g = self.world.grid
        out = np.empty(p)
        _grid_distance_kernel(self.world.mask, self._d_c, float(g.origin_x), float(g.origin_y),
                              float(g.resolution), xy, out)
        return out

    def shape_distance(self, xy: np.ndarray, times: np.ndarray | float) -> np.ndarray:
        """(P,) distance (m) from points ``xy`` (P, 2) at simulated ``times`` (P,) to the nearest
        static box, static circle or dynamic disk (0 inside; inf when there are none)."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        times = np.asarray(times, dtype=np.float64)
        if times.shape != (xy.shape[0],):
            times = np.full(xy.shape[0], float(times)) if times.ndim == 0 else np.broadcast_to(times, (xy.shape[0],))
        w = self.world
        out = np.empty(xy.shape[0])
        _shape_distance_kernel(xy, w.box_array(), w.box_trig(), w.circle_array(), w.dynamic_positions(times),
                               w.dynamic_radii(), out)
        return out

    def distance_parts(self, xy, t: float) -> dict[str, float]:
        """Distance (m) from the point ``xy`` at time ``t`` to the map (``map``), the static
        boxes and circles (``static``) and the moving disks (``dynamic``); inf where none."""
        p = np.ascontiguousarray([xy], dtype=np.float64).reshape(1, 2)
        w = self.world
        static = np.empty(1)
        _shape_distance_kernel(p, w.box_array(), w.box_trig(), w.circle_array(), np.zeros((1, 0, 2)), np.zeros(0),
                               static)
        dyn = np.empty(1)
        _shape_distance_kernel(p, np.zeros((0, 5)), np.zeros((0, 2)), np.zeros((0, 3)),
                               w.dynamic_positions(np.array([float(t)])),
                               w.dynamic_radii(), dyn)
        return {"map": float(self.grid_distance(p)[0]), "static": float(static[0]), "dynamic": float(dyn[0])}

    def obstacle_distance(self, xy: np.ndarray, times: np.ndarray | float) -> np.ndarray:
        """(P,) distance D (m) from each point to the nearest obstacle of any kind."""
        return np.minimum(self.grid_distance(xy), self.shape_distance(xy, times))

    def clearance(self, xy: np.ndarray, times: np.ndarray | float) -> np.ndarray:
        """(P,) clearance of the robot disk centred at ``xy`` at ``times``: D - robot_radius (m);
        negative = overlap (collision)."""
        return self.obstacle_distance(xy, times) - self.robot_radius


@dataclass(frozen=True)
class MotionCheck:
    """Result of checking one sampled motion: the smallest clearance over the samples (m), and
    the index and time (s) of the first sample in collision (-1 / nan if none)."""

    min_clearance: float
    collided: bool
    first_contact_index: int = -1
    first_contact_time: float = math.nan


def check_motion(field_: ClearanceField, poses: np.ndarray, times: np.ndarray) -> MotionCheck:
    """Check the sampled motion ``poses`` (P, >=2) [x, y, ...] at ``times`` (P,).

    The caller samples densely enough (runners keep the relative motion of robot and obstacles
    between samples <= a few cm), so a contact missed between samples could only be a graze
    shallower than half that spacing.
    """
    poses = np.asarray(poses, dtype=np.float64)
    c = field_.clearance(poses[:, :2], times)
    bad = np.nonzero(c < 0.0)[0]
    if bad.size:
        k = int(bad[0])
        return MotionCheck(float(c.min()), True, k, float(np.asarray(times)[k]))
    return MotionCheck(float(c.min()), False)
