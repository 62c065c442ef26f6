"""Vectorised LiDAR ray casting that produces LMS111-like scans.

Geometry (see ../shared/design/lms111.md "Angles"): the SICK frame has 0 deg to the right and
90 deg straight ahead; the LMS111 sweeps SICK -45 deg .. 225 deg counter-clockwise, so beam k of
N is at SICK angle ``-45 deg + k * 270 deg / (N - 1)``, i.e. robot-frame angle
``-135 deg + k * step`` (ROS = SICK - 90 deg). For an upright sensor the SICK beam order is the
robot-frame CCW order; mounted upside down it is mirrored.

The grid is cast exactly (every cell boundary crossed by the ray is tested, the result a DDA
walk gives), compiled with numba, skipping empty space by the chessboard distance to the nearest
obstacle cell (:meth:`World.skip_distance`); a plain-numpy reference (:func:`cast_grid_numpy`)
holds it to account in the tests. Disks and oriented boxes are intersected analytically, each
only on the beams inside the angle it subtends and only when it is within range (a broad phase
that drops no hit), so a world with hundreds of unknown obstacles costs about what the grid
does. Units: metres, radians; map frame for poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from agv_runtime.devtools.sim.world import World
from agv_runtime.types import Pose2D, Scan

SICK_START_DEG = -45.0  # first beam, SICK frame
FOV_DEG = 270.0


@dataclass(frozen=True)
class LidarModel:
    """What the simulated LMS111 looks like.

    beams: 541 (0.5 deg) or 1081 (0.25 deg) over 270 deg. ``range_max``: no return beyond it
    (m). ``range_min``: returns nearer than this are invalid (m). ``noise_std``: Gaussian range
    noise (m, 1 sigma) on every return. ``quantize_m``: ranges are rounded to this step (the
    LMS111 reports whole millimetres; 0 disables). ``mount``: the sensor pose in the robot frame
    (x, y in m, theta = yaw in rad after the SICK -90 deg shift). ``frequency``: scans per
    second (25 or 50), used by runners to decide when a new scan exists.
    """

    beams: int = 541
    range_max: float = 20.0
    range_min: float = 0.05
    noise_std: float = 0.0
    quantize_m: float = 0.001
    mount: Pose2D = Pose2D(0.0, 0.0, 0.0)
    upside_down: bool = False
    frequency: float = 50.0

    def __post_init__(self) -> None:
        if self.beams < 2:
            raise ValueError("LidarModel.beams must be >= 2")

    @classmethod
    def lms111(cls, resolution_deg: float = 0.5, frequency: float = 50.0, noise_std: float = 0.0, **kw) -> LidarModel:
        """The LMS111 at 0.5 deg (541 beams) or 0.25 deg (1081 beams)."""
        if resolution_deg not in (0.25, 0.5):
            raise ValueError(f"LMS111 resolution must be 0.25 or 0.5 deg, got {resolution_deg!r}")
        beams = int(round(FOV_DEG / resolution_deg)) + 1
        return cls(beams=beams, frequency=frequency, noise_std=noise_std, **kw)

    @property
    def angle_increment(self) -> float:
        """Angle between beams (rad)."""
        return math.radians(FOV_DEG) / (self.beams - 1)

    @property
    def sensor_angles(self) -> np.ndarray:
        """(N,) beam angles in the sensor's ROS frame (rad), SICK beam order."""
        return math.radians(SICK_START_DEG - 90.0) + self.angle_increment * np.arange(self.beams)

    @property
    def robot_angle_min(self) -> float:
        """Robot-frame angle of the first beam of the robot-frame (CCW ordered) Scan."""
        return self.mount.theta + math.radians(SICK_START_DEG - 90.0)


@dataclass(frozen=True, eq=False)
class SimScan:
    """One simulated scan.

    ``scan``: robot-frame :class:`Scan` (beams CCW from the robot's -135 deg plus mount yaw;
    ranges measured from the sensor origin). ``sick_ranges``: (N,) metres in the order the LMS111
    sends them, 0.0 where there is no return (the device's "invalid" value), what a mock LMS111
    encodes. ``true_ranges``: noise-free distances (m), inf where nothing is hit within range.
    """

    scan: Scan
    sick_ranges: np.ndarray
    true_ranges: np.ndarray = field(repr=False)


