"""Differential-drive kinematics and wrap-safe wheel odometry (pure).

Frame: REP-103, x forward, omega > 0 counter-clockwise (turning left). Wheel angular speeds are
rad/s at the wheel (after the gear), + = the wheel rolls the robot forward. can_drive.md §5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from agv_runtime.localization.interface import WheelOdometry
from agv_runtime.types import VelocityCommand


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


def saturate_wheels(left: float, right: float, limit: float) -> tuple[float, float]:
    """Scale (left, right) by one common factor so that neither exceeds ``limit`` in magnitude."""
    peak = max(abs(left), abs(right))
    if peak > limit > 0.0:
        k = limit / peak
        return left * k, right * k
    return left, right


def body_velocity(left: float, right: float, track_width: float, wheel_radius: float) -> VelocityCommand:
    """Body velocity (v m/s, omega rad/s) from wheel angular speeds (rad/s)."""
    vl, vr = left * wheel_radius, right * wheel_radius
    return VelocityCommand(0.5 * (vl + vr), (vr - vl) / track_width)


def int32_delta(previous: int, current: int) -> int:
    """The signed change between two raw 32-bit counter readings, correct across the wrap."""
    d = (current - previous) & 0xFFFFFFFF
    return d - (1 << 32) if d & 0x80000000 else d


@dataclass
class EncoderUnwrapper:
    """Turns a wrapping 32-bit encoder reading into a cumulative count (pure, no clock).

    The first reading is the zero: the cumulative value counts travel since then.
    """

    last_raw: Optional[int] = None
    total: int = 0

    def update(self, raw: int) -> int:
        if self.last_raw is not None:
            self.total += int32_delta(self.last_raw, raw)
        self.last_raw = int(raw)
        return self.total

    def reset(self) -> None:
        self.last_raw = None
        self.total = 0


def counts_to_travel(counts: int, encoder_cpr: int, gear_ratio: float, wheel_radius: float, polarity: int = 1) -> float:
    """Wheel arc length (m, + forward) for ``counts`` motor encoder counts: ``Δs = Δc/(CPR·G)·2πr``."""
    return polarity * counts / (encoder_cpr * gear_ratio) * 2.0 * math.pi * wheel_radius


def wheel_odometry(stamp: float, left_pos_rad: float, right_pos_rad: float, wheel_radius: float) -> WheelOdometry:
    """Cumulative wheel travel (m) from cumulative wheel angles (rad, + forward)."""
    return WheelOdometry(stamp, left_pos_rad * wheel_radius, right_pos_rad * wheel_radius)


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


def odometry_velocity(previous: Optional[WheelOdometry], current: WheelOdometry, track_width: float,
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
