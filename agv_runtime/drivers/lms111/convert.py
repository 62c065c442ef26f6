"""Decoded LMDscandata -> the planner's :class:`Scan` in the robot frame (REP-103).

SICK frame: 0 deg points right, 90 deg straight ahead, CCW (lms111.md §3 "Angles"), so the
sensor's REP-103 angle is ``sick - 90 deg``. Then the mounting pose applies: an upside-down
sensor mirrors the angles (theta -> -theta), then ``mount_yaw`` rotates and ``(mount_x, mount_y)``
translates into the robot frame. Beams keep ascending angles (an upside-down scan is reversed).

A translated sensor's beams do not start at the robot origin, but :class:`Scan` is a uniform fan
from the origin. The end points are therefore re-projected into the robot origin's polar grid (the
sensor's angular step, the rotated sensor fan's span) keeping the nearest return per beam: a
conservative choice for obstacle avoidance [design choice, not from a source].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from agv_runtime.drivers.lms111.errors import DecodeError
from agv_runtime.drivers.lms111.scandata import NO_RETURN_BELOW, Channel, ScanData, decode_scandata
from agv_runtime.drivers.lms111.settings import Lms111Settings
from agv_runtime.drivers.lms111.values import Dialect
from agv_runtime.types import Scan

_DEG = math.pi / 180.0
SICK_TO_ROBOT = -math.pi / 2  # REP-103 angle = SICK angle - 90 deg


@dataclass(frozen=True)
class MountPose:
    """Sensor pose on the robot: position (m, robot frame), yaw (rad, after the -90 deg shift),
    and whether the sensor is mounted upside down."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    upside_down: bool = False

    @classmethod
    def from_settings(cls, s: Lms111Settings) -> MountPose:
        """From the client's settings (``lidar.mount_x/mount_y/mount_yaw/upside_down``)."""
        return cls(s.mount_x, s.mount_y, s.mount_yaw, s.upside_down)


@dataclass(frozen=True, eq=False)
class ScanFrame:
    """One received scan: the robot-frame scan plus the device's counters and the raw telegram.

    ``device_time_us`` is the device's µs-since-power-on of the scan's first beam (wraps at 2^32);
    ``received_at`` is the host clock (s) when the telegram was complete; ``raw`` is the whole
    frame as received, for the recorder.
    """

    scan: Scan
    raw: bytes
    scan_counter: int
    telegram_counter: int
    device_time_us: int
    frequency_hz: float
    received_at: float
    data: Optional[ScanData] = None


def _rssi_channel(d: ScanData, dist: Channel) -> Optional[Channel]:
    echo = dist.content[4]
    for name in (f"RSSI{echo}", "RSSI1"):
        ch = d.channel(name)
        if ch is not None and ch.count == dist.count:
            return ch
    return None


def to_scan(
    decoded: ScanData,
    mount: MountPose = MountPose(),
    stamp: float = 0.0,
    range_min: float = 0.05,
    range_max: float = 20.0,
    echo: int = 1,
) -> Scan:
    """The robot-frame :class:`Scan` of ``decoded``'s DIST<echo> channel (metres, radians).

    Values below 16 are "no return" (LMS4400 OI p.56); range = value * scale / 1000 + offset
    (sick_scan_xd); start angle, step and count come from the channel header. Intensities are the
    matching RSSI channel when the telegram carries one.
    """
    dist = decoded.channel(f"DIST{echo}")
    if dist is None:
        raise DecodeError(0, f"scan has no DIST{echo} channel")
    raw = dist.data
    r = raw.astype(np.float64) * (dist.scale * 0.001) + dist.offset
    valid = (raw >= NO_RETURN_BELOW) & (r >= range_min) & (r <= range_max)
    rssi = _rssi_channel(decoded, dist)
    inten = rssi.data.astype(np.float64) if rssi is not None else None
    inc = dist.angle_step * 1e-4 * _DEG
    a0 = dist.start_angle * 1e-4 * _DEG + SICK_TO_ROBOT
    n = raw.size
    if mount.upside_down:
        # Mirror (theta -> -theta) and reverse so angles still ascend.
        a0 = -(a0 + inc * (n - 1))
        r = r[::-1]
        valid = valid[::-1]
        if inten is not None:
            inten = inten[::-1]
    a0 = a0 + mount.yaw
    if mount.x == 0.0 and mount.y == 0.0:
        ranges = np.where(valid, r, range_max)
        return Scan(stamp, a0, inc, ranges, valid, range_max, range_min, inten)
    return _reproject(stamp, a0, inc, n, r, valid, inten, mount, range_min, range_max)


def _reproject(stamp, a0, inc, n, r, valid, inten, mount, range_min, range_max) -> Scan:
    a = a0 + inc * np.arange(n)
    rv = r[valid]
    av = a[valid]
    px = mount.x + rv * np.cos(av)
    py = mount.y + rv * np.sin(av)
    r2 = np.hypot(px, py)
    a2 = np.arctan2(py, px)
    rel = np.mod(a2 - a0 + 0.5 * inc, 2 * np.pi) - 0.5 * inc
    k = np.rint(rel / inc).astype(np.int64)
    keep = (k >= 0) & (k < n) & (r2 <= range_max)
    k, r2 = k[keep], r2[keep]
    out_r = np.full(n, range_max)
    out_v = np.zeros(n, dtype=bool)
    out_i = np.zeros(n) if inten is not None else None
    if k.size:
        order = np.lexsort((r2, k))  # by beam, nearest first
        ks = k[order]
        first = np.ones(ks.size, dtype=bool)
        first[1:] = ks[1:] != ks[:-1]
        sel = order[first]
        out_r[k[sel]] = r2[sel]
        out_v[k[sel]] = True
        if inten is not None and out_i is not None:
            out_i[k[sel]] = inten[valid][keep][sel]
    return Scan(stamp, a0, inc, out_r, out_v, range_max, range_min, out_i)


def decode_frame(
    raw: bytes,
    dialect: Dialect,
    mount: MountPose = MountPose(),
    stamp: float = 0.0,
    range_min: float = 0.05,
    range_max: float = 20.0,
    received_at: Optional[float] = None,
) -> ScanFrame:
    """Decode one framed LMDscandata telegram into a :class:`ScanFrame` (for replay and the client)."""
    d = decode_scandata(raw, dialect)
    scan = to_scan(d, mount, stamp, range_min, range_max)
    return ScanFrame(
        scan=scan,
        raw=bytes(raw),
        scan_counter=d.scan_counter,
        telegram_counter=d.telegram_counter,
        device_time_us=d.time_since_startup_us,
        frequency_hz=d.frequency_hz,
        received_at=stamp if received_at is None else received_at,
        data=d,
    )