def _grid_axis_hits(mask_flat, nx, ny, g0, g1, d0, d1, umax, along_x: bool):
    """First-hit distance (cells) for crossings of the boundaries normal to one axis.

    ``g0``/``d0``: start coordinate and direction component along the stepping axis (cells);
    ``g1``/``d1``: along the other axis. Returns (N,) distances in cells (inf for no hit).
    """
    n_axis = nx if along_x else ny
    n = g0.shape[0]
    out = np.full(n, np.inf)
    moving = np.abs(d0) > 1e-12
    if not moving.any():
        return out
    idx = np.nonzero(moving)[0]
    g0m, g1m, d0m, d1m = g0[idx], g1[idx], d0[idx], d1[idx]
    kmax = int(min(math.ceil(umax) + 1, n_axis + 1))
    k = np.arange(kmax, dtype=np.float64)
    pos = d0m > 0
    step = np.where(pos, 1.0, -1.0)
    first = np.floor(g0m) + pos  # first boundary ahead of the start
    b = first[:, None] + step[:, None] * k[None, :]  # boundary coordinates
    u = (b - g0m[:, None]) / d0m[:, None]  # distance along the ray (cells), increasing in k
    cell0 = (b - (~pos)[:, None]).astype(np.int64)  # the cell entered across that boundary
    cell1 = np.floor(g1m[:, None] + u * d1m[:, None]).astype(np.int64)
    if along_x:
        i, j = cell0, cell1
    else:
        i, j = cell1, cell0
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (u <= umax)
    flat = np.where(inside, j * nx + i, 0)
    hit = inside & mask_flat[flat]
    any_hit = hit.any(axis=1)
    first_hit = hit.argmax(axis=1)
    dist = u[np.arange(idx.size), first_hit]
    out[idx] = np.where(any_hit, dist, np.inf)
    return out


def cast_grid_numpy(world: World, x: float, y: float, angles: np.ndarray, max_range: float) -> np.ndarray:
    """Reference implementation of :func:`cast_grid` in plain numpy (beams x crossings arrays).

    Same contract as :func:`cast_grid`; slower (about 6 ms for 541 beams over 20 m) but with no
    compiled code, so the tests hold the compiled walk against it.
    """
    g = world.grid
    res = g.resolution
    nx, ny = g.width, g.height
    gx, gy = (x - g.origin_x) / res, (y - g.origin_y) / res
    mask = world.mask
    i0, j0 = math.floor(gx), math.floor(gy)
    if 0 <= i0 < nx and 0 <= j0 < ny and mask[j0, i0]:
        return np.zeros(angles.shape)
    c, s = np.cos(angles), np.sin(angles)
    umax = max_range / res
    n = angles.shape[0]
    gxa, gya = np.full(n, gx), np.full(n, gy)
    flat = mask.reshape(-1)
    ux = _grid_axis_hits(flat, nx, ny, gxa, gya, c, s, umax, along_x=True)
    uy = _grid_axis_hits(flat, nx, ny, gya, gxa, s, c, umax, along_x=False)
    return np.minimum(ux, uy) * res


@njit(cache=True, nogil=True, inline="always")
def _dda_beam(mask, skip, gx, gy, dx, dy, umax):  # pragma: no cover - compiled
    """First obstacle-cell boundary crossing (cells along the ray) from (gx, gy) in cell units,
    direction (dx, dy) (unit vector); inf when none within ``umax``. Cells off the map are free;
    a ray that is off the map and moving away from it stops there (it can never come back).

    ``skip`` [ny, nx] (int, may be 0 x 0 for none): the chessboard distance from each free cell
    to the nearest obstacle cell. No point of cell c is nearer than skip[c] - 1 cells to any
    obstacle cell, so on entering such a cell the walk jumps that far along the ray and restarts
    there (empty-space skipping); the result is the same crossing a plain walk finds."""
    ny, nx = mask.shape
    use_skip = skip.shape[0] == ny and skip.shape[1] == nx
    base = 0.0
    x0 = gx
    y0 = gy
    while True:
        i = int(math.floor(x0))
        j = int(math.floor(y0))
        if base > 0.0 and 0 <= i < nx and 0 <= j < ny and mask[j, i]:
            return base
        if dx > 0:
            step_i = 1
            t_x = base + (i + 1 - x0) / dx
            dt_x = 1.0 / dx
        elif dx < 0:
            step_i = -1
            t_x = base + (i - x0) / dx
            dt_x = -1.0 / dx
        else:
            step_i = 0
            t_x = np.inf
            dt_x = np.inf
        if dy > 0:
            step_j = 1
            t_y = base + (j + 1 - y0) / dy
            dt_y = 1.0 / dy
        elif dy < 0:
            step_j = -1
            t_y = base + (j - y0) / dy
            dt_y = -1.0 / dy
        else:
            step_j = 0
            t_y = np.inf
            dt_y = np.inf
        jumped = False
        while True:
            if t_x < t_y:
                u = t_x
                i += step_i
                t_x += dt_x
            else:
                u = t_y
                j += step_j
                t_y += dt_y
            if u > umax:
                return np.inf
            if 0 <= i < nx and 0 <= j < ny:
                if mask[j, i]:
                    return u
                if use_skip:
                    k = skip[j, i]
                    if k >= 4:
                        base = u + (k - 1) - 1e-9
                        if base > umax:
                            return np.inf
                        x0 = gx + dx * base
                        y0 = gy + dy * base
                        jumped = True
                        break
            elif ((i < 0 and step_i <= 0) or (i >= nx and step_i >= 0)
                  or (j < 0 and step_j <= 0) or (j >= ny and step_j >= 0)):
                return np.inf
        if not jumped:
            return np.inf


