"""A textbook Dynamic Window Approach (Fox, Burgard, Thrun 1997) as ROS' dwa_local_planner runs it.

The navigation baseline (agv_runtime.devtools.sim.baselines.DwaFollower) and ``agv bench local``'s
reference point; not the paper's method. One :meth:`DwaPlanner.evaluate` per control period:

* **dynamic window**: the (v, omega) reachable within one control period (``period``, ROS'
  ``sim_period``) from the measured velocity under ``acc_max`` / ``alpha_max``, clipped to
  [0, v_max] x [-omega_max, omega_max], sampled ``vx_samples`` x ``vth_samples`` (omega = 0 and,
  where the window holds it, v = 0 are always samples: straight ahead and turning on the spot);
* **forward simulation**: each pair's constant-(v, omega) arc over ``sim_time`` in ``sim_dt`` steps
  (exact arcs, robot frame);
* **local costmap**: the obstacle points given (the scan's returns in the robot frame, within
  ``costmap_half_width`` of the robot, a rolling window) with costmap_2d's inflation law of the
  distance d to the nearest one: lethal for d <= radius + ``footprint_padding`` (the inscribed
  radius; such an arc is inadmissible), else ``252 exp(-cost_scaling_factor (d - inscribed))``
  up to ``inflation_radius``, 0 beyond. The distance is exact (a KD-tree over the points), i.e.
  the costmap evaluated at the trajectory points with no cell quantisation;
* **scoring** (base_local_planner's critics, ``meter_scoring``): ``path_distance_bias`` x (the
  arc end's distance to the global path + the forward point's, ``forward_point_distance`` ahead
  on the final heading: "alignment", off within that distance of the goal) + ``goal_distance_bias``
  x (the end's and the forward point's distance to the local goal: the last path point inside
  the local costmap) + ``occdist_scale`` x (the highest cost along the arc). Lowest cost wins;
* **minimum velocities**: a pair slower than ``min_vel_trans`` must turn at ``min_vel_theta`` or
  more (with the default ``min_vel_theta`` = ``alpha_max`` x period the window's edge qualifies
  from rest), so the robot never stands or creeps on the spot by choice;
* **oscillation suppression**: the caller passes the rotation sign still allowed for turning on
  the spot (``rotate_sign``, see :class:`OscillationGuard`); opposite in-place turns are
  inadmissible until the robot has moved ``oscillation_reset_dist`` or turned
  ``oscillation_reset_angle``.

No admissible pair: ``valid`` is False and the command is a stop (the caller runs the recoveries).

Robot frame, REP-103: metres, radians, seconds. Pure and deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from agv_runtime.config import Config
from agv_runtime.types import STOP, Pose2D, Scan, VelocityCommand

LETHAL = 254.0
INSCRIBED = 253.0


@dataclass(frozen=True)
class DwaParams:
    """dwa_local_planner's parameters under their ROS names (units: m, s, rad; costs 0..254).

    Tuned with `agv bench-nav` on seeds < 10000 (README "Baselines"): ROS defaults except
    the samples, the inflation (costmap) and the padding that keeps arcs out of the
    protective field."""

    vx_samples: int = 8
    vth_samples: int = 21  # odd: omega = 0 is a sample
    sim_time: float = 1.7  # s
    sim_dt: float = 0.1  # s between the simulated points (0.05 m at 0.5 m/s)
    path_distance_bias: float = 32.0  # per metre
    goal_distance_bias: float = 12.0  # per metre
    occdist_scale: float = 0.01  # per cost unit (0..254)
    forward_point_distance: float = 0.325  # m
    footprint_padding: float = 0.02  # m added to the robot radius: the inscribed (lethal) radius
    inflation_radius: float = 0.55  # m from an obstacle where its cost reaches 0 (costmap_2d's)
    cost_scaling_factor: float = 10.0  # 1/m
    costmap_half_width: float = 1.5  # m: the rolling local costmap is 3 x 3 m around the robot
    costmap_resolution: float = 0.025  # m per cell of the path / goal distance maps
    min_vel_trans: float = 0.05  # m/s: at or below this a pair counts as turning on the spot
    min_vel_theta: float = 0.1  # rad/s: a pair slower than min_vel_trans must turn at least this fast
    oscillation_reset_dist: float = 0.05  # m
    oscillation_reset_angle: float = 0.2  # rad


@dataclass(frozen=True, eq=False)
class DwaChoice:
    """One period's decision: ``command`` (the chosen pair, STOP when none is admissible),
    ``valid``, ``admissible`` (how many pairs passed), ``cost`` (the winner's total),
    ``clearance`` (m: the winner's smallest distance to an obstacle point minus the robot radius,
    ``inf`` without points)."""

    command: VelocityCommand
    valid: bool
    admissible: int
    cost: float
    clearance: float


class DwaPlanner:
    """``DwaPlanner(radius, v_max, omega_max, acc_max, alpha_max, period, params)``."""

    def __init__(self, radius: float, v_max: float, omega_max: float, acc_max: float, alpha_max: float,
                 period: float, params: DwaParams = DwaParams(),
                 speed_padding: tuple[tuple[float, ...], tuple[float, ...]] | None = None):
        self.radius = float(radius)
        # ROS' footprint scaling with speed, here after the protective fields: (speed bounds,
        # lateral margins) per range; an arc at speed v keeps radius + max(footprint_padding,
        # the margin of v's range) clear, so passing an obstacle fast does not enter the field.
        self.speed_padding = None if speed_padding is None else (np.asarray(speed_padding[0], dtype=np.float64),
                                                                 np.asarray(speed_padding[1], dtype=np.float64))
        self.v_max, self.omega_max = float(v_max), float(omega_max)
        self.acc_max, self.alpha_max = float(acc_max), float(alpha_max)
        self.period = float(period)
        self.params = params
        k = max(1, int(round(params.sim_time / params.sim_dt)))
        self._t = params.sim_time * np.arange(1, k + 1, dtype=np.float64) / k  # (K,)
        self.inscribed = self.radius + params.footprint_padding

    @classmethod
    def from_config(cls, cfg: Config, params: DwaParams = DwaParams()) -> DwaPlanner:
        r = cfg.robot
        return cls(r.radius, r.v_max, r.omega_max, r.acc_max, r.alpha_max, cfg.control.period, params)

    # ------------------------------------------------------------------ window and arcs
    def window(self, current: VelocityCommand) -> tuple[np.ndarray, np.ndarray]:
        """The sampled dynamic window: (v (S,), omega (S,)) pairs, S = vx_samples x vth_samples."""
        p = self.params
        dv, dw = self.acc_max * self.period, self.alpha_max * self.period
        v0, v1 = max(0.0, current.v - dv), min(self.v_max, max(current.v, 0.0) + dv)
        w0 = max(-self.omega_max, current.omega - dw)
        w1 = min(self.omega_max, current.omega + dw)
        v = np.linspace(v0, max(v0, v1), p.vx_samples)
        w = np.linspace(w0, max(w0, w1), p.vth_samples)
        if w0 < 0.0 < w1:  # straight ahead is always a candidate
            w[int(np.argmin(np.abs(w)))] = 0.0
        vv, ww = np.meshgrid(v, w, indexing="ij")
        return vv.ravel(), ww.ravel()

    def rollout(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact arcs: x, y, theta arrays (S, K) at the simulated times (robot frame)."""
        t = self._t[None, :]
        th = w[:, None] * t
        straight = np.abs(w) < 1e-9
        safe_w = np.where(straight, 1.0, w)[:, None]
        x = np.where(straight[:, None], v[:, None] * t, v[:, None] / safe_w * np.sin(th))
        y = np.where(straight[:, None], 0.0, v[:, None] / safe_w * (1.0 - np.cos(th)))
        return x, y, th

    def lethal_radius(self, v: np.ndarray) -> np.ndarray:
        """(S,) m: the distance an arc at speed ``v`` keeps from every point (the inscribed radius,
        widened with speed like the protective fields when ``speed_padding`` is given)."""
        v = np.asarray(v, dtype=np.float64)
        if self.speed_padding is None:
            return np.full(v.shape, self.inscribed)
        bounds, margins = self.speed_padding
        k = np.minimum(np.searchsorted(bounds, v, side="left"), bounds.size - 1)
        pad = np.maximum(self.params.footprint_padding, margins[k])
        return self.radius + np.where(v > 0.0, pad, self.params.footprint_padding)

    def cost_of_distance(self, d: np.ndarray) -> np.ndarray:
        """costmap_2d's inflation: cost (0..254) of a point ``d`` m from the nearest obstacle."""
        p = self.params
        c = (INSCRIBED - 1.0) * np.exp(-p.cost_scaling_factor * (d - self.inscribed))
        c = np.where(d > p.inflation_radius, 0.0, c)
        c = np.where(d <= self.inscribed, INSCRIBED, c)
        return np.where(d <= 0.0, LETHAL, c)

    # ------------------------------------------------------------------ one period
    def evaluate(self, points_xy: np.ndarray, path_xy: np.ndarray, current: VelocityCommand,
                 rotate_sign: int = 0, near_goal: bool = False, v_cap: float = math.inf) -> DwaChoice:
        """Choose (v, omega) for this period.

        ``points_xy`` (N, 2): obstacle points, robot frame (m); those outside the local costmap
        are ignored. ``path_xy`` (M >= 1, 2): the global path ahead of the robot in the robot frame,
        clipped to the local costmap by the caller; its last point is the local goal.
        ``current``: the measured velocity the window is centred on. ``rotate_sign``: +1 / -1
        forbids in-place turns of the other sign (oscillation suppression), 0 allows both.
        ``near_goal``: the final goal is within ``forward_point_distance`` (alignment off).
        ``v_cap`` (m/s): pairs faster than this are inadmissible, except v = 0 (the caller's
        protective-field limit: a speed whose field already holds points would be stopped)."""
        p = self.params
        v, w = self.window(current)
        x, y, th = self.rollout(v, w)
        n_s = v.shape[0]
        pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0]:
            # Only points the arcs can come within inflation_radius of matter (the rest cost 0):
            # inside the rolling window and within reach + inflation of the robot.
            hw = p.costmap_half_width
            reach = float(v.max()) * self._t[-1] + p.inflation_radius
            pts = np.ascontiguousarray(pts[(np.abs(pts[:, 0]) <= hw) & (np.abs(pts[:, 1]) <= hw)])
        window_pts = pts
        if pts.shape[0]:
            pts = np.ascontiguousarray(pts[pts[:, 0] ** 2 + pts[:, 1] ** 2 <= reach * reach])
        if pts.shape[0]:
            dmin = _arc_clearance(np.ascontiguousarray(x), np.ascontiguousarray(y), pts, self.inscribed)
            occ = self.cost_of_distance(dmin)
        else:
            dmin = np.full(n_s, math.inf)
            occ = np.zeros(n_s)
        ok = (occ < INSCRIBED) & ((v <= v_cap) | (v <= 0.0))
        if self.speed_padding is not None:
            ok &= dmin > self.lethal_radius(v)
        in_place = v <= p.min_vel_trans
        # base_local_planner's minimum velocities: a pair must translate at min_vel_trans or turn
        # at min_vel_theta (no creeping on the spot; standing still is never a choice).
        ok &= (v >= p.min_vel_trans - 1e-9) | (np.abs(w) >= p.min_vel_theta - 1e-9)
        if rotate_sign:
            ok &= ~(in_place & (np.sign(w) == -rotate_sign) & (np.abs(w) > 1e-9))
        n_ok = int(ok.sum())
        if n_ok == 0:
            return DwaChoice(STOP, False, 0, math.inf, float(dmin.min() - self.radius) if n_s else math.inf)
        path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        ex, ey, eth = x[:, -1], y[:, -1], th[:, -1]
        fx = ex + p.forward_point_distance * np.cos(eth)
        fy = ey + p.forward_point_distance * np.sin(eth)
        res, hw = p.costmap_resolution, p.costmap_half_width
        n = int(round(2.0 * hw / res))
        blocked = _blocked_cells(window_pts, n, res, hw, self.radius)
        path_map = _wavefront(blocked, _cells_of(path[:, 0], path[:, 1], n, res, hw, clip=True))
        goal_map = _wavefront(blocked, _cells_of(path[-1:, 0], path[-1:, 1], n, res, hw, clip=True))
        path_d, goal_d = _bilinear(path_map, ex, ey, res, hw), _bilinear(goal_map, ex, ey, res, hw)
        # A forward point in an obstacle or off the window scores as the end point plus its offset.
        align_d = _bilinear(path_map, fx, fy, res, hw)
        align_d = np.where(np.isfinite(align_d), align_d, path_d + p.forward_point_distance)
        front_goal_d = _bilinear(goal_map, fx, fy, res, hw)
        front_goal_d = np.where(np.isfinite(front_goal_d), front_goal_d, goal_d + p.forward_point_distance)
        ok &= np.isfinite(path_d) & np.isfinite(goal_d)  # the end point is cut off from the path
        n_ok = int(ok.sum())
        if n_ok == 0:
            return DwaChoice(STOP, False, 0, math.inf, float(dmin.min() - self.radius))
        cost = p.goal_distance_bias * (goal_d + front_goal_d) + p.path_distance_bias * path_d + p.occdist_scale * occ
        if not near_goal:
            cost = cost + p.path_distance_bias * align_d
        cost = np.where(ok, cost, math.inf)
        k = int(np.argmin(cost))
        return DwaChoice(VelocityCommand(float(v[k]), float(w[k])), True, n_ok, float(cost[k]),
                         float(dmin[k] - self.radius))

    def plan(self, scan: Scan, goal_xy_robot: tuple[float, float], current: VelocityCommand) -> VelocityCommand:
        """Toward ``goal_xy_robot`` (robot frame, m) along the straight line to it (``agv bench
        local``): the local costmap from ``scan``'s returns, the line clipped to the costmap."""
        gx, gy = float(goal_xy_robot[0]), float(goal_xy_robot[1])
        dist = math.hypot(gx, gy)
        reach = min(dist, self.params.costmap_half_width)
        n = max(2, int(math.ceil(reach / 0.05)) + 1)
        s = np.linspace(0.0, reach / dist if dist > 0 else 0.0, n)
        path = np.stack([gx * s, gy * s], axis=1)
        return self.evaluate(scan.points(), path, current,
                             near_goal=dist <= self.params.forward_point_distance).command


