"""The simulated world: an occupancy grid plus obstacles the map does not know about.

Frames and units: map frame, metres, radians (REP-103, yaw CCW from +x). Every query is a pure
function of simulated time ``t`` (seconds since the start of the run): the world holds no clock.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from agv_runtime.planning.grid_map import GridMap


@njit(cache=True, nogil=True)
def _route_positions(pts, cum, counts, speed, start, loop, times):  # pragma: no cover - compiled
    """(T, D, 2) centres of D route-following disks at ``times`` (T,): the arithmetic of
    :meth:`DynamicObstacle.position` on routes packed into (D, P, 2) points and (D, P)
    cumulative lengths (``counts`` valid rows each, the loop's closing point included)."""
    nt = times.shape[0]
    nd = counts.shape[0]
    out = np.empty((nt, nd, 2))
    for d in range(nd):
        m = counts[d]
        total = cum[d, m - 1]
        for q in range(nt):
            if total <= 0.0:
                out[q, d, 0] = pts[d, 0, 0]
                out[q, d, 1] = pts[d, 0, 1]
                continue
            s = max(times[q] - start[d], 0.0) * speed[d]
            if loop[d]:
                s = np.mod(s, total)
            elif s > total:
                s = total
            # searchsorted(cum, s, side="right") - 1, clipped to [0, m - 2]
            k = 0
            while k + 1 < m and cum[d, k + 1] <= s:
                k += 1
            if k > m - 2:
                k = m - 2
            seg = cum[d, k + 1] - cum[d, k]
            frac = (s - cum[d, k]) / seg if seg > 0 else 0.0
            for a in range(2):
                p0 = pts[d, k, a]
                out[q, d, a] = p0 + (pts[d, k + 1, a] - p0) * frac
    return out


@dataclass(frozen=True)
class BoxObstacle:
    """A static rectangle: centre (m), full size along its own x and y (m), yaw (rad)."""

    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0

    def corners(self) -> np.ndarray:
        """(4, 2) corners in the map frame, counter-clockwise."""
        hw, hh = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[hw, hh], [-hw, hh], [-hw, -hh], [hw, -hh]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(self.center)


@dataclass(frozen=True)
class CircleObstacle:
    """A static disk: centre (m) and radius (m)."""

    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class DynamicObstacle:
    """A disk of ``radius`` (m) moving at ``speed`` (m/s) along ``waypoints`` (m, map frame).

    Before ``start_time`` (s) it waits at the first waypoint. Without ``loop`` it stops at the
    last waypoint; with ``loop`` the polyline is closed (last -> first) and driven round and
    round, so two waypoints give a back-and-forth crossing.
    """

    radius: float
    waypoints: tuple[tuple[float, float], ...]
    speed: float
    loop: bool = False
    start_time: float = 0.0
    _pts: np.ndarray = field(init=False, repr=False, compare=False)  # set by __post_init__
    _cum: np.ndarray = field(init=False, repr=False, compare=False)  # set by __post_init__

    def __post_init__(self) -> None:
        pts = np.asarray(self.waypoints, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] < 1:
            raise ValueError("DynamicObstacle needs at least one waypoint")
        if self.loop and pts.shape[0] > 1:
            pts = np.vstack([pts, pts[:1]])
        seg = np.hypot(*np.diff(pts, axis=0).T) if pts.shape[0] > 1 else np.zeros(0)
        object.__setattr__(self, "_pts", pts)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def route_length(self) -> float:
        """Length of one pass (m); for ``loop`` the closed polyline."""
        return float(self._cum[-1])

    def position(self, t: float | np.ndarray) -> np.ndarray:
        """Centre (m) at simulated time(s) ``t``: shape (2,) for a scalar, (len(t), 2) for an array."""
        tt = np.asarray(t, dtype=np.float64)
        s = np.maximum(tt - self.start_time, 0.0) * self.speed
        total = self._cum[-1]
        if total <= 0.0:
            out = np.broadcast_to(self._pts[0], tt.shape + (2,)).copy()
            return out
        s = np.mod(s, total) if self.loop else np.minimum(s, total)
        k = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._cum) - 2)
        seg_len = self._cum[k + 1] - self._cum[k]
        frac = np.where(seg_len > 0, (s - self._cum[k]) / np.where(seg_len > 0, seg_len, 1.0), 0.0)
        p0, p1 = self._pts[k], self._pts[k + 1]
        return p0 + (p1 - p0) * frac[..., None]


