"""Bands of people who walk along the path, and the lane that keeps out of them (robust profile).

A person who walks along the robot's path (toward it or the same way) keeps to a line: their
band is the lateral interval that line and their body cover (m, + = left, across the path's
course; :class:`~agv_runtime.planning.robust.RobustLayer` measures it from the free space's
centre line, so a replan that jogs the path does not move it). The lane
the robot takes to let them pass is judged against these bands only, never against where a
constant-velocity prediction puts them at the robot's arrival: a track's sideways velocity is
cluster noise of a few tenths of a m/s, and carried over the seconds to a lane point it flips
the best lane from one side to the other between two periods.

Bands are remembered for ``planner.motion.lane_memory`` s after their walker was last seen: a
person who walked past the robot is behind it, out of the scanner's view, and may turn and
overtake it on the same line.

Deterministic: the time is passed in; no clock, no I/O. Frames: map frame (metres, REP-103).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# s: a walker is sampled into the memory at most this often (their walkway already spans seconds).
SAMPLE_PERIOD = 0.5
# m: a remembered sample counts for the path ahead within this distance of it along the path,
# plus how far its walker can have walked since (speed x age), at most BAND_REACH_MAX.
BAND_REACH_MIN = 2.0
BAND_REACH_MAX = 15.0
# m: a sample farther than this beside the path is in another aisle or a room: no band here.
BAND_LATERAL_MAX = 2.0
# Where the path turns by more than CORNER_ANGLE (rad) within CORNER_REACH (m), along it or
# across it is no longer one thing: a person crossing the next aisle walks "along" the path
# before the corner. Samples there make no band.
CORNER_ANGLE = math.radians(30.0)
CORNER_REACH = 1.5
# m: a lane beyond a walker's line is taken only when the robot's side leaves less than the
# lane clearance by this much (crossing in front of them is the larger risk).
CROSS_SLACK = 0.15
# m: the default spacing of the path points given to WalkerBands.bands (the planner's lane check step)
LANE_SPACING = 0.2
# m: a track without a walkway (just confirmed) gets this much on its radius for its wobble.
TRACK_WOBBLE = 0.05


@dataclass(frozen=True)
class LaneChoice:
    """A lane decision: the offset (m, + left), whether it keeps clear of every band (else it
    is the lane with the most room), and the room it leaves (m, robot radius not deducted;
    inf without bands)."""

    offset: float
    clear: bool
    room: float


class WalkerBands:
    """The memory of people seen walking along the path: samples (t, x, y, reach, speed) of
    their place and walkway ends, ``reach`` = person radius + walkway half-width (m)."""

    def __init__(self, memory_s: float):
        self.memory_s = float(memory_s)
        self._samples = np.zeros((0, 5), dtype=np.float64)
        self._last_t = -math.inf

    def __len__(self) -> int:
        return int(self._samples.shape[0])

    def clear(self) -> None:
        self._samples = np.zeros((0, 5), dtype=np.float64)
        self._last_t = -math.inf

    def remember(self, along: np.ndarray, t: float) -> None:
        """Add the rows (K, 11) of people who walk along the path (see ``Perception.people``)
        seen at time ``t`` (s); forget samples older than the memory."""
        keep = self._samples[:, 0] >= t - self.memory_s if self._samples.shape[0] else None
        if keep is not None and not keep.all():
            self._samples = self._samples[keep]
        if along.shape[0] == 0 or t - self._last_t < SAMPLE_PERIOD - 1e-9:
            return
        self._last_t = t
        speed = np.maximum(np.hypot(along[:, 2], along[:, 3]), along[:, 10])
        walk = along[:, 10] > 0.0
        reach = along[:, 4] + np.where(walk, along[:, 9], TRACK_WOBBLE)
        rows = [np.column_stack([np.full(along.shape[0], t), along[:, 0], along[:, 1], reach, speed])]
        if walk.any():
            w = along[walk]
            for c in (5, 7):  # the walkway's two ends: where the person walked in the last seconds
                rows.append(np.column_stack([np.full(w.shape[0], t), w[:, c], w[:, c + 1], reach[walk], speed[walk]]))
        self._samples = np.vstack([self._samples, *rows])

    def bands(self, base: np.ndarray, normals: np.ndarray, t: float, centre: np.ndarray | None = None,
              corner: np.ndarray | None = None) -> np.ndarray:
        """(B, 2) bands [lateral offset, reach] (m) that matter to the path ``base`` (N, 2) ahead
        of the robot (``normals``: its unit left normals): samples beside it, or before or
        beyond it by no more than their walker can have walked since. ``centre`` (N,): offsets
        are taken from these offsets of the path points (the free space's centre line).
        ``corner`` (N,): :func:`near_corner` of the points, whose samples make no band (None:
        worked out here, for points LANE_SPACING apart)."""
        s = self._samples
        if s.shape[0] == 0 or base.shape[0] < 2:
            return np.zeros((0, 2), dtype=np.float64)
        live = s[:, 0] >= t - self.memory_s
        s = s[live]
        if s.shape[0] == 0:
            return np.zeros((0, 2), dtype=np.float64)
        d2 = (s[:, 1, None] - base[None, :, 0]) ** 2 + (s[:, 2, None] - base[None, :, 1]) ** 2
        k = np.argmin(d2, axis=1)
        rel = s[:, 1:3] - base[k]
        off = (rel * normals[k]).sum(axis=1)
        if centre is not None:
            off = off - centre[k]
        tangents = np.stack([normals[:, 1], -normals[:, 0]], axis=1)  # normal turned right
        along = (rel * tangents[k]).sum(axis=1)
        # How far before the first or beyond the last path point the sample lies (0 beside it).
        outside = np.where(k == 0, np.maximum(-along, 0.0),
                           np.where(k == base.shape[0] - 1, np.maximum(along, 0.0), 0.0))
        reach_along = np.minimum(BAND_REACH_MIN + s[:, 4] * (t - s[:, 0]), BAND_REACH_MAX)
        if corner is None:
            corner = near_corner(normals, LANE_SPACING)
        hit = (outside <= reach_along) & (np.abs(off) <= BAND_LATERAL_MAX) & ~corner[k]
        out: np.ndarray = np.column_stack([off[hit], s[hit, 3]])
        return out


def choose_band_lane(offsets: np.ndarray, static_ok: np.ndarray, bands: np.ndarray, current: float,
                     robot_offset: float, need: float, hysteresis: float) -> LaneChoice:
    """The lane among ``offsets`` (m, + left; ``static_ok``: each keeps clear of the map and
    the memory) for the bands (B, 2) [offset, reach]: a lane is clear when it leaves ``need``
    (m: robot radius + lane clearance) between the robot's centre line and every band.

    The current lane is kept while it is clear (one decision per encounter: the robot does
    not swing across a walker's line as they come closer). Else a clear lane on the robot's
    side of every walker's line (``robot_offset``: where the robot is now), the nearest; a
    clear lane beyond a line only when the robot's side leaves less than ``need`` -
    CROSS_SLACK, as the robot would cross in front of that walker to reach it. With no clear
    lane, the one with the most room (on the robot's side first), replacing the current only
    when it is ``hysteresis`` m roomier: the robot stands at the wall and lets them pass."""
    if bands.shape[0] == 0:
        return LaneChoice(0.0, True, math.inf)
    room = (np.abs(offsets[:, None] - bands[None, :, 0]) - bands[None, :, 1]).min(axis=1)
    lo, hi = np.minimum(offsets, robot_offset), np.maximum(offsets, robot_offset)
    crosses = ((bands[None, :, 0] > lo[:, None]) & (bands[None, :, 0] < hi[:, None])).any(axis=1)
    ok = static_ok & (room >= need)
    side = static_ok & ~crosses
    i_cur = int(np.argmin(np.abs(offsets - current)))
    cur_valid = abs(float(offsets[i_cur]) - current) < 1e-6 and bool(static_ok[i_cur])
    if cur_valid and ok[i_cur] and current != 0.0:
        return LaneChoice(current, True, float(room[i_cur]))

    def nearest(mask: np.ndarray) -> LaneChoice:
        idx = np.flatnonzero(mask)
        key = np.abs(offsets[idx] - robot_offset) - 1e-3 * np.minimum(room[idx], 1.0)
        j = int(idx[int(np.argmin(key))])
        return LaneChoice(float(offsets[j]), True, float(room[j]))

    if (ok & side).any():
        return nearest(ok & side)
    side_room = float(room[side].max()) if side.any() else -math.inf
    if ok.any() and side_room < need - CROSS_SLACK:
        return nearest(ok)
    allowed = side if side.any() else static_ok
    if not allowed.any():
        return LaneChoice(0.0, False, float(room.max()) if room.size else -math.inf)
    masked = np.where(allowed, room, -math.inf)
    j = int(np.argmax(masked))
    if cur_valid and allowed[i_cur] and masked[j] < masked[i_cur] + hysteresis:
        return LaneChoice(current, False, float(room[i_cur]))
    return LaneChoice(float(offsets[j]), False, float(room[j]))


def near_corner(normals: np.ndarray, spacing: float) -> np.ndarray:
    """(N,) bool: the path (left ``normals`` of its points, ``spacing`` m apart) turns by more
    than CORNER_ANGLE within CORNER_REACH of the point, either way along it."""
    heading = np.unwrap(np.arctan2(-normals[:, 0], normals[:, 1]))
    n = heading.shape[0]
    w = max(1, int(round(CORNER_REACH / spacing)))
    out = np.zeros(n, dtype=bool)
    for d in range(1, w + 1):
        turn = np.abs(heading[d:] - heading[:-d]) > CORNER_ANGLE
        out[d:] |= turn
        out[:-d] |= turn
    return out
