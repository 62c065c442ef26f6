"""The pose-estimation interface the runtime talks to.

Wheel odometry and the map-based localizer both implement it, so the control loop never knows
which one it has. Pure: time is passed in, no clocks or I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Protocol

# WheelOdometry is a shared value type (the drive driver produces it); re-exported here because
# the estimator interface is where the core has always taken it from.
from agv_runtime.types import Pose2D, Scan, WheelOdometry

__all__ = ["PoseEstimate", "PoseEstimator", "WheelOdometry"]


@dataclass(frozen=True)
class PoseEstimate:
    """Pose of the robot in the map frame at time ``stamp`` (s), with a confidence in [0, 1]."""

    pose: Pose2D
    stamp: float
    confidence: float = 1.0
    v: float = 0.0  # measured body speed (m/s)
    omega: float = 0.0  # measured turn rate (rad/s)


class PoseEstimator(Protocol):
    """What the runtime core needs from a pose source (odometry or the map-based localizer)."""

    @property
    def lost(self) -> bool:
        """True while the estimate cannot be trusted (the robot must not drive)."""

    def reset(self, pose: Pose2D, stamp: float, rough: bool = False) -> None:
        """Set the pose (initial pose or an operator's correction); ``rough`` asks a localizer
        for a wide search around it (ignored by odometry)."""

    def update_odometry(self, odom: WheelOdometry) -> None:
        """Integrate new cumulative wheel travel."""

    def update_scan(self, scan: Scan) -> None:
        """Correct with a scan (a no-op for pure odometry)."""

    def estimate(self) -> Optional[PoseEstimate]:
        """The newest estimate, or None before the first reset."""

    def status_dict(self) -> dict[str, Any]:
        """The estimator's own state for telemetry (JSON-ready; empty when it has none)."""
