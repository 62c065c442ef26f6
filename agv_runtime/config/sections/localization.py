"""`localization.*`: pose estimation (wheel odometry, or scan-to-map matching fused with it)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class LocalizationConfig:
    method: Literal["odometry", "scan_match"] = spec(
        "odometry", doc="pose source: wheel odometry only, or the map-based localizer (scan matching + odometry)"
    )
    initial_pose_rough: bool = spec(
        True, doc="treat an initial pose (mission.initial_pose, cmd/initial_pose) as rough: global search around it"
    )
    update_period: float = spec(
        0.1, ge=0.0, doc="minimum time between scan matches (s, 10 % slack for jitter); scans in between are skipped"
    )
    sigma: float = spec(0.1, gt=0.0, doc="likelihood-field standard deviation (m)")
    max_distance: float = spec(0.5, gt=0.0, doc="distance-field clamp (m); points farther from the map score 0")
    angular_resolution: float = spec(math.radians(0.5), gt=0.0, doc="finest rotation step of the search (rad)")
    search_linear: float = spec(0.2, gt=0.0, doc="tracking search window half-width in x and y (m)")
    search_angular: float = spec(0.1, gt=0.0, doc="tracking search window half-width in heading (rad)")
    global_search_linear: float = spec(1.0, gt=0.0, le=3.0, doc="global search half-width around a rough pose (m)")
    global_search_angular: float = spec(0.8, gt=0.0, le=math.pi, doc="global search half-width in heading (rad)")
    search_keep: int = spec(3, ge=1, doc="candidates kept per resolution level while tracking")
    global_search_keep: int = spec(12, ge=1, doc="candidates kept per resolution level in a global search")
    coarse_points: int = spec(180, ge=10, doc="scan points used on the coarse levels (decimated evenly)")
    refine_iterations: int = spec(5, ge=0, doc="Gauss-Newton steps after the grid search")
    min_points: int = spec(30, ge=3, doc="a scan with fewer valid points is not matched")
    score_floor: float = spec(0.2, ge=0.0, lt=1.0, doc="match score (mean likelihood) that maps to confidence 0")
    score_good: float = spec(0.7, gt=0.0, le=1.0, doc="match score that maps to confidence 1")
    min_match_score: float = spec(
        0.3, ge=0.0, le=1.0,
        doc="a tracking match below this score corrects nothing; the scan is searched again in the global window",
    )
    accept_score: float = spec(0.8, ge=0.0, le=1.0, doc="a global search result is taken as the pose at or above this score")
    confidence_time_constant: float = spec(0.5, gt=0.0, doc="smoothing time constant of the confidence (s)")
    min_confidence: float = spec(0.3, ge=0.0, le=1.0, doc="below this confidence the lost timer runs")
    recover_confidence: float = spec(0.5, ge=0.0, le=1.0, doc="at or above this confidence localization is good again")
    lost_time: float = spec(2.0, ge=0.0, doc="confidence below min_confidence this long (s) -> lost (robot stops)")
    odom_noise: float = spec(0.02, gt=0.0, doc="wheel travel noise, standard deviation per sqrt(m) of travel")
    match_std_xy: float = spec(0.02, gt=0.0, doc="floor of a scan match's position standard deviation (m)")
    match_std_theta: float = spec(0.01, gt=0.0, doc="floor of a scan match's heading standard deviation (rad)")
    innovation_gate: float = spec(25.0, gt=0.0, doc="Mahalanobis^2 gate of a tracking correction (3 dof)")
    history: float = spec(1.0, gt=0.0, doc="odometry history kept to place a scan at its own stamp (s)")

    def validate(self) -> None:
        if self.score_good <= self.score_floor:
            raise ConfigError("score_good", f"expected > score_floor ({self.score_floor}), got {self.score_good}")
        if self.recover_confidence < self.min_confidence:
            raise ConfigError(
                "recover_confidence", f"expected >= min_confidence ({self.min_confidence}), got {self.recover_confidence}"
            )
        if self.global_search_linear < self.search_linear:
            raise ConfigError(
                "global_search_linear", f"expected >= search_linear ({self.search_linear}), got {self.global_search_linear}"
            )
