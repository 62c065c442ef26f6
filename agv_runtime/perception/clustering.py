"""Clusters of LiDAR returns: jump segmentation along the scan, disk centre and radius.

The returns are walked in beam order (the scan is a polar sweep, so neighbours in the sweep are
neighbours in space unless a depth jump separates them). Two successive candidate returns belong
to one cluster when

    distance <= jump_distance + jump_ratio * rho + rho * angle_increment * (gap - 1)

with ``rho`` the nearer of their ranges and ``gap`` the difference of their beam indices: the
range-adaptive part lets a surface seen at a slant stay whole at long range, and the last term
lets a cluster continue across up to ``max_gap_beams`` skipped beams (explained by the map,
without a return or hitting something nearer in front) by the arc those beams span, so the two
legs of a person or a cart behind a post stay one cluster.

A LiDAR sees only the near arc of a disk. For a disk of radius r far from the sensor, the
returns are spread uniformly across its width (equal angle steps) and their mean depth lies
(pi / 4) r in front of the centre (the mean of sqrt(r^2 - y^2) over y uniform in [-r, r]), so
the centre is the centroid pushed away from the sensor by that much. r is half the cluster's
width across the line of sight, plus one beam spacing (each end return stands for half a beam
on either side).

Frames and units: returns in the robot frame (the scan's; the sensor at the origin), centres in
the map frame; metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from agv_runtime.config.sections.perception import TrackingConfig
from agv_runtime.types import Pose2D, Scan

_CENTRE_SHIFT = math.pi / 4.0


@dataclass(frozen=True, eq=False)
class Clusters:
    """K clusters: centre ``xy`` (K, 2) in the map frame (m), ``radius`` (K,) m, ``extent`` (K,)
    bounding-box diagonal (m), ``count`` (K,) returns, ``occluded`` (K,) partly hidden (by
    something nearer or the edge of the field of view: centre and radius are less certain);
    ``label`` (M,) the cluster of each candidate return (-1: none, dropped as too small or too
    large)."""

    xy: np.ndarray
    radius: np.ndarray
    extent: np.ndarray
    count: np.ndarray
    occluded: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return int(self.radius.shape[0])


@njit(nogil=True, cache=True)
def _occluded(idx: np.ndarray, rng: np.ndarray, scan_r: np.ndarray, scan_valid: np.ndarray, start: int, stop: int,
              jump_distance: float) -> bool:  # pragma: no cover - compiled
    """True when something nearer hides part of the cluster ``start:stop``: a return nearer by
    more than ``jump_distance`` on one of the two beams beside either end or on a skipped beam
    inside, or an end at the edge of the field of view."""
    nb = scan_r.shape[0]
    first = idx[start]
    last = idx[stop - 1]
    if first == 0 or last == nb - 1:
        return True
    for b in (first - 1, first - 2):
        if b < 0:
            break
        if scan_valid[b] and scan_r[b] < rng[start] - jump_distance:
            return True
    for b in (last + 1, last + 2):
        if b >= nb:
            break
        if scan_valid[b] and scan_r[b] < rng[stop - 1] - jump_distance:
            return True
    for q in range(start + 1, stop):
        near = min(rng[q], rng[q - 1]) - jump_distance
        for b in range(idx[q - 1] + 1, idx[q]):
            if scan_valid[b] and scan_r[b] < near:
                return True
    return False


@njit("int64(int64[::1], float64[::1], float64[::1], float64[::1], float64[::1], boolean[::1], float64, float64, "
      "float64, int64, int64, float64, float64, float64, float64, float64[::1], float64[:, ::1], float64[::1], "
      "float64[::1], int64[::1], boolean[::1], int64[::1])", nogil=True, cache=True)
def _segment(idx: np.ndarray, px: np.ndarray, py: np.ndarray, rng: np.ndarray, scan_r: np.ndarray,
             scan_valid: np.ndarray, inc: float, jump_distance: float, jump_ratio: float, max_gap: int,
             min_points: int, max_extent: float, min_radius: float, max_radius: float, max_range: float,
             pose: np.ndarray, out_xy: np.ndarray, out_r: np.ndarray, out_ext: np.ndarray, out_n: np.ndarray,
             out_occ: np.ndarray, label: np.ndarray) -> int:  # pragma: no cover
    m = idx.shape[0]
    k = 0
    start = 0
    for i in range(1, m + 1):
        split = i == m
        if not split:
            gap = idx[i] - idx[i - 1]
            rho = min(rng[i], rng[i - 1])
            thr = jump_distance + jump_ratio * rho + rho * inc * (gap - 1)
            dx = px[i] - px[i - 1]
            dy = py[i] - py[i - 1]
            split = gap > max_gap + 1 or dx * dx + dy * dy > thr * thr
        if not split:
            continue
        n = i - start
        keep = n >= min_points
        if keep:
            sx = 0.0
            sy = 0.0
            x0 = px[start]
            x1 = x0
            y0 = py[start]
            y1 = y0
            rmin = rng[start]
            for q in range(start, i):
                sx += px[q]
                sy += py[q]
                x0 = min(x0, px[q])
                x1 = max(x1, px[q])
                y0 = min(y0, py[q])
                y1 = max(y1, py[q])
                rmin = min(rmin, rng[q])
            ext = math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2)
            keep = ext <= max_extent
        if keep:
            occ = _occluded(idx, rng, scan_r, scan_valid, start, i, jump_distance)
        if keep:
            cx = sx / n
            cy = sy / n
            d = math.sqrt(cx * cx + cy * cy)
            if d > 0.0:
                ux = cx / d
                uy = cy / d
            else:
                ux = 1.0
                uy = 0.0
            lo = 1e18
            hi = -1e18
            for q in range(start, i):
                lat = -uy * px[q] + ux * py[q]
                lo = min(lo, lat)
                hi = max(hi, lat)
            r = 0.5 * (hi - lo + rmin * inc)
            r = min(max(r, min_radius), max_radius)
            # Centre in the robot frame, then to the map frame with pose = (x, y, cos, sin).
            rx = cx + _CENTRE_SHIFT * r * ux
            ry = cy + _CENTRE_SHIFT * r * uy
            keep = rx * rx + ry * ry <= max_range * max_range
        if keep:
            out_xy[k, 0] = pose[0] + pose[2] * rx - pose[3] * ry
            out_xy[k, 1] = pose[1] + pose[3] * rx + pose[2] * ry
            out_r[k] = r
            out_ext[k] = ext
            out_n[k] = n
            out_occ[k] = occ
            for q in range(start, i):
                label[q] = k
            k += 1
        else:
            for q in range(start, i):
                label[q] = -1
        start = i
    return k


@njit("int64(float64[::1], boolean[::1], float64[::1], float64[::1], float64, float64, float64[::1], "
      "int64[::1], float64[::1], float64[::1], float64[::1], float64[:, ::1])", nogil=True, cache=True)
def _candidates(ranges: np.ndarray, valid: np.ndarray, cos_a: np.ndarray, sin_a: np.ndarray, range_min: float,
                range_max: float, pose: np.ndarray, beam: np.ndarray, px: np.ndarray, py: np.ndarray,
                rng: np.ndarray, mxy: np.ndarray) -> int:  # pragma: no cover
    m = 0
    for b in range(ranges.shape[0]):
        r = ranges[b]
        if valid[b] and range_min <= r <= range_max:
            x = r * cos_a[b]
            y = r * sin_a[b]
            beam[m] = b
            px[m] = x
            py[m] = y
            rng[m] = r
            mxy[m, 0] = pose[0] + pose[2] * x - pose[3] * y
            mxy[m, 1] = pose[1] + pose[3] * x + pose[2] * y
            m += 1
    return m


def candidates(scan: Scan, cos_a: np.ndarray, sin_a: np.ndarray, max_range: float,
               pose: Pose2D) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The valid returns of ``scan`` within [range_min, ``max_range``] (m), in beam order:
    beam indices (M,), robot-frame end points ``px``, ``py`` (M,), ranges (M,) and map-frame
    end points (M, 2) with ``pose``; ``cos_a``, ``sin_a`` of the scan's beam angles."""
    nb = scan.count
    beam = np.empty(nb, dtype=np.int64)
    px, py, rng = np.empty(nb), np.empty(nb), np.empty(nb)
    mxy = np.empty((nb, 2))
    p = np.array([pose.x, pose.y, math.cos(pose.theta), math.sin(pose.theta)])
    m = _candidates(np.ascontiguousarray(scan.ranges), np.ascontiguousarray(scan.valid), cos_a, sin_a,
                    float(scan.range_min), float(max_range), p, beam, px, py, rng, mxy)
    return beam[:m], px[:m], py[:m], rng[:m], mxy[:m]


