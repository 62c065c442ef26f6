"""Scan sources for the mock LMS111: callables ``(t_s) -> ranges_m`` in SICK beam order.

Beam 0 is at SICK -45 deg (robot -135 deg, behind on the right), the last one at 225 deg;
NaN or non-positive ranges mean "no return". The mock resamples a source's beams to its
current resolution, so a source may use either 541 or 1081 beams.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

ScanSource = Callable[[float], np.ndarray]

FOV_START_DEG = -45.0
FOV_STOP_DEG = 225.0


def sick_angles(count: int) -> np.ndarray:
    """Beam angles (rad, SICK frame: 90 deg = straight ahead) of a full 270 deg scan."""
    return np.deg2rad(np.linspace(FOV_START_DEG, FOV_STOP_DEG, count))


def fixed_profile(ranges_m: Sequence[float] | np.ndarray) -> ScanSource:
    """The same ranges (m) at every instant."""
    r = np.array(ranges_m, dtype=np.float64)

    def source(t_s: float) -> np.ndarray:
        return r

    return source


def room_profile(left: float = 2.0, right: float = 2.0, front: float = 5.0, back: float = 1.5,
                 count: int = 1081) -> ScanSource:
    """A sensor inside a rectangular room: walls ``left/right/front/back`` metres away (robot frame)."""
    a = sick_angles(count) - np.pi / 2  # robot frame
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 1e-12, front / c, np.where(c < -1e-12, -back / c, np.inf))
        ty = np.where(s > 1e-12, left / s, np.where(s < -1e-12, -right / s, np.inf))
    r = np.minimum(tx, ty)
    return fixed_profile(r)


def replay_capture(telegrams: Iterable[bytes | str | Path], dialect: str | None = None,
                   frequency_hz: float = 50.0) -> ScanSource:
    """Cycle through recorded LMDscandata telegrams (bytes, or files: ``.bin`` CoLa B frames,
    ``.txt`` CoLa A bodies), one per scan period."""
    from agv_runtime.drivers.lms111.scandata import NO_RETURN_BELOW, decode_scandata

    profiles: list[np.ndarray] = []
    for item in telegrams:
        d = dialect
        if isinstance(item, (str, Path)):
            p = Path(item)
            raw = p.read_bytes()
            if d is None:
                d = "cola-b" if p.suffix == ".bin" else "cola-a"
            if d == "cola-a":
                raw = raw.strip(b"\r\n")
        else:
            raw = bytes(item)
            if d is None:
                d = "cola-b" if raw[:4] == b"\x02\x02\x02\x02" else "cola-a"
        scan = decode_scandata(raw, d)
        ch = scan.channel("DIST1")
        if ch is None:
            raise ValueError(f"replay_capture: telegram {len(profiles)} has no DIST1 channel")
        r = ch.data.astype(np.float64) * ch.scale * 0.001 + ch.offset
        profiles.append(np.where(ch.data >= NO_RETURN_BELOW, r, np.nan))
    if not profiles:
        raise ValueError("replay_capture needs at least one telegram")

    def source(t_s: float) -> np.ndarray:
        return profiles[int(t_s * frequency_hz) % len(profiles)]

    return source


def resample(ranges: np.ndarray, count: int) -> np.ndarray:
    """Nearest-beam resampling of a full-field scan to ``count`` beams."""
    ranges = np.asarray(ranges, dtype=np.float64)
    if ranges.size == count:
        return ranges
    if ranges.size == 0:
        return np.full(count, np.nan)
    idx = np.rint(np.linspace(0, ranges.size - 1, count)).astype(np.int64)
    return ranges[idx]