@njit(cache=True, nogil=True)
def _dda_kernel(mask, skip, gx, gy, cos_a, sin_a, umax):  # pragma: no cover - compiled
    n = cos_a.shape[0]
    out = np.empty(n)
    for b in range(n):
        out[b] = _dda_beam(mask, skip, gx, gy, cos_a[b], sin_a[b], umax)
    return out


@njit(cache=True, nogil=True, inline="always")
def _beam_range(lo, hi, a0, inc, n, uniform):  # pragma: no cover - compiled
    """Beam indices k (inclusive range, one beam of slack each side) whose angle a0 + k inc lies
    in [lo, hi]; every beam when the fan is not uniform."""
    if not uniform:
        return 0, n - 1
    if inc > 0:
        k0 = math.ceil((lo - a0) / inc) - 1
        k1 = math.floor((hi - a0) / inc) + 1
    else:
        k0 = math.ceil((hi - a0) / inc) - 1
        k1 = math.floor((lo - a0) / inc) + 1
    return max(int(k0), 0), min(int(k1), n - 1)


@njit(cache=True, nogil=True)
def _cast_scene(mask, skip, grid_inside, gx, gy, res, sx, sy, cos_a, sin_a, a0, inc, uniform, boxes, circles,
                rmax):  # pragma: no cover - compiled
    """Noise-free ranges (m; inf = nothing within ``rmax``) of every beam against the grid, the
    disks ``circles`` (M, 3) and the oriented boxes ``boxes`` (K, 5) [cx, cy, hw, hh, yaw].

    Shapes first, each only on the beams inside the angle it subtends (broad phase: exact, with
    a beam of slack) and only when it is within range; then the grid walk of each beam stops at
    the nearest shape hit. A sensor inside any obstacle sees 0 on every beam."""
    n = cos_a.shape[0]
    out = np.full(n, np.inf)
    if grid_inside:
        out[:] = 0.0
        return out
    two_pi = 2.0 * math.pi
    mid = a0 + 0.5 * (n - 1) * inc  # bearings are taken within pi of the fan's centre
    for m in range(circles.shape[0]):
        cx, cy, r = circles[m, 0], circles[m, 1], circles[m, 2]
        fx = sx - cx
        fy = sy - cy
        cc = fx * fx + fy * fy - r * r
        if cc <= 0.0:
            out[:] = 0.0
            return out
        dist = math.sqrt(fx * fx + fy * fy)
        if dist - r > rmax:
            continue
        half = math.asin(min(1.0, r / dist)) + 1e-9
        bearing = math.atan2(-fy, -fx) - mid
        bearing = mid + bearing - two_pi * math.floor((bearing + math.pi) / two_pi)
        for shift in (-two_pi, 0.0, two_pi):
            k0, k1 = _beam_range(bearing + shift - half, bearing + shift + half, a0, inc, n, uniform)
            for k in range(k0, k1 + 1):
                b = fx * cos_a[k] + fy * sin_a[k]
                disc = b * b - cc
                if disc >= 0.0:
                    t = -b - math.sqrt(disc)
                    if 0.0 <= t < out[k]:
                        out[k] = t
            if not uniform:
                break
    for m in range(boxes.shape[0]):
        cx, cy, hw, hh, yaw = boxes[m, 0], boxes[m, 1], boxes[m, 2], boxes[m, 3], boxes[m, 4]
        cyw, syw = math.cos(yaw), math.sin(yaw)
        px, py = sx - cx, sy - cy
        ox = cyw * px + syw * py  # sensor in the box frame
        oy = -syw * px + cyw * py
        if abs(ox) <= hw and abs(oy) <= hh:
            out[:] = 0.0
            return out
        near = math.hypot(max(abs(ox) - hw, 0.0), max(abs(oy) - hh, 0.0))
        if near > rmax:
            continue
        bearing = math.atan2(-py, -px) - mid
        bearing = mid + bearing - two_pi * math.floor((bearing + math.pi) / two_pi)
        lo = 0.0
        hi = 0.0
        for q in range(4):
            ux = hw if q == 0 or q == 3 else -hw
            uy = hh if q < 2 else -hh
            qx = cx + cyw * ux - syw * uy - sx
            qy = cy + syw * ux + cyw * uy - sy
            off = math.atan2(qy, qx) - bearing
            off = off - two_pi * math.floor((off + math.pi) / two_pi)
            lo = min(lo, off)
            hi = max(hi, off)
        for shift in (-two_pi, 0.0, two_pi):
            k0, k1 = _beam_range(bearing + shift + lo - 1e-9, bearing + shift + hi + 1e-9, a0, inc, n, uniform)
            for k in range(k0, k1 + 1):
                dxl = cyw * cos_a[k] + syw * sin_a[k]
                dyl = -syw * cos_a[k] + cyw * sin_a[k]
                if dxl != 0.0:
                    t1 = (-hw - ox) / dxl
                    t2 = (hw - ox) / dxl
                    txmin, txmax = min(t1, t2), max(t1, t2)
                elif abs(ox) <= hw:
                    txmin, txmax = -np.inf, np.inf
                else:
                    continue
                if dyl != 0.0:
                    t1 = (-hh - oy) / dyl
                    t2 = (hh - oy) / dyl
                    tymin, tymax = min(t1, t2), max(t1, t2)
                elif abs(oy) <= hh:
                    tymin, tymax = -np.inf, np.inf
                else:
                    continue
                tmin = max(txmin, tymin, 0.0)
                tmax = min(txmax, tymax)
                if tmax >= tmin and tmin < out[k]:
                    out[k] = tmin
            if not uniform:
                break
    inv = 1.0 / res
    for k in range(n):
        lim = min(out[k], rmax)
        u = _dda_beam(mask, skip, gx, gy, cos_a[k], sin_a[k], lim * inv)
        if u * res < out[k]:
            out[k] = u * res
        if out[k] > rmax:
            out[k] = np.inf
    return out


