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
    goal_distance_bias: float = 24.0  # per metre
    occdist_scale: float = 0.01  # per cost unit (0..254)
    forward_point_distance: float = 0.325  # m
    footprint_padding: float = 0.02  # m added to the robot radius: the inscribed (lethal) radius
    inflation_radius: float = 0.55  # m from an obstacle where its cost reaches 0 (costmap_2d's)
    cost_scaling_factor: float = 10.0  # 1/m
    costmap_half_width: float = 2.5  # m: the rolling local costmap is 5 x 5 m around the robot
    min_vel_trans: float = 0.05  # m/s: at or below this a pair counts as turning on the spot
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
                 period: float, params: DwaParams = DwaParams()):
        self.radius = float(radius)
        self.v_max, self.omega_max = float(v_max), float(omega_max)
        self.acc_max, self.alpha_max = float(acc_max), float(alpha_max)
        self.period = float(period)
        self.params = params
        k = max(1, int(round(params.sim_time / params.sim_dt)))
        self._t = params.sim_time * np.arange(1, k + 1, dtype=np.float64) / k  # (K,)
        self.inscribed = self.radius + params.footprint_padding

    @classmethod
    def from_config(cls, cfg, params: DwaParams = DwaParams()) -> "DwaPlanner":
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

    def cost_of_distance(self, d: np.ndarray) -> np.ndarray:
        """costmap_2d's inflation: cost (0..254) of a point ``d`` m from the nearest obstacle."""
        p = self.params
        c = (INSCRIBED - 1.0) * np.exp(-p.cost_scaling_factor * (d - self.inscribed))
        c = np.where(d > p.inflation_radius, 0.0, c)
        c = np.where(d <= self.inscribed, INSCRIBED, c)
        return np.where(d <= 0.0, LETHAL, c)

    # ------------------------------------------------------------------ one period
    def evaluate(self, points_xy: np.ndarray, path_xy: np.ndarray, current: VelocityCommand,
                 rotate_sign: int = 0, near_goal: bool = False) -> DwaChoice:
        """Choose (v, omega) for this period.

        ``points_xy`` (N, 2): obstacle points, robot frame (m); those outside the local costmap
        are ignored. ``path_xy`` (M >= 1, 2): the global path ahead of the robot in the robot frame,
        clipped to the local costmap by the caller; its last point is the local goal.
        ``current``: the measured velocity the window is centred on. ``rotate_sign``: +1 / -1
        forbids in-place turns of the other sign (oscillation suppression), 0 allows both.
        ``near_goal``: the final goal is within ``forward_point_distance`` (alignment off)."""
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
            near = (np.abs(pts[:, 0]) <= hw) & (np.abs(pts[:, 1]) <= hw)
            near &= pts[:, 0] ** 2 + pts[:, 1] ** 2 <= reach * reach
            pts = np.ascontiguousarray(pts[near])
        if pts.shape[0]:
            dmin = _arc_clearance(np.ascontiguousarray(x), np.ascontiguousarray(y), pts, self.inscribed)
            occ = self.cost_of_distance(dmin)
        else:
            dmin = np.full(n_s, math.inf)
            occ = np.zeros(n_s)
        ok = occ < INSCRIBED
        in_place = v <= p.min_vel_trans
        if rotate_sign:
            ok &= ~(in_place & (np.sign(w) == -rotate_sign) & (np.abs(w) > 1e-9))
        n_ok = int(ok.sum())
        if n_ok == 0:
            return DwaChoice(STOP, False, 0, math.inf, float(dmin.min() - self.radius) if n_s else math.inf)
        path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        goal = path[-1]
        ex, ey, eth = x[:, -1], y[:, -1], th[:, -1]
        fx = ex + p.forward_point_distance * np.cos(eth)
        fy = ey + p.forward_point_distance * np.sin(eth)
        path_d = _nearest(ex, ey, path)
        goal_d = np.hypot(ex - goal[0], ey - goal[1])
        front_goal_d = np.hypot(fx - goal[0], fy - goal[1])
        cost = p.goal_distance_bias * (goal_d + front_goal_d) + p.path_distance_bias * path_d + p.occdist_scale * occ
        if not near_goal:
            cost = cost + p.path_distance_bias * _nearest(fx, fy, path)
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
def _arc_clearance(x, y, pts, lethal):  # pragma: no cover - compiled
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


def _nearest(px: np.ndarray, py: np.ndarray, path: np.ndarray) -> np.ndarray:
    """(S,) distance from each (px, py) to the nearest path point (the path is dense: A* cells)."""
    d2 = (px[:, None] - path[None, :, 0]) ** 2 + (py[:, None] - path[None, :, 1]) ** 2
    return np.sqrt(d2.min(axis=1))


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
