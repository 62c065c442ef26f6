"""Wheel arithmetic shared by the drive driver and the pure core (values layer: no dependencies).

Wheel angular speeds are rad/s at the wheel (after the gear), + = the wheel rolls the robot
forward; encoder counts are the drives' raw 32-bit position actual (0x6064), which wraps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from agv_runtime.types import WheelOdometry


def saturate_wheels(left: float, right: float, limit: float) -> tuple[float, float]:
    """Scale (left, right) by one common factor so that neither exceeds ``limit`` in magnitude
    (the ratio, i.e. the path's curvature, is kept)."""
    peak = max(abs(left), abs(right))
    if peak > limit > 0.0:
        k = limit / peak
        return left * k, right * k
    return left, right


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


def wheel_odometry(stamp: float, left_pos_rad: float, right_pos_rad: float, wheel_radius: float) -> WheelOdometry:
    """Cumulative wheel travel (m) from cumulative wheel angles (rad, + forward) and the wheel
    radius (m)."""
    return WheelOdometry(stamp, left_pos_rad * wheel_radius, right_pos_rad * wheel_radius)