def cast_grid(world: World, x: float, y: float, angles: np.ndarray, max_range: float) -> np.ndarray:
    """Distance (m) along each map-frame ``angles`` ray from (x, y) to the first obstacle cell.

    inf where no obstacle cell lies within ``max_range``; 0 when (x, y) is inside one. Cells
    outside the map are free (rays leave the map without a return). An exact grid walk
    (Amanatides-Woo DDA) compiled with numba over all beams in one call.
    """
    g = world.grid
    res = g.resolution
    gx, gy = (x - g.origin_x) / res, (y - g.origin_y) / res
    mask = world.mask
    i0, j0 = math.floor(gx), math.floor(gy)
    angles = np.asarray(angles, dtype=np.float64)
    if 0 <= i0 < g.width and 0 <= j0 < g.height and mask[j0, i0]:
        return np.zeros(angles.shape)
    return _dda_kernel(mask, world.skip_distance(), gx, gy, np.cos(angles), np.sin(angles), max_range / res) * res


def cast_circles(circles: np.ndarray, x: float, y: float, angles: np.ndarray) -> np.ndarray:
    """Distance (m) from (x, y) along each ray to the nearest of the disks ``circles`` (M, 3).

    inf for no hit, 0 when (x, y) is inside a disk.
    """
    n = angles.shape[0]
    if circles.shape[0] == 0:
        return np.full(n, np.inf)
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    fx, fy = x - circles[None, :, 0], y - circles[None, :, 1]
    b = fx * dx + fy * dy
    cc = fx * fx + fy * fy - circles[None, :, 2] ** 2
    disc = b * b - cc
    sq = np.sqrt(np.maximum(disc, 0.0))
    t_near = -b - sq
    t = np.where(cc <= 0.0, 0.0, np.where((disc >= 0.0) & (t_near >= 0.0), t_near, np.inf))
    return t.min(axis=1)