def cluster_returns(scan: Scan, idx: np.ndarray, px: np.ndarray, py: np.ndarray, rng: np.ndarray, pose: Pose2D,
                    cfg: TrackingConfig) -> Clusters:
    """Cluster the candidate returns of ``scan``: beam indices ``idx`` (M,) ascending, robot-frame
    end points ``px``, ``py`` (M,) and ranges ``rng`` (M,) (m); centres go to the map frame with
    ``pose``. Clusters whose centre lies beyond ``cfg.max_range`` are dropped (the candidates
    reach ``max_extent`` farther, so an obstacle at the limit is seen whole, not growing out of
    it). ``cfg``: a :class:`~agv_runtime.config.sections.perception.TrackingConfig`."""
    m = int(idx.shape[0])
    xy = np.empty((m, 2))
    r = np.empty(m)
    ext = np.empty(m)
    n = np.empty(m, dtype=np.int64)
    occ = np.empty(m, dtype=np.bool_)
    label = np.full(m, -1, dtype=np.int64)
    k = 0
    if m:
        p = np.array([pose.x, pose.y, math.cos(pose.theta), math.sin(pose.theta)])
        k = _segment(np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(px, dtype=np.float64),
                     np.ascontiguousarray(py, dtype=np.float64), np.ascontiguousarray(rng, dtype=np.float64),
                     np.ascontiguousarray(scan.ranges), np.ascontiguousarray(scan.valid),
                     abs(float(scan.angle_increment)), float(cfg.jump_distance),
                     float(cfg.jump_ratio), int(cfg.max_gap_beams), int(cfg.min_points), float(cfg.max_extent),
                     float(cfg.min_radius), float(cfg.max_radius), float(cfg.max_range), p, xy, r, ext, n, occ, label)
    return Clusters(xy=xy[:k], radius=r[:k], extent=ext[:k], count=n[:k], occluded=occ[:k], label=label)
