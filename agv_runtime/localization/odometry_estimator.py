"""Wheel-odometry-only pose estimation (pure): dead reckoning from a reset pose.

Frames and units: map frame, metres, radians (REP-103). Implements
:class:`agv_runtime.localization.interface.PoseEstimator`; scans are ignored.
"""

from __future__ import annotations

from typing import Any, Optional

from agv_runtime.control.odometry import integrate_wheel_travel
from agv_runtime.localization.interface import PoseEstimate, WheelOdometry
from agv_runtime.types import Pose2D, Scan


class OdometryEstimator:
    """Integrates cumulative wheel travel on a track ``track_width`` (m) from the last reset.

    Only increments of the cumulative travel are used: the first sample sets the reference, and
    a reset keeps it, so the pose never jumps by the wheels' total travel. Confidence is always 1.0: odometry has no
    measure of its own drift; ``lost`` is always False.
    """

    def __init__(self, track_width: float):
        if not track_width > 0:
            raise ValueError(f"track_width must be > 0 m, got {track_width!r}")
        self.track_width = float(track_width)
        self._pose: Optional[Pose2D] = None
        self._stamp = 0.0
        self._last: Optional[WheelOdometry] = None
        self._v = 0.0
        self._omega = 0.0

    @property
    def lost(self) -> bool:
        return False

    def reset(self, pose: Pose2D, stamp: float, rough: bool = False) -> None:
        """Set the pose; ``rough`` means nothing to odometry (there is no search to widen)."""
        self._pose = pose
        self._stamp = float(stamp)
        self._v = 0.0
        self._omega = 0.0

    def update_odometry(self, odom: WheelOdometry) -> None:
        last, self._last = self._last, odom
        if last is None or self._pose is None:
            return
        d_left = odom.left_m - last.left_m
        d_right = odom.right_m - last.right_m
        self._pose = integrate_wheel_travel(self._pose, d_left, d_right, self.track_width)
        dt = odom.stamp - last.stamp
        if dt > 0:
            self._v = 0.5 * (d_left + d_right) / dt
            self._omega = (d_right - d_left) / self.track_width / dt
        self._stamp = max(self._stamp, odom.stamp)

    def update_scan(self, scan: Scan) -> None:
        """Odometry ignores scans."""

    def estimate(self) -> Optional[PoseEstimate]:
        if self._pose is None:
            return None
        return PoseEstimate(self._pose, self._stamp, 1.0, self._v, self._omega)

    def status_dict(self) -> dict[str, Any]:
        """Odometry has no state worth reporting beyond the pose."""
        return {}
