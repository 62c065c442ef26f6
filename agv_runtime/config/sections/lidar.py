"""`lidar.*`: the SICK LMS111 connection, start-up, stream supervision and its mounting pose."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import ConfigError, spec

LMS111_FREQUENCIES = (25.0, 50.0)  # Hz (lms111.md §4)
LMS111_RESOLUTIONS = (0.25, 0.5)  # degrees


@dataclass(frozen=True)
class LidarConfig:
    host: str = spec("127.0.0.1", doc="device address (the LMS111 factory default is 192.168.0.1)")
    port: int = spec(2111, ge=1, le=65535, doc="TCP port (2111 CoLa A, 2112 CoLa B)")
    dialect: Literal["cola-a", "cola-b"] = spec(
        "cola-a",
        doc="the CoLa dialect the device's port speaks (2111: cola-a, 2112: cola-b); a wrong dialect gets no "
            "answer (reply timeout)",
    )
    frequency: float = spec(50.0, doc="scan frequency (Hz): 25 or 50")
    resolution: float = spec(0.5, doc="angular resolution (degrees): 0.25 or 0.5")
    apply_scan_config: bool = spec(True, doc="set frequency/resolution with mLMPsetscancfg when the device differs")
    intensities: bool = spec(False, doc="ask for the RSSI1 channel (16-bit) in LMDscandatacfg")
    mount_x: float = spec(0.0, doc="sensor origin in the robot frame, x forward (m)")
    mount_y: float = spec(0.0, doc="sensor origin in the robot frame, y left (m)")
    mount_yaw: float = spec(0.0, doc="sensor yaw in the robot frame (rad), applied after the SICK -90 deg shift")
    upside_down: bool = spec(False, doc="sensor mounted upside down (beam order mirrored)")
    range_min: float = spec(0.05, ge=0.0, doc="returns nearer than this are no return (m)")
    range_max: float = spec(20.0, gt=0.0, doc="returns farther than this are no return; invalid beams carry it (m)")
    connect_timeout: float = spec(2.0, gt=0.0, doc="TCP connect timeout (s)")
    reply_timeout: float = spec(2.0, gt=0.0, doc="wait for one command reply (s); a wrong dialect gives silence")
    startup_timeout: float = spec(45.0, gt=0.0, doc="wait for STlms = 7 after LMCstartmeas (s); a scan config change can take ~30 s")
    status_poll_interval: float = spec(0.5, gt=0.0, doc="STlms poll period during start-up (s)")
    stale_periods: float = spec(3.0, gt=0.0, doc="no scan for this many scan periods is a 'stale' event")
    stream_timeout: float = spec(1.0, gt=0.0, doc="no scan for this long: drop the connection and reconnect (s)")
    backoff_initial: float = spec(0.5, gt=0.0, doc="first reconnect delay (s); doubles per failure")
    backoff_max: float = spec(5.0, gt=0.0, doc="longest reconnect delay (s)")
    shutdown_timeout: float = spec(1.0, gt=0.0, doc="time allowed for sEN LMDscandata 0 + LMCstopmeas on shutdown (s)")
    max_telegram_bytes: int = spec(65536, ge=1024, doc="framer buffer bound: longer telegrams are dropped as garbage")

    def validate(self) -> None:
        if self.frequency not in LMS111_FREQUENCIES:
            raise ConfigError("frequency", f"the LMS111 scans at 25 or 50 Hz, got {self.frequency:g}")
        if self.resolution not in LMS111_RESOLUTIONS:
            raise ConfigError("resolution", f"the LMS111 resolves 0.25 or 0.5 degrees, got {self.resolution:g}")
        if self.range_max <= self.range_min:
            raise ConfigError("range_max", f"must be > range_min ({self.range_min:g})")
        if self.backoff_max < self.backoff_initial:
            raise ConfigError("backoff_max", f"must be >= backoff_initial ({self.backoff_initial:g})")
        stale_s = self.stale_periods / self.frequency
        if self.stream_timeout < stale_s:
            raise ConfigError("stream_timeout", f"must be >= stale_periods / frequency ({stale_s:g} s)")

    @property
    def period(self) -> float:
        """Configured scan period (s)."""
        return 1.0 / self.frequency
