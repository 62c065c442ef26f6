"""A textbook Dynamic Window Approach (Fox, Burgard, Thrun 1997), as a reference point.

Used by ``agv bench local`` (timing against the adaptive-window planner) and as a navigation
baseline. Not the paper's method. Per period: the dynamic window of (v, omega) reachable within
one control period under the acceleration limits, sampled on a grid (default 9 x 11 = 99
pairs); each pair's constant-(v, omega) arc is rolled out for ``horizon`` seconds and checked
against the scan points; admissible pairs (no contact with the disk, and
``v <= sqrt(2 acc_max clearance)``) are scored by heading to the goal, clearance and speed
(each normalised over the admissible set), the best one wins. No admissible pair: stop.

Robot frame, REP-103: metres, radians, seconds. Pure and deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from agv_runtime.config import Config
from agv_runtime.types import STOP, Scan, VelocityCommand


@dataclass(frozen=True)
class DwaParams:
    v_samples: int = 9
    omega_samples: int = 11  # odd: omega = 0 is a sample
    horizon: float = 2.0  # s, roll-out length
    dt: float = 0.1  # s, roll-out step
    heading_weight: float = 1.0
    clearance_weight: float = 0.5
    velocity_weight: float = 0.3
    clearance_cap: float = 1.5  # m; clearance scores saturate here


class DwaPlanner:
    """``DwaPlanner(radius, v_max, omega_max, acc_max, alpha_max, period, params)``."""

    def __init__(self, radius: float, v_max: float, omega_max: float, acc_max: float, alpha_max: float,
                 period: float, params: DwaParams = DwaParams()):
        self.radius = float(radius)
        self.v_max, self.omega_max = float(v_max), float(omega_max)
        self.acc_max, self.alpha_max = float(acc_max), float(alpha_max)
        self.period = float(period)
        self.params = params
        k = int(round(params.horizon / params.dt))
        self._t = params.dt * np.arange(1, k + 1, dtype=np.float64)  # (K,)

    @classmethod
    def from_config(cls, cfg: Config, params: DwaParams = DwaParams()) -> DwaPlanner:
        r = cfg.robot
        return cls(r.radius, r.v_max, r.omega_max, r.acc_max, r.alpha_max, cfg.control.period, params)

    def window(self, current: VelocityCommand) -> tuple[np.ndarray, np.ndarray]:
        """The sampled dynamic window: (v (S,), omega (S,)) pairs."""
        p = self.params
        dv, dw = self.acc_max * self.period, self.alpha_max * self.period
        v = np.linspace(max(0.0, current.v - dv), min(self.v_max, current.v + dv), p.v_samples)
        w = np.linspace(max(-self.omega_max, current.omega - dw), min(self.omega_max, current.omega + dw),
                        p.omega_samples)
        vv, ww = np.meshgrid(v, w, indexing="ij")
        return vv.ravel(), ww.ravel()

    def rollout(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact arcs: x, y, theta arrays (S, K) at the roll-out times."""
        th = w[:, None] * self._t[None, :]
        straight = np.abs(w) < 1e-9
        safe_w = np.where(straight, 1.0, w)[:, None]
        x = np.where(straight[:, None], v[:, None] * self._t[None, :], v[:, None] / safe_w * np.sin(th))
        y = np.where(straight[:, None], 0.0, v[:, None] / safe_w * (1.0 - np.cos(th)))
        return x, y, th

    def plan(self, scan: Scan, goal_xy_robot: tuple[float, float], current: VelocityCommand) -> VelocityCommand:
        """Best admissible (v, omega) toward ``goal_xy_robot`` (robot frame, m)."""
        p = self.params
        v, w = self.window(current)
        x, y, th = self.rollout(v, w)
        pts = scan.points()
        if pts.shape[0]:
            tree = cKDTree(pts)
            d, _ = tree.query(np.stack([x.ravel(), y.ravel()], axis=1), k=1,
                              distance_upper_bound=p.clearance_cap + self.radius)
            clear = np.minimum(np.asarray(d).reshape(x.shape).min(axis=1) - self.radius, p.clearance_cap)
        else:
            clear = np.full(v.shape, p.clearance_cap)
        ok = (clear > 0.0) & (v <= np.sqrt(2.0 * self.acc_max * np.maximum(clear, 0.0)))
        if not ok.any():
            return STOP
        gx, gy = goal_xy_robot
        bearing = np.arctan2(gy - y[:, -1], gx - x[:, -1]) - th[:, -1]
        heading = math.pi - np.abs(np.arctan2(np.sin(bearing), np.cos(bearing)))
        score = (p.heading_weight * _norm(heading, ok) + p.clearance_weight * _norm(clear, ok)
                 + p.velocity_weight * _norm(v, ok))
        score = np.where(ok, score, -np.inf)
        k = int(np.argmax(score))
        return VelocityCommand(float(v[k]), float(w[k]))


def _norm(a: np.ndarray, ok: np.ndarray) -> np.ndarray:
    s = float(a[ok].sum())
    return a / s if s > 0 else np.zeros_like(a)