@njit(cache=True, nogil=True)
def _arc_clearance(x: np.ndarray, y: np.ndarray, pts: np.ndarray, lethal: float) -> np.ndarray:  # pragma: no cover - compiled
    """(S,) smallest distance from the start (0, 0) or any point of arc s to the points (N, 2);
    an arc stops being scanned at its first point within ``lethal`` (it is inadmissible anyway)."""
    n_s, n_k = x.shape
    n = pts.shape[0]
    d0 = np.inf
    for m in range(n):
        d = pts[m, 0] * pts[m, 0] + pts[m, 1] * pts[m, 1]
        if d < d0:
            d0 = d
    lethal2 = lethal * lethal
    out = np.empty(n_s)
    for s in range(n_s):
        best = d0
        for k in range(n_k):
            if best <= lethal2:
                break
            px, py = x[s, k], y[s, k]
            for m in range(n):
                dx = pts[m, 0] - px
                dy = pts[m, 1] - py
                d = dx * dx + dy * dy
                if d < best:
                    best = d
        out[s] = math.sqrt(best)
    return out


def _cells_of(px: np.ndarray, py: np.ndarray, n: int, res: float, hw: float, clip: bool = False) -> np.ndarray:
    """(M,) linear cell index (iy * n + ix) of each point in the n x n window, -1 outside
    (``clip``: a point just outside takes the nearest edge cell, for path points clipped to
    the window's border)."""
    ix = np.floor((np.asarray(px) + hw) / res).astype(np.int64)
    iy = np.floor((np.asarray(py) + hw) / res).astype(np.int64)
    if clip:
        ix, iy = np.clip(ix, 0, n - 1), np.clip(iy, 0, n - 1)
    inside = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    return np.where(inside, iy * n + ix, -1)


