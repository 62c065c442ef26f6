"""Boundary value types shared by the planner, drivers, simulator and runtime.

The bottom layer: imports nothing of agv_runtime, so the drivers may use it (see the README's
layer map).

Frames and units: metres, radians, seconds; REP-103 (x forward, y left, angles
counter-clockwise). Angles are wrapped to (-pi, pi] by :func:`wrap_angle`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (or array of angles) to (-pi, pi]."""
    w = np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)
    return float(w) if np.ndim(w) == 0 else w


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position (m) and heading theta (rad, CCW from the frame's x axis)."""

    x: float
    y: float
    theta: float

    def compose(self, other: Pose2D) -> Pose2D:
        """self ⊕ other: ``other`` expressed in this pose's frame, mapped to the parent frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            float(wrap_angle(self.theta + other.theta)),
        )

    def inverse(self) -> Pose2D:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, float(wrap_angle(-self.theta)))


@dataclass(frozen=True)
class VelocityCommand:
    """Body-frame command: v forward (m/s), omega counter-clockwise (rad/s)."""

    v: float
    omega: float


STOP = VelocityCommand(0.0, 0.0)


@dataclass(frozen=True)
class WheelOdometry:
    """Cumulative wheel travel at time ``stamp`` (s): arc length of each wheel (m, + = the wheel
    rolled the robot forward), wrap-free. What the drive driver's feedback becomes and what the
    pose estimators integrate."""

    stamp: float
    left_m: float
    right_m: float


@dataclass(frozen=True, eq=False)
class Scan:
    """One planar LiDAR scan in the robot frame.

    Beam k points at ``angle_min + k * angle_increment`` (rad, robot frame, 0 = heading, CCW
    positive) from the robot origin. ``ranges`` are metres; ``valid[k]`` is False where the
    sensor gave no return (below its minimum range, no echo, dazzled). Invalid beams carry
    ``range_max`` in ``ranges`` so that consumers that ignore ``valid`` see "free to d_max".
    ``stamp`` is the acquisition time (s) on the clock the caller chose (monotonic in the
    runtime, simulated time in the simulator).
    """

    stamp: float
    angle_min: float
    angle_increment: float
    ranges: np.ndarray
    valid: np.ndarray
    range_max: float = 20.0
    range_min: float = 0.05
    intensities: Optional[np.ndarray] = None
    _angles: np.ndarray = field(init=False, repr=False, compare=False)  # set by __post_init__

    def __post_init__(self) -> None:
        ranges = np.asarray(self.ranges, dtype=np.float64)
        valid = np.asarray(self.valid, dtype=bool)
        if ranges.ndim != 1 or valid.shape != ranges.shape:
            raise ValueError("Scan.ranges and Scan.valid must be 1-D arrays of equal length")
        object.__setattr__(self, "ranges", ranges)
        object.__setattr__(self, "valid", valid)
        angles = self.angle_min + self.angle_increment * np.arange(ranges.size, dtype=np.float64)
        object.__setattr__(self, "_angles", angles)

    @property
    def count(self) -> int:
        return int(self.ranges.size)

    @property
    def angles(self) -> np.ndarray:
        """Beam angles (rad, robot frame)."""
        return self._angles

    @property
    def angle_max(self) -> float:
        return self.angle_min + self.angle_increment * (self.count - 1)

    @classmethod
    def from_ranges(
        cls,
        stamp: float,
        angle_min: float,
        angle_increment: float,
        ranges: np.ndarray,
        range_max: float = 20.0,
        range_min: float = 0.05,
        intensities: Optional[np.ndarray] = None,
    ) -> Scan:
        """Build a scan from raw ranges; NaN, non-finite, < range_min or > range_max are no return."""
        r = np.asarray(ranges, dtype=np.float64)
        valid = np.isfinite(r) & (r >= range_min) & (r <= range_max)
        r = np.where(valid, r, range_max)
        return cls(stamp, angle_min, angle_increment, r, valid, range_max, range_min, intensities)

    def points(self) -> np.ndarray:
        """(M, 2) end points of the valid beams in the robot frame (m)."""
        a = self.angles[self.valid]
        r = self.ranges[self.valid]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