@dataclass(frozen=True, eq=False)
class World:
    """Grid map + static boxes and circles + dynamic disks.

    ``unknown_is_obstacle``: unknown map cells block rays and collide (the safe choice that
    matches paper.md §1's default for planning).
    """

    grid: GridMap
    boxes: tuple[BoxObstacle, ...] = ()
    circles: tuple[CircleObstacle, ...] = ()
    dynamic: tuple[DynamicObstacle, ...] = ()
    unknown_is_obstacle: bool = True
    _mask: np.ndarray = field(init=False, repr=False)  # set by __post_init__
    _boxes: np.ndarray = field(init=False, repr=False)  # set by __post_init__
    _routes: tuple[np.ndarray, ...] = field(init=False, repr=False)  # set by __post_init__
    _static_circles: np.ndarray = field(init=False, repr=False)  # set by __post_init__

    def __post_init__(self) -> None:
        object.__setattr__(self, "_mask", self.grid.obstacle_mask(self.unknown_is_obstacle))
        arr = np.array(
            [[b.center[0], b.center[1], 0.5 * b.size[0], 0.5 * b.size[1], b.yaw] for b in self.boxes],
            dtype=np.float64,
        ).reshape(-1, 5)
        object.__setattr__(self, "_boxes", arr)
        circ = np.array([(c.center[0], c.center[1], c.radius) for c in self.circles], dtype=np.float64)
        object.__setattr__(self, "_static_circles", circ.reshape(-1, 3))
        object.__setattr__(self, "_routes", _pack_routes(self.dynamic))

    @property
    def mask(self) -> np.ndarray:
        """bool [ny, nx]: True where the map cell is an obstacle (read-only by convention)."""
        return self._mask

    def skip_distance(self) -> np.ndarray:
        """int32 [ny, nx]: chessboard distance (cells) from each free cell to the nearest obstacle
        cell (0 on obstacles; huge on a map without any), for the ray caster's empty-space
        skipping. Computed on first use."""
        skip = self.__dict__.get("_skip")
        if skip is None:
            from scipy import ndimage

            if self._mask.any():
                skip = ndimage.distance_transform_cdt(~self._mask, metric="chessboard").astype(np.int32)
            else:
                skip = np.full(self._mask.shape, np.iinfo(np.int32).max // 4, dtype=np.int32)
            object.__setattr__(self, "_skip", skip)
        return skip

    def box_trig(self) -> np.ndarray:
        """(K, 2) cos and sin of each box's yaw."""
        trig = self.__dict__.get("_box_trig")
        if trig is None:
            trig = np.ascontiguousarray(np.column_stack([np.cos(self._boxes[:, 4]), np.sin(self._boxes[:, 4])]))
            object.__setattr__(self, "_box_trig", trig)
        return trig

    def box_array(self) -> np.ndarray:
        """(K, 5) boxes as [cx, cy, half_w, half_h, yaw] (m, rad)."""
        return self._boxes

    def circle_array(self) -> np.ndarray:
        """(M, 3) static disks [x, y, r] (m)."""
        return self._static_circles

    def circles_at(self, t: float) -> np.ndarray:
        """(M, 3) disks [x, y, r] (m) present at simulated time ``t``: static, then dynamic."""
        if not self.dynamic:
            return self._static_circles
        pos = self.dynamic_positions(np.array([float(t)]))[0]
        dyn = np.column_stack([pos, self._routes[-1]])
        return np.vstack([self._static_circles, dyn])

    def dynamic_positions(self, times: np.ndarray) -> np.ndarray:
        """(len(times), D, 2) centres of the dynamic obstacles at each time (m)."""
        times = np.ascontiguousarray(times, dtype=np.float64).reshape(-1)
        if not self.dynamic:
            return np.zeros((times.size, 0, 2))
        pts, cum, counts, speed, start, loop, _radii = self._routes
        return _route_positions(pts, cum, counts, speed, start, loop, times)

    def dynamic_radii(self) -> np.ndarray:
        """(D,) radii of the dynamic obstacles (m)."""
        return self._routes[-1]

    def max_obstacle_speed(self) -> float:
        """Fastest dynamic obstacle (m/s), for choosing collision sub-steps."""
        return max((d.speed for d in self.dynamic), default=0.0)


def _pack_routes(dynamic: Sequence[DynamicObstacle]) -> tuple[np.ndarray, ...]:
    """The dynamic obstacles' routes as the arrays :func:`_route_positions` takes, plus radii."""
    d = len(dynamic)
    m = max((o._pts.shape[0] for o in dynamic), default=1)
    pts = np.zeros((d, m, 2))
    cum = np.zeros((d, m))
    counts = np.zeros(d, dtype=np.int64)
    for k, o in enumerate(dynamic):
        n = o._pts.shape[0]
        pts[k, :n] = o._pts
        cum[k, :n] = o._cum
        counts[k] = n
    if d and counts.min() < 2:
        # A single waypoint: a second identical point keeps the segment arithmetic uniform.
        for single in np.nonzero(counts < 2)[0]:
            if m < 2:
                pts = np.concatenate([pts, pts], axis=1)
                cum = np.concatenate([cum, cum], axis=1)
                m = 2
            pts[single, 1] = pts[single, 0]
            cum[single, 1] = cum[single, 0]
            counts[single] = 2
    speed = np.array([o.speed for o in dynamic], dtype=np.float64)
    start = np.array([o.start_time for o in dynamic], dtype=np.float64)
    loop = np.array([o.loop and o._pts.shape[0] > 1 for o in dynamic], dtype=np.bool_)
    radii = np.array([o.radius for o in dynamic], dtype=np.float64)
    return pts, cum, counts, speed, start, loop, radii
