"""Walkways: where a tracked person has been walking, so the robot never waits in their way.

A constant-velocity prediction is blind where people turn: someone pacing across an aisle stands
still for a moment at each end, and walks back. People walk where they walked; a robot (and a
polite person) does not stop in a walkway. Each confirmed track keeps the positions it had over
the last ``memory`` seconds; once they span ``min_length`` metres, the track has a walkway: the
segment those positions cover along their principal axis, the half-width of their lateral
spread, and the fastest speed seen on it. The planner treats a walkway as the set the person can
reach: anywhere on the segment within (fastest speed x t) of where the person is now, in either
direction (see :mod:`agv_runtime.planning.motion`).

Pure and deterministic: fed the tracker's output per scan (map frame, m, s), no clock inside.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from agv_runtime.perception.tracker import Track

# Columns of a walkway row: the segment (x0, y0) -> (x1, y1) (m, map frame), the lateral
# half-width (m) of the walked band, the fastest speed seen on it (m/s).
WALKWAY_COLUMNS = 6
MAX_HALF_WIDTH = 0.3  # m: a wider spread is no line any more (a person wandering about)


@dataclass(frozen=True)
class Walkway:
    """The walkway of track ``track_id``: segment ``a`` -> ``b`` (m, map frame), ``half_width``
    (m) of the walked band about it, ``speed`` (m/s) the fastest seen on it."""

    track_id: int
    a: tuple[float, float]
    b: tuple[float, float]
    half_width: float
    speed: float

    def row(self) -> tuple[float, float, float, float, float, float]:
        return (self.a[0], self.a[1], self.b[0], self.b[1], self.half_width, self.speed)


class WalkwayMemory:
    """Per track id, the (t, x, y, speed) samples of the last ``memory`` s (one per scan)."""

    def __init__(self, memory: float = 8.0, min_length: float = 1.0, min_speed: float = 0.2):
        self.memory = float(memory)
        self.min_length = float(min_length)
        self.min_speed = float(min_speed)
        self._hist: dict[int, deque[tuple[float, float, float, float]]] = {}

    def reset(self) -> None:
        self._hist.clear()

    def update(self, tracks: Iterable[Track], stamp: float) -> None:
        """Add the confirmed tracks of one scan (stamped ``stamp``, s); forget tracks that are
        gone and samples older than ``memory``."""
        seen = set()
        for tr in tracks:
            if not tr.confirmed:
                continue
            seen.add(tr.id)
            h = self._hist.setdefault(tr.id, deque())
            h.append((float(tr.stamp), float(tr.x), float(tr.y), float(tr.speed)))
        for tid in list(self._hist):
            if tid not in seen:
                del self._hist[tid]
                continue
            h = self._hist[tid]
            while h and h[0][0] < stamp - self.memory:
                h.popleft()

    def walkway(self, track_id: int) -> Walkway | None:
        """The walkway of ``track_id`` (None: too short a history, too slow, or not a line)."""
        h = self._hist.get(track_id)
        if h is None or len(h) < 4:
            return None
        arr = np.asarray(h, dtype=np.float64)
        speed = float(arr[:, 3].max())
        if speed < self.min_speed:
            return None
        xy = arr[:, 1:3]
        c = xy.mean(axis=0)
        d = xy - c
        cov = d.T @ d / len(d)
        w, v = np.linalg.eigh(cov)
        axis = v[:, 1]  # eigenvector of the largest eigenvalue
        s = d @ axis
        lo, hi = float(s.min()), float(s.max())
        if hi - lo < self.min_length:
            return None
        lat = d @ np.array([-axis[1], axis[0]])
        half = float(np.abs(lat).max())
        if half > MAX_HALF_WIDTH:
            return None
        a = (float(c[0] + axis[0] * lo), float(c[1] + axis[1] * lo))
        b = (float(c[0] + axis[0] * hi), float(c[1] + axis[1] * hi))
        return Walkway(track_id, a, b, half, speed)


def no_walkway() -> tuple[float, ...]:
    """The row of a person without a walkway (speed 0: no reach set)."""
    return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
