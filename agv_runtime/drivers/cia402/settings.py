"""What the CiA 402 driver is told: the CAN bus and the drives (plain values, no config loader).

The driver depends on python-can, canopen, numpy and agv_runtime's value types only; the shell
maps the validated ``can.*`` / ``drives.*`` config sections onto these (field for field, same
names: agv_runtime/runtime/device_settings.py), so bounds, defaults and the documentation of
every value live in the config (README, config reference). Units: seconds, milliseconds where
the name says ``_ms``, motor rpm before the gear; "drive units" are what 0x60FF / 0x606C count in.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BusSettings:
    """The python-can bus to open: ``interface`` socketcan, slcan, virtual or remote."""

    interface: str
    channel: str
    bitrate: int  # bit/s (slcan and remote set it; socketcan takes it from `ip link`)
    slcan_sleep_after_open: float  # s


@dataclass(frozen=True)
class DriveSettings:
    """The wheel drives: addressing and units (what the bring-up writes), then supervision."""

    profile: str  # "cia402" (one node per wheel) or "zlac8015d" (one node, sub 1 left / 2 right)
    left_node_id: int
    right_node_id: int
    node_id: int  # zlac8015d
    gear_ratio: float  # motor revolutions per wheel revolution
    encoder_cpr: int  # 0x6064 counts per motor revolution
    left_polarity: int  # +1 / -1: sign from + drive rpm to + robot-forward wheel motion
    right_polarity: int
    max_motor_rpm: float
    velocity_command_scale: float  # cia402: 0x60FF units per motor rpm
    velocity_feedback_scale: float  # cia402: 0x606C units per motor rpm
    accel_rpm_s: float  # cia402: 0x6083 (motor rpm/s)
    decel_rpm_s: float  # cia402: 0x6084
    accel_ms: int  # zlac8015d: ramp times
    decel_ms: int
    heartbeat_ms: int  # drive heartbeat producer time, 0x1017
    comm_loss_ms: int  # drive stops by itself after this much master silence; 0 = off
    abort_connection_option: int  # cia402: 0x6007
    master_node_id: int  # cia402: this computer's heartbeat node id (0x1016 on the drives)
    master_heartbeat_ms: int
    tpdo_period_ms: int  # TPDO event timer
    heartbeat_loss_factor: float  # a drive is lost after this many heartbeat periods of silence
    startup_timeout: float  # s: Operational heartbeat after NMT start
    sdo_timeout: float  # s
    state_timeout: float  # s: each CiA 402 step confirmed on the statusword
    command_timeout: float  # s without command_wheels: wheels to zero
    rpdo_period: float  # s: RPDO keep-alive
    supervision_period: float  # s
    recovery_interval: float  # s between recovery attempts
    auto_recover: bool
    stop_timeout: float  # s: stop() waits this long for standstill

    @property
    def heartbeat_timeout(self) -> float:
        """Silence (s) after which a drive is declared lost."""
        return self.heartbeat_loss_factor * self.heartbeat_ms / 1000.0
