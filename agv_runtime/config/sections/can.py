"""`can.*` and `drives.*`: the CAN bus and the CiA 402 wheel drives.

Units: metres, seconds, motor rpm (before the gear); "drive units" are what the drive's
0x60FF / 0x606C objects count in (see ``drives.velocity_command_scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class CanConfig:
    # python-can's udp_multicast is deliberately not offered (loopback-only rule).
    interface: Literal["socketcan", "slcan", "virtual", "remote"] = spec(
        "virtual",
        doc="python-can interface: socketcan (can0, vcan0), slcan (USB-CAN adapter, via pyserial), virtual "
            "(in-process, tests), remote (python-can-remote); udp_multicast is refused (loopback-only rule)",
    )
    channel: str = spec("agv", doc="bus channel: can0/vcan0, a serial port, a virtual channel name, or ws://127.0.0.1:PORT/")
    bitrate: int = spec(500000, gt=0, doc="bit rate (bit/s); socketcan takes it from `ip link`, slcan sets it")
    slcan_sleep_after_open: float = spec(0.5, ge=0.0, le=10.0, doc="slcan: seconds to wait after opening the serial port")

    def validate(self) -> None:
        if not self.channel:
            raise ConfigError("channel", "must not be empty")
        if self.interface == "remote" and not self.channel.startswith(("ws://", "wss://")):
            raise ConfigError("channel", f"remote needs a ws://HOST:PORT/ address, got {self.channel!r}")


@dataclass(frozen=True)
class DrivesConfig:
    profile: Literal["cia402", "zlac8015d"] = spec(
        "cia402",
        doc="cia402: one node per wheel, standard objects at sub 0; zlac8015d: one node, sub 1 left / 2 "
            "right, 0x60FF in rpm, 0x606C in 0.1 rpm, ramps in ms, 0x2000 comm-loss time",
    )
    left_node_id: int = spec(1, ge=1, le=127, doc="cia402: left wheel node id")
    right_node_id: int = spec(2, ge=1, le=127, doc="cia402: right wheel node id")
    node_id: int = spec(1, ge=1, le=127, doc="zlac8015d: the single node id")
    wheel_radius: float = spec(0.085, gt=0.0, doc="wheel radius (m)")
    track_width: float = spec(0.40, gt=0.0, doc="distance between the wheel contact points (m)")
    gear_ratio: float = spec(1.0, gt=0.0, doc="motor revolutions per wheel revolution (hub motors: 1)")
    encoder_cpr: int = spec(4096, gt=0, doc="encoder counts per motor revolution (0x6064 units)")
    left_polarity: int = spec(1, doc="+1 or -1: sign from + drive rpm to + robot-forward wheel motion, left")
    right_polarity: int = spec(-1, doc="+1 or -1, right (mirrored mounting: -1)")
    max_motor_rpm: float = spec(
        1000.0, gt=0.0,
        doc="motor speed limit (rpm); beyond it both wheels are scaled by one factor (curvature kept); the "
            "ZLAC8015D's 0x2008 allows at most 1000",
    )
    velocity_command_scale: float = spec(1.0, gt=0.0, doc="cia402: 0x60FF units per motor rpm (zlac8015d: fixed 1 rpm)")
    velocity_feedback_scale: float = spec(1.0, gt=0.0, doc="cia402: 0x606C units per motor rpm (zlac8015d: fixed 0.1 rpm)")
    accel_rpm_s: float = spec(2000.0, gt=0.0, doc="cia402: 0x6083 profile acceleration (motor rpm/s, scaled by velocity_command_scale)")
    decel_rpm_s: float = spec(2000.0, gt=0.0, doc="cia402: 0x6084 profile deceleration (motor rpm/s)")
    accel_ms: int = spec(200, ge=0, le=32767, doc="zlac8015d: 0x6083:01/02 acceleration ramp time (ms)")
    decel_ms: int = spec(200, ge=0, le=32767, doc="zlac8015d: 0x6084:01/02 deceleration ramp time (ms)")
    heartbeat_ms: int = spec(100, ge=10, le=10000, doc="drive heartbeat producer time written to 0x1017 (ms)")
    heartbeat_loss_factor: float = spec(2.5, ge=1.5, le=10.0, doc="drive declared lost after this many heartbeat periods of silence")
    startup_timeout: float = spec(2.0, gt=0.0, le=60.0, doc="a drive never heard within this time (s) after NMT start is a fault")
    sdo_timeout: float = spec(0.3, gt=0.0, le=10.0, doc="SDO response timeout (s)")
    state_timeout: float = spec(
        1.0, gt=0.0, le=30.0,
        doc="timeout (s) for each CiA 402 step (controlword 0x06, 0x07, 0x0F, fault reset) to show on the "
            "statusword",
    )
    command_timeout: float = spec(0.3, gt=0.0, le=10.0, doc="no command_wheels call within this time (s): wheels commanded to zero")
    rpdo_period: float = spec(
        0.05, gt=0.0, le=1.0, doc="the velocity RPDO is re-sent at least this often (s) to keep the drive's comm watchdog fed"
    )
    tpdo_period_ms: int = spec(20, ge=1, le=1000, doc="TPDO event timer (ms) for statusword, velocity and position feedback")
    comm_loss_ms: int = spec(
        500, ge=0, le=65535, doc="drive stops by itself after this much master silence (ms): 0x2000 (zlac8015d) or "
        "the 0x1016 consumer time with 0x6007 (cia402); 0 = off"
    )
    abort_connection_option: int = spec(
        3, ge=-32768, le=32767, doc="cia402: 0x6007 action on lost master heartbeat: 1 fault, 2 disable voltage, 3 quick stop"
    )
    master_node_id: int = spec(127, ge=1, le=127, doc="cia402: node id of this computer's heartbeat, consumed by the drives (0x1016)")
    master_heartbeat_ms: int = spec(100, ge=10, le=10000, doc="cia402: this computer's heartbeat period (ms)")
    supervision_period: float = spec(0.01, gt=0.0, le=0.5, doc="period (s) of the supervision loop in run()")
    recovery_interval: float = spec(1.0, gt=0.0, le=60.0, doc="seconds between recovery attempts of a faulted drive")
    auto_recover: bool = spec(True, doc="re-initialise a faulted drive automatically once it answers again")
    stop_timeout: float = spec(
        1.0, ge=0.0, le=30.0, doc="stop(): wait at most this long (s) for the wheels to stand still before disabling"
    )

    def validate(self) -> None:
        for key in ("left_polarity", "right_polarity"):
            if getattr(self, key) not in (1, -1):
                raise ConfigError(key, f"expected 1 or -1, got {getattr(self, key)!r}")
        if self.profile == "cia402" and self.left_node_id == self.right_node_id:
            raise ConfigError("right_node_id", "must differ from left_node_id for the cia402 profile")
        if self.profile == "cia402" and self.master_node_id in (self.left_node_id, self.right_node_id):
            raise ConfigError("master_node_id", "must differ from the drives' node ids")
        if self.comm_loss_ms and self.profile == "cia402" and self.comm_loss_ms <= 2 * self.master_heartbeat_ms:
            raise ConfigError("comm_loss_ms", f"must exceed 2 x master_heartbeat_ms ({2 * self.master_heartbeat_ms} ms)")
        if self.comm_loss_ms and self.comm_loss_ms < 2000 * self.rpdo_period and self.profile == "zlac8015d":
            raise ConfigError("comm_loss_ms", f"must be at least 2 x rpdo_period ({2000 * self.rpdo_period:.0f} ms)")
        if self.profile == "zlac8015d" and self.max_motor_rpm > 1000:
            raise ConfigError("max_motor_rpm", "the ZLAC8015D accepts at most 1000 rpm")

    @property
    def max_wheel_rad_s(self) -> float:
        """Wheel speed limit (rad/s at the wheel) implied by ``max_motor_rpm`` and the gear."""
        return self.max_motor_rpm * 2.0 * math.pi / (60.0 * self.gear_ratio)