def _bilinear(dist_map: np.ndarray, px: np.ndarray, py: np.ndarray, res: float, hw: float) -> np.ndarray:
    """Distance (m) at (px, py) interpolated between the four nearest cell centres of a map in
    cells (a plateau of equal cells would hide a small turn's gain); where one of them is
    unreached, the containing cell's value; inf outside the window or unreached."""
    n = dist_map.shape[0]
    flat = dist_map.ravel()
    u = (np.asarray(px) + hw) / res - 0.5
    w = (np.asarray(py) + hw) / res - 0.5
    i0 = np.clip(np.floor(u).astype(np.int64), 0, n - 2)
    j0 = np.clip(np.floor(w).astype(np.int64), 0, n - 2)
    fu = np.clip(u - i0, 0.0, 1.0)
    fw = np.clip(w - j0, 0.0, 1.0)
    c00 = flat[j0 * n + i0]
    c10 = flat[j0 * n + i0 + 1]
    c01 = flat[(j0 + 1) * n + i0]
    c11 = flat[(j0 + 1) * n + i0 + 1]
    with np.errstate(invalid="ignore"):
        val = (c00 * (1 - fu) * (1 - fw) + c10 * fu * (1 - fw) + c01 * (1 - fu) * fw + c11 * fu * fw)
    own = _cells_of(px, py, n, res, hw)
    nearest = np.where(own >= 0, flat[np.maximum(own, 0)], math.inf)
    val = np.where(np.isfinite(val), val, nearest)
    return np.where(own >= 0, val, math.inf) * res


