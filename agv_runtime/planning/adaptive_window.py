"""The adaptive-window local planner of the paper (§3): window, direction, velocity, next window.

:class:`AdaptiveWindowPlanner` holds only parameters; the window radius is passed in and the
next one handed back, so the caller (:class:`~agv_runtime.planning.hybrid.HybridPlanner`) owns
all state and replay stays exact. Frames: robot frame, REP-103, Phi_rob = 0; metres, radians,
seconds. The pieces are in :mod:`.window` (eq. 8, 18-23), :mod:`.direction` (eq. 9-15) and
:mod:`.velocity` (eq. 16-17).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from agv_runtime.config.sections.planner_local import LocalPlannerConfig
from agv_runtime.config.sections.robot import RobotConfig
from agv_runtime.config.sections.safety import SafetyConfig
from agv_runtime.planning.clearance import (
    ClearanceMargins,
    clearance_margins,
    clearance_speed,
    near_field_blocked,
)
from agv_runtime.planning.direction import DirectionChoice, beam_index, choose_direction, in_field_of_view
from agv_runtime.planning.velocity import goal_braking_speed, paper_velocity
from agv_runtime.planning.window import (
    WindowView,
    build_window,
    effective_ranges,
    next_window,
    psi_measure,
    travelable_runs,
    window_bounds,
    window_change,
)
from agv_runtime.types import Scan, VelocityCommand


@dataclass(frozen=True)
class LocalDecision:
    """One period of the local planner.

    ``command`` is eq. 16-17 with the paper's limits (and goal braking), before the
    acceleration limit. ``psi`` = |Psi|_t (eq. 18), ``dr`` = Delta r_win (eq. 21-23),
    ``r_win_next`` = r_win(t+1) (eq. 19-20), ``dw_rob`` = window distance on the heading (m),
    ``free_ahead`` = the disk's free straight-ahead distance (m, inf if not computed or clear).
    """

    choice: DirectionChoice
    command: VelocityCommand
    psi: float
    dr: float
    r_win_next: float
    dw_rob: float
    at_min_window: bool
    free_ahead: float = math.inf


def check_scan(scan: Scan) -> None:
    """The planner needs counter-clockwise ordered beams and at least one of them."""
    if scan.count < 1:
        raise ValueError("Scan has no beams")
    if not scan.angle_increment > 0.0:
        raise ValueError(f"Scan.angle_increment must be > 0 (CCW beam order), got {scan.angle_increment!r}")


class AdaptiveWindowPlanner:
    """Parameters of §3 taken from ``planner.local``, ``robot`` and ``control.period``.

    ``safety``: the supervisor's config, whose stop zone the clearance checks keep out of
    (beyond the paper, see :func:`~agv_runtime.planning.clearance.clearance_margins`); None =
    the default ``safety.*`` values.
    """

    def __init__(self, local: LocalPlannerConfig, robot: RobotConfig, period: float,
                 safety: SafetyConfig | None = None):
        self.cfg = local
        self.robot = robot
        self.period = float(period)
        zone = safety if safety is not None else SafetyConfig()
        self.margins: ClearanceMargins = clearance_margins(robot.radius, local.safety_margin, zone.lateral_margin,
                                                           zone.stop_distance, local.respect_stop_zone)

    def window_bounds(self, scan: Scan) -> tuple[float, float]:
        """Eq. 20: the r_win interval for this scanner (strictly inside (r_rob, d_max))."""
        return window_bounds(self.cfg.r_win_min, self.cfg.r_win_max, self.robot.radius, scan.range_max)

    def window(self, scan: Scan, r_win: float) -> WindowView:
        """§3.2: clipped and widened window distances and the travelable runs (eq. 8).

        Beyond the paper (config ``near_field``): beams the disk cannot drive along because of a
        near return are taken out of Psi_path (see :mod:`.clearance`); ``dw`` is unchanged.
        """
        ranges = effective_ranges(scan.ranges, scan.valid, scan.range_min, scan.range_max, self.cfg.invalid_beams)
        view = build_window(ranges, r_win, self.robot.radius, scan.angle_increment)
        if not self.cfg.near_field:
            return view
        ok = scan.valid & (scan.ranges >= scan.range_min)
        blocked = near_field_blocked(scan.ranges, ok, scan.angle_increment, self.clearance_radius,
                                     self.cfg.near_field_range)
        if not blocked.any():
            return view
        free = view.free & ~blocked
        starts, ends = travelable_runs(free)
        return WindowView(dw=view.dw, free=free, starts=starts, ends=ends, r_win=view.r_win, blocked=blocked)

    @property
    def clearance_radius(self) -> float:
        """Disk radius of the clearance checks (m), see :attr:`margins`."""
        return self.margins.radius

    def decide(self, view: WindowView, scan: Scan, dist: float, theta_gr: float,
               final_goal: bool, turning: bool = False) -> LocalDecision:
        """§3.3-3.5 for subgoal distance ``dist`` = |RG_t| (m) and bearing ``theta_gr`` (rad).

        ``final_goal``: G_t is the goal G (goal braking applies, see config ``goal_braking``).
        Beyond the paper, after eq. 16-17: the clearance limit (config ``clearance_limit``) and
        goal braking may lower v; the acceleration limit is the caller's (it needs the last
        command).
        """
        cfg = self.cfg
        angles = scan.angles
        choice = choose_direction(view, angles, scan.angle_min, scan.angle_increment, dist, theta_gr,
                                  cfg.k_gt, cfg.k_saf, cfg.k_smo, self.robot.radius, turning)
        n = scan.count
        if in_field_of_view(0.0, scan.angle_min, scan.angle_increment, n):
            dw_rob = float(view.dw[beam_index(0.0, scan.angle_min, scan.angle_increment, n)])
        else:
            dw_rob = 0.0
        cmd = paper_velocity(choice.phi_star, dw_rob, dist, choice.subgoal_in_region, cfg.k_v, cfg.k_omega,
                             self.period, self.robot.v_max, self.robot.omega_max, choice.turn_in_place)
        free = math.inf
        if cfg.clearance_limit and cmd.v > 0.0:
            free = self.free_ahead(scan)
            cap = clearance_speed(free, cfg.k_v, self.robot.acc_max, self.margins.standoff)
            if cmd.v > cap:
                cmd = VelocityCommand(cap, cmd.omega)
        if final_goal and cfg.goal_braking:
            brake = goal_braking_speed(dist, cfg.goal_tolerance, self.robot.acc_max)
            if cmd.v > brake:
                cmd = VelocityCommand(brake, cmd.omega)
        k_psi = scan.angle_increment if cfg.k_psi is None else cfg.k_psi
        psi = psi_measure(angles, view.free, k_psi)
        dr = window_change(psi, cfg.psi_1, cfg.psi_2, cfg.dr_min, cfg.dr_max)
        lo, hi = self.window_bounds(scan)
        r_next = next_window(view.r_win, dr, lo, hi)
        at_min = view.r_win <= min(lo, hi) + 1e-12
        return LocalDecision(choice, cmd, psi, dr, r_next, dw_rob, at_min, free)

    def free_ahead(self, scan: Scan) -> float:
        """Free straight-ahead distance (m) of the clearance disk (:attr:`margins`) among the
        scan's valid returns (beyond the paper, see :func:`clearance_speed`)."""
        return _free_ahead(scan.ranges, scan.valid, scan.angles, float(scan.range_min), float(self.clearance_radius))


