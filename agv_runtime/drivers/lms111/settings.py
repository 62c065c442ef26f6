"""What the LMS111 client is told (plain values, no config loader).

The driver depends on numpy and agv_runtime's value types only; the shell maps the validated
``lidar.*`` config section onto this, field for field with the same names
(agv_runtime/runtime/device_settings.py), so bounds, defaults and documentation live in the
config. Units: seconds, metres, radians (mount), Hz, degrees (resolution).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Lms111Settings:
    host: str
    port: int
    dialect: str  # "cola-a" or "cola-b"
    frequency: float  # Hz, 25 or 50
    resolution: float  # degrees, 0.25 or 0.5
    apply_scan_config: bool  # mLMPsetscancfg when the device differs
    intensities: bool  # ask for RSSI1
    mount_x: float  # m, robot frame
    mount_y: float
    mount_yaw: float  # rad, after the SICK -90 deg shift
    upside_down: bool
    range_min: float  # m
    range_max: float  # m
    connect_timeout: float  # s
    reply_timeout: float  # s
    startup_timeout: float  # s
    status_poll_interval: float  # s
    stale_periods: float  # scan periods without a scan: "stale" event
    stream_timeout: float  # s without a scan: reconnect
    backoff_initial: float  # s
    backoff_max: float  # s
    shutdown_timeout: float  # s
    max_telegram_bytes: int

    @property
    def period(self) -> float:
        """Configured scan period (s)."""
        return 1.0 / self.frequency
