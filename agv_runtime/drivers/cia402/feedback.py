"""Wheel feedback from received TPDO frames (pure: no bus, no clock, no asyncio).

The same code turns ``/can/rx`` frames into wheel speeds and cumulative wheel angles in the
live :class:`~agv_runtime.drivers.cia402.controller.DriveController` and in offline replay
(``agv replay``): per side, the raw velocity actual (drive units) and the 32-bit position
actual unwrapped into a cumulative count; scaled to the wheel (rad/s, rad; + = robot forward)
by :class:`~agv_runtime.drivers.cia402.profiles.WheelScaling`. ``stamp`` is the receipt time (s, the
caller's clock) of the newest TPDO that decoded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from agv_runtime.drivers.cia402.profiles import (
    LEFT,
    RIGHT,
    DriveProfile,
    PdoEntry,
    PdoLayout,
    WheelScaling,
    build_profile,
    wheel_scaling,
)
from agv_runtime.drivers.cia402.settings import DriveSettings
from agv_runtime.types import WheelOdometry
from agv_runtime.wheels import EncoderUnwrapper, wheel_odometry


@dataclass(frozen=True)
class WheelState:
    """Wheel angular speeds (rad/s) and cumulative wheel angles (rad) at the wheel after the
    gear, + = the wheel moves the robot forward; ``stamp`` as in the module docstring."""

    stamp: float
    left_rad_s: float
    right_rad_s: float
    left_pos_rad: float
    right_pos_rad: float


class FeedbackDecoder:
    """Accumulates TPDO values of the drive ``profile`` (the controller's, or one built from
    :class:`DriveSettings` with :meth:`from_settings`). Feed frames in receipt order."""

    def __init__(self, profile: DriveProfile, scaling: WheelScaling):
        self.profile = profile
        self.scaling = scaling
        self.vel_raw = {LEFT: 0, RIGHT: 0}
        self.unwrap = {LEFT: EncoderUnwrapper(), RIGHT: EncoderUnwrapper()}
        self.stamp = 0.0
        self.frames = 0  # TPDOs that decoded
        self._tpdos: dict[int, PdoLayout] = {t.cob_id: t for n in profile.nodes for t in n.tpdos}

    @classmethod
    def from_settings(cls, settings: DriveSettings) -> FeedbackDecoder:
        return cls(build_profile(settings), wheel_scaling(settings))

    def tpdo_layout(self, cob_id: int) -> Optional[PdoLayout]:
        return self._tpdos.get(cob_id)

    def decode_tpdo(self, tpdo: PdoLayout, data: bytes, t: float) -> Optional[list[tuple[PdoEntry, int]]]:
        """Apply one TPDO received at ``t``; returns its (entry, value) pairs (the controller
        checks the statusword), or None if the length does not fit the mapping (ignored)."""
        values = self.profile.decode_tpdo(tpdo, data)
        if values is None:
            return None
        self.stamp = t
        self.frames += 1
        for entry, value in values:
            if entry.field == "velocity":
                self.vel_raw[entry.wheel] = value
            elif entry.field == "position":
                self.unwrap[entry.wheel].update(value)
        return values

    def on_frame(self, arbitration_id: int, data: bytes, t: float, *, extended: bool = False,
                 remote: bool = False, error: bool = False) -> bool:
        """Any received frame: applied if it is one of the profile's TPDOs; True if it was."""
        if extended or remote or error:
            return False
        tpdo = self._tpdos.get(int(arbitration_id))
        return tpdo is not None and self.decode_tpdo(tpdo, bytes(data), t) is not None

    def restart(self, sides) -> None:
        """A drive was (re-)initialised: its next position reading is a new zero, while the
        cumulative total is kept (odometry continues across a re-init)."""
        for side in sides:
            self.unwrap[side].last_raw = None

    def speeds_rpm(self) -> tuple[float, float]:
        p = self.profile
        return p.feedback_rpm(self.vel_raw[LEFT]), p.feedback_rpm(self.vel_raw[RIGHT])

    def state(self) -> WheelState:
        p, s = self.profile, self.scaling
        return WheelState(
            stamp=self.stamp,
            left_rad_s=s.wheel_rad_s(LEFT, p.feedback_rpm(self.vel_raw[LEFT])),
            right_rad_s=s.wheel_rad_s(RIGHT, p.feedback_rpm(self.vel_raw[RIGHT])),
            left_pos_rad=s.wheel_rad(LEFT, self.unwrap[LEFT].total),
            right_pos_rad=s.wheel_rad(RIGHT, self.unwrap[RIGHT].total),
        )

    def odometry(self, wheel_radius: float) -> WheelOdometry:
        """Cumulative wheel travel (m) at :attr:`stamp`."""
        st = self.state()
        return wheel_odometry(st.stamp, st.left_pos_rad, st.right_pos_rad, wheel_radius)
