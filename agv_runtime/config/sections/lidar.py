"""`lidar.*`: the SICK LMS111 connection and its mounting pose on the robot."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class LidarConfig:
    host: str = spec("127.0.0.1", doc="device address (the LMS111 factory default is 192.168.0.1)")
    port: int = spec(2111, ge=1, le=65535, doc="TCP port (2111 CoLa A, 2112 CoLa B)")
    dialect: Literal["cola-a", "cola-b"] = spec("cola-a", doc="CoLa dialect")
    frequency: float = spec(50.0, doc="scan frequency (Hz): 25 or 50")
    resolution: float = spec(0.5, doc="angular resolution (degrees): 0.25 or 0.5")
    mount_x: float = spec(0.0, doc="sensor origin in the robot frame, x forward (m)")
    mount_y: float = spec(0.0, doc="sensor origin in the robot frame, y left (m)")
    mount_yaw: float = spec(0.0, doc="sensor yaw in the robot frame (rad), applied after the SICK -90 deg shift")
    upside_down: bool = spec(False, doc="sensor mounted upside down (beam order mirrored)")
