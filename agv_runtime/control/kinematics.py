"""Differential-drive kinematics and wrap-safe wheel odometry (pure).

Frame: REP-103, x forward, omega > 0 counter-clockwise (turning left). Wheel angular speeds are
rad/s at the wheel (after the gear), + = the wheel rolls the robot forward. can_drive.md §5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agv_runtime.types import VelocityCommand, WheelOdometry

# Shared with the drive driver (values layer); re-exported: the core's kinematics API.
from agv_runtime.wheels import EncoderUnwrapper, int32_delta, saturate_wheels, wheel_odometry

__all__ = ["EncoderOdometry", "EncoderUnwrapper", "body_velocity", "counts_to_travel", "int32_delta",
           "saturate_wheels", "wheel_odometry", "wheel_speeds"]


def wheel_speeds(
    cmd: VelocityCommand, track_width: float, wheel_radius: float, max_wheel_rad_s: float
) -> tuple[float, float]:
    """(left, right) wheel angular speeds (rad/s) for body command ``cmd`` (m/s, rad/s).

    ``v_L = v - omega*B/2``, ``v_R = v + omega*B/2``. If either wheel would exceed
    ``max_wheel_rad_s``, both are scaled by the same factor, so the curvature omega/v (the path)
    is kept and only the speed along it drops.
    """
    half = 0.5 * track_width * cmd.omega
    left = (cmd.v - half) / wheel_radius
    right = (cmd.v + half) / wheel_radius
    return saturate_wheels(left, right, max_wheel_rad_s)


def body_velocity(left: float, right: float, track_width: float, wheel_radius: float) -> VelocityCommand:
    """Body velocity (v m/s, omega rad/s) from wheel angular speeds (rad/s)."""
    vl, vr = left * wheel_radius, right * wheel_radius
    return VelocityCommand(0.5 * (vl + vr), (vr - vl) / track_width)


def counts_to_travel(counts: int, encoder_cpr: int, gear_ratio: float, wheel_radius: float, polarity: int = 1) -> float:
    """Wheel arc length (m, + forward) for ``counts`` motor encoder counts: ``Δs = Δc/(CPR·G)·2πr``."""
    return polarity * counts / (encoder_cpr * gear_ratio) * 2.0 * math.pi * wheel_radius


@dataclass
class EncoderOdometry:
    """Raw 32-bit encoder counts of both motors -> :class:`WheelOdometry` (wrap-safe, pure)."""

    encoder_cpr: int
    gear_ratio: float
    wheel_radius: float
    left_polarity: int = 1
    right_polarity: int = -1

    def __post_init__(self) -> None:
        self._left = EncoderUnwrapper()
        self._right = EncoderUnwrapper()

    def update(self, stamp: float, left_raw: int, right_raw: int) -> WheelOdometry:
        cl, cr = self._left.update(left_raw), self._right.update(right_raw)
        return WheelOdometry(
            stamp,
            counts_to_travel(cl, self.encoder_cpr, self.gear_ratio, self.wheel_radius, self.left_polarity),
            counts_to_travel(cr, self.encoder_cpr, self.gear_ratio, self.wheel_radius, self.right_polarity),
        )


def odometry_velocity(previous: WheelOdometry | None, current: WheelOdometry, track_width: float,
                      last: VelocityCommand = VelocityCommand(0.0, 0.0)) -> VelocityCommand:
    """Body velocity (m/s, rad/s) between two consecutive cumulative wheel-travel samples:
    ``v = (dL + dR) / 2 / dt``, ``omega = (dR - dL) / track_width / dt``. Zero without an
    earlier sample; ``last`` when the stamps do not advance (no new information)."""
    if previous is None:
        return VelocityCommand(0.0, 0.0)
    dt = current.stamp - previous.stamp
    if not dt > 0.0:
        return last
    dl = current.left_m - previous.left_m
    dr = current.right_m - previous.right_m
    return VelocityCommand(0.5 * (dl + dr) / dt, (dr - dl) / (track_width * dt))
