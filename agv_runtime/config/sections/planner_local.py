"""`planner.local.*`: the adaptive-window local planner and key-point switching (paper §3-4).

Defaults reproduce the paper's simulation (§6: k_v = k_omega = 1.0, (k_Gt, k_smo, k_saf) =
(0.6, 0.3, 0.1)). The paper gives no numbers for the window law (r_win range, dr, |Psi|_1,2);
the defaults here are chosen so that the window sits between the paper's "too small" 1.8 m and
"too large" 7 m in open space and shrinks in 2 m aisles. Units: metres, seconds, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Optional

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class ReplanConfig:
    """`planner.local.replan.*`: replanning beyond the paper (stall or blocked aisle)."""

    enabled: bool = spec(True, doc="ask for a replan when progress stalls or the aisle is blocked")
    stall_time: float = spec(8.0, gt=0.0, doc="no progress toward the subgoal for this long (s) -> replan")
    stall_distance: float = spec(
        0.25, gt=0.0, doc="progress means |RG_t| dropped by this much (m) below its best, or a switch"
    )
    blocked_time: float = spec(
        2.0, gt=0.0, doc="no travelable region with the window at its minimum for this long (s) -> replan"
    )
    obstacle_memory: float = spec(
        20.0, gt=0.0, doc="scan obstacles are stamped into the replan map for this long (s), then expire"
    )
    sample_period: float = spec(0.5, gt=0.0, doc="one scan is remembered every this many seconds (s)")
    obstacle_range: float = spec(6.0, gt=0.0, doc="only scan points nearer than this are remembered (m)")
    keep_clear: float = spec(
        0.15, ge=0.0, doc="points within robot.radius + this of the robot are left out of a request (m)"
    )
    min_interval: float = spec(
        5.0, gt=0.0, doc="at most one replan request per this many seconds (s); a pending one expires then"
    )


@dataclass(frozen=True)
class LocalPlannerConfig:
    r_win_init: float = spec(3.0, gt=0.0, doc="window radius r_win at the start of a plan (m)")
    r_win_min: float = spec(1.0, gt=0.0, doc="smallest window radius (m); must exceed robot.radius (eq. 20)")
    r_win_max: float = spec(7.0, gt=0.0, doc="largest window radius (m); kept below the scan's d_max (eq. 20)")
    dr_min: float = spec(-0.1, lt=0.0, doc="window change per period when |Psi|_t < psi_1 (m, < 0, eq. 21)")
    dr_max: float = spec(0.05, gt=0.0, doc="window change per period when |Psi|_t > psi_2 (m, > 0, eq. 23)")
    psi_1: float = spec(0.5, gt=0.0, doc="|Psi|_1 of eq. 21-23 (below: shrink at dr_min)")
    psi_2: float = spec(1.2, gt=0.0, doc="|Psi|_2 of eq. 21-23 (above: grow at dr_max); > psi_1")
    k_psi: Optional[float] = spec(
        None,
        gt=0.0,
        doc="k_Psi of eq. 18; null = the scan's angle increment (rad), so |Psi|_t is the "
        "cos-weighted open angle (at most 2) whatever the resolution",
    )
    k_gt: float = spec(0.6, ge=0.0, le=1.0, doc="weight of Phi*_Gt (toward the subgoal), eq. 15")
    k_saf: float = spec(0.1, ge=0.0, le=1.0, doc="weight of Phi*_saf (middle of the region), eq. 15")
    k_smo: float = spec(0.3, ge=0.0, le=1.0, doc="weight of Phi*_smo (nearest the heading), eq. 15")
    k_v: float = spec(1.0, gt=0.0, doc="k_v of eq. 16 (1/s)")
    k_omega: float = spec(1.0, gt=0.0, doc="k_omega of eq. 17 (1/s)")
    rg_min: float = spec(0.5, gt=0.0, doc="|RG_t|_min: switch to the next key point nearer than this (m)")
    goal_tolerance: float = spec(0.2, gt=0.0, doc="goal reached when |RG| < this (m); then v = omega = 0")
    invalid_beams: Literal["free", "obstacle"] = spec(
        "free",
        doc="[decision] invalid or below-range beams count as d_max (free); 'obstacle' = at range_min",
    )
    goal_braking: bool = spec(
        True,
        doc="beyond the paper: on the final goal v <= sqrt(robot.acc_max (|RG| - goal_tolerance)) "
        "(braking at acc_max / 2) so the acceleration limit can stop the robot inside the tolerance",
    )
    clearance_limit: bool = spec(
        True,
        doc="beyond the paper: v <= min(k_v f, sqrt(2 robot.acc_max f)), f = free straight-ahead distance "
        "of the clearance disk among the scan points less the stand-off (see respect_stop_zone)",
    )
    near_field: bool = spec(
        True,
        doc="beyond the paper: beams the clearance disk (see respect_stop_zone) cannot drive along because of "
        "a return nearer than near_field_range leave Psi_path (exact asin widening close up)",
    )
    near_field_range: float = spec(1.0, gt=0.0, doc="range (m) of the near-field disk check")
    safety_margin: float = spec(
        0.10, ge=0.0,
        doc="margin (m) the planner keeps outside the safety stop zone: the clearance disk of near_field and "
            "clearance_limit is robot.radius + safety.lateral_margin + this, and clearance_limit brings v to "
            "0 at safety.stop_distance + this of free travel (with respect_stop_zone false: disk robot.radius "
            "+ this, v = 0 at contact)",
    )
    respect_stop_zone: bool = spec(
        True,
        doc="beyond the paper: the clearance disk is robot.radius + safety.lateral_margin + safety_margin and "
        "clearance_limit brings v to 0 at safety.stop_distance + safety_margin of free travel, so the planner "
        "stays out of the safety supervisor's stop zone; false: disk robot.radius + safety_margin, v = 0 at contact",
    )
    switch_line_of_sight: bool = spec(
        True,
        doc="beyond the paper: switching step 3 (a path node before KP_i+1 in sight) moves on to KP_i+1 only "
        "when the straight line from the robot to KP_i+1 crosses no C-space cell of the map",
    )
    replan: ReplanConfig = field(default_factory=ReplanConfig)

    def validate(self) -> None:
        if not self.r_win_min <= self.r_win_init <= self.r_win_max:
            raise ConfigError("r_win_init", "expected r_win_min <= r_win_init <= r_win_max, got "
                              f"{self.r_win_min} <= {self.r_win_init} <= {self.r_win_max}")
        if not self.psi_2 > self.psi_1:
            raise ConfigError("psi_2", f"expected psi_2 > psi_1 (= {self.psi_1}), got {self.psi_2}")
        total = self.k_gt + self.k_saf + self.k_smo
        if not math.isclose(total, 1.0, rel_tol=0.0, abs_tol=1e-9):
            raise ConfigError("k_gt", f"expected k_gt + k_saf + k_smo = 1, got {total:.6g}")
