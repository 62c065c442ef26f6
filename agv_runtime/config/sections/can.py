"""`can.*` and `drives.*`: the CAN bus and the CiA 402 wheel drives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class CanConfig:
    interface: Literal["socketcan", "slcan", "virtual", "remote"] = spec("virtual", doc="python-can interface")
    channel: str = spec("agv", doc="bus channel: can0/vcan0, a serial port, a virtual channel name, or ws://127.0.0.1:PORT/")
    bitrate: int = spec(500000, gt=0, doc="bit rate (bit/s)")


@dataclass(frozen=True)
class DrivesConfig:
    profile: Literal["cia402", "zlac8015d"] = spec("cia402", doc="drive profile")
    left_node_id: int = spec(1, ge=1, le=127)
    right_node_id: int = spec(2, ge=1, le=127)
    node_id: int = spec(1, ge=1, le=127, doc="zlac8015d: the single node id")
    wheel_radius: float = spec(0.085, gt=0.0, doc="wheel radius (m)")
    track_width: float = spec(0.40, gt=0.0, doc="distance between the wheel contact points (m)")