@njit(cache=True, nogil=True)
def _blocked_cells(pts: np.ndarray, n: int, res: float, hw: float, radius: float) -> np.ndarray:  # pragma: no cover - compiled
    """bool (n, n) [iy, ix]: cells whose centre lies within ``radius`` of a point (the robot's
    centre cannot be there), the obstacles of the distance maps."""
    out = np.zeros((n, n), dtype=np.bool_)
    r2 = radius * radius
    reach = int(math.ceil(radius / res)) + 1
    for m in range(pts.shape[0]):
        px, py = pts[m, 0], pts[m, 1]
        cx = int(math.floor((px + hw) / res))
        cy = int(math.floor((py + hw) / res))
        for iy in range(max(cy - reach, 0), min(cy + reach + 1, n)):
            yc = -hw + (iy + 0.5) * res - py
            for ix in range(max(cx - reach, 0), min(cx + reach + 1, n)):
                xc = -hw + (ix + 0.5) * res - px
                if xc * xc + yc * yc <= r2:
                    out[iy, ix] = True
    return out


@njit(cache=True, nogil=True)
def _wavefront(blocked: np.ndarray, seeds: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """base_local_planner's MapGrid wavefront, 8-connected (steps 1 and sqrt 2 cells): distance
    (cells) from the seed cells (linear indices, -1 ignored) through unblocked cells; a seed on a
    blocked cell still spreads into its free neighbours. Unreached cells: inf. ROS spreads
    4-connected; in a window that turns with the robot that metric would make the current
    heading a local minimum of the alignment critic (a forward point off the axes is sqrt 2
    farther). Computed by alternating forward / backward raster sweeps until nothing changes
    (the chamfer propagation; it converges to the shortest 8-connected distances, in a few
    sweeps unless the free space winds)."""
    n = blocked.shape[0]
    dist = np.full((n, n), np.inf)
    source = np.zeros((n, n), dtype=np.bool_)
    for k in range(seeds.shape[0]):
        c = seeds[k]
        if c >= 0:
            dist[c // n, c % n] = 0.0
            source[c // n, c % n] = True
    diag = math.sqrt(2.0)
    changed = True
    while changed:
        changed = False
        for iy in range(n):
            for ix in range(n):
                if blocked[iy, ix] and not source[iy, ix]:
                    continue
                d = dist[iy, ix]
                if ix > 0 and dist[iy, ix - 1] + 1.0 < d:
                    d = dist[iy, ix - 1] + 1.0
                if iy > 0:
                    if dist[iy - 1, ix] + 1.0 < d:
                        d = dist[iy - 1, ix] + 1.0
                    if ix > 0 and dist[iy - 1, ix - 1] + diag < d:
                        d = dist[iy - 1, ix - 1] + diag
                    if ix < n - 1 and dist[iy - 1, ix + 1] + diag < d:
                        d = dist[iy - 1, ix + 1] + diag
                if d < dist[iy, ix] - 1e-9:
                    dist[iy, ix] = d
                    changed = True
        for iy in range(n - 1, -1, -1):
            for ix in range(n - 1, -1, -1):
                if blocked[iy, ix] and not source[iy, ix]:
                    continue
                d = dist[iy, ix]
                if ix < n - 1 and dist[iy, ix + 1] + 1.0 < d:
                    d = dist[iy, ix + 1] + 1.0
                if iy < n - 1:
                    if dist[iy + 1, ix] + 1.0 < d:
                        d = dist[iy + 1, ix] + 1.0
                    if ix < n - 1 and dist[iy + 1, ix + 1] + diag < d:
                        d = dist[iy + 1, ix + 1] + diag
                    if ix > 0 and dist[iy + 1, ix - 1] + diag < d:
                        d = dist[iy + 1, ix - 1] + diag
                if d < dist[iy, ix] - 1e-9:
                    dist[iy, ix] = d
                    changed = True
    return dist


class OscillationGuard:
    """base_local_planner's oscillation flags for a differential drive, on the spot only: once an
    in-place turn of one sign is chosen, the other sign is barred until the robot has moved
    ``reset_dist`` (m) or turned ``reset_angle`` (rad) from where the flag was set."""

    def __init__(self, min_vel_trans: float, reset_dist: float, reset_angle: float):
        self.min_vel_trans = float(min_vel_trans)
        self.reset_dist, self.reset_angle = float(reset_dist), float(reset_angle)
        self.sign = 0
        self._at: Pose2D | None = None

    def allowed(self, pose: Pose2D) -> int:
        """The in-place rotation sign still allowed at ``pose`` (0: both)."""
        if self.sign and self._at is not None:
            a = self._at
            turned = abs(math.atan2(math.sin(pose.theta - a.theta), math.cos(pose.theta - a.theta)))
            if math.hypot(pose.x - a.x, pose.y - a.y) >= self.reset_dist or turned >= self.reset_angle:
                self.sign, self._at = 0, None
        return self.sign

    def chosen(self, cmd: VelocityCommand, pose: Pose2D) -> None:
        if cmd.v <= self.min_vel_trans and abs(cmd.omega) > 1e-9:
            s = 1 if cmd.omega > 0 else -1
            if s != self.sign:
                self.sign, self._at = s, pose

    def reset(self) -> None:
        self.sign, self._at = 0, None