def cast_boxes(boxes: np.ndarray, x: float, y: float, angles: np.ndarray) -> np.ndarray:
    """Distance (m) from (x, y) along each ray to the nearest oriented box ``boxes`` (K, 5).

    Rows are [cx, cy, half_w, half_h, yaw]. Slab test in each box's own frame; inf for no hit,
    0 when (x, y) is inside a box.
    """
    n = angles.shape[0]
    if boxes.shape[0] == 0:
        return np.full(n, np.inf)
    cy_, sy_ = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])
    px, py = x - boxes[:, 0], y - boxes[:, 1]
    ox = cy_ * px + sy_ * py  # origin in each box frame (K,)
    oy = -sy_ * px + cy_ * py
    rel = angles[:, None] - boxes[None, :, 4]
    dx, dy = np.cos(rel), np.sin(rel)
    hw, hh = boxes[None, :, 2], boxes[None, :, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx1, tx2 = (-hw - ox) / dx, (hw - ox) / dx
        ty1, ty2 = (-hh - oy) / dy, (hh - oy) / dy
    tmin = np.fmax(np.fmin(tx1, tx2), np.fmin(ty1, ty2))
    tmax = np.fmin(np.fmax(tx1, tx2), np.fmax(ty1, ty2))
    inside = (np.abs(ox) <= boxes[:, 2]) & (np.abs(oy) <= boxes[:, 3])
    hit = (tmax >= np.maximum(tmin, 0.0)) & np.isfinite(tmax)
    t = np.where(inside[None, :], 0.0, np.where(hit, np.maximum(tmin, 0.0), np.inf))
    return t.min(axis=1)


def cast_world(world: World, x: float, y: float, angles: np.ndarray, t: float, max_range: float) -> np.ndarray:
    """Noise-free distance (m) along map-frame ``angles`` from (x, y) at simulated time ``t``.

    inf where nothing is hit within ``max_range``. One compiled call (``_cast_scene``): the
    static and dynamic disks and the boxes, each tested exactly on the beams inside the angle
    it subtends when the fan is evenly spaced (as every scan is), then the exact grid walk up to
    the nearest shape. The same distances as :func:`cast_grid`, :func:`cast_circles` and
    :func:`cast_boxes` combined (to rounding), without their beams x shapes arrays.
    """
    angles = np.ascontiguousarray(angles, dtype=np.float64)
    n = angles.shape[0]
    if n == 0:
        return np.zeros(0)
    g = world.grid
    res = g.resolution
    gx, gy = (x - g.origin_x) / res, (y - g.origin_y) / res
    i0, j0 = math.floor(gx), math.floor(gy)
    inside = bool(0 <= i0 < g.width and 0 <= j0 < g.height and world.mask[j0, i0])
    inc = float(angles[1] - angles[0]) if n > 1 else 1.0
    uniform = bool(n > 1 and inc != 0.0 and np.all(np.abs(np.diff(angles) - inc) <= 1e-9))
    return _cast_scene(world.mask, world.skip_distance(), inside, gx, gy, res, float(x), float(y), np.cos(angles), np.sin(angles),
                       float(angles[0]), inc, uniform, world.box_array(), world.circles_at(t), float(max_range))


def simulate_scan(world: World, pose: Pose2D, t: float, model: LidarModel, rng: np.random.Generator) -> SimScan:
    """Ray-cast one LMS111 scan from robot ``pose`` (map frame) at simulated time ``t`` (s).

    ``rng`` supplies the range noise; the same generator state gives the same scan bit for bit.
    Exactly ``model.beams`` normal deviates are drawn per scan (when noise_std > 0), whatever the
    geometry, so the noise stream stays aligned across runs that see different worlds.
    """
    m = model.mount
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    sx, sy = pose.x + c * m.x - s * m.y, pose.y + s * m.x + c * m.y
    yaw = pose.theta + m.theta
    sensor = model.sensor_angles  # sensor ROS frame, SICK order
    sign = -1.0 if model.upside_down else 1.0
    true = cast_world(world, sx, sy, yaw + sign * sensor, t, model.range_max)
    meas = true.copy()
    if model.noise_std > 0.0:
        meas = meas + rng.normal(0.0, model.noise_std, meas.shape)
    if model.quantize_m > 0.0:
        meas = np.round(meas / model.quantize_m) * model.quantize_m
    valid = np.isfinite(true) & (meas >= model.range_min) & (meas <= model.range_max)
    sick = np.where(valid, meas, 0.0)
    robot_order = sick[::-1] if model.upside_down else sick
    valid_r = valid[::-1] if model.upside_down else valid
    scan = Scan(
        stamp=float(t),
        angle_min=model.robot_angle_min,
        angle_increment=model.angle_increment,
        ranges=np.where(valid_r, robot_order, model.range_max),
        valid=valid_r,
        range_max=model.range_max,
        range_min=model.range_min,
    )
    return SimScan(scan=scan, sick_ranges=sick, true_ranges=true)