@njit(nogil=True, cache=True)
def _free_ahead(ranges: np.ndarray, valid: np.ndarray, angles: np.ndarray, range_min: float,
                radius: float) -> float:  # pragma: no cover - compiled
    """:func:`~agv_runtime.planning.clearance.corridor_free_distance` of the scan's valid returns
    (robot frame), in one pass with the same arithmetic per return."""
    best = math.inf
    found = False
    for k in range(ranges.shape[0]):
        r = ranges[k]
        if not (valid[k] and r >= range_min):
            continue
        x = r * math.cos(angles[k])
        y = r * math.sin(angles[k])
        if x > 0.0 and abs(y) < radius:
            f = x - math.sqrt(radius * radius - y * y)
            if not found or f < best:
                best = f
                found = True
    if not found:
        return math.inf
    return max(best, 0.0)


def subgoal_polar(x: float, y: float, theta: float, gx: float, gy: float) -> tuple[float, float]:
    """Eq. 9-11: (|RG_t|, theta_GR) with theta_GR = wrap(atan2(dy, dx) - theta_R) in (-pi, pi]."""
    dx, dy = gx - x, gy - y
    a = (math.atan2(dy, dx) - theta + math.pi) % (2.0 * math.pi) - math.pi
    if a <= -math.pi:
        a = math.pi
    return math.hypot(dx, dy), a

