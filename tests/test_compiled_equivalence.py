"""The compiled per-period helpers give the numpy forms' results to the bit.

Replay reproduces every command bit for bit, so a helper moved from numpy into numba must keep
the arithmetic (and numpy's tie rules). Each test compares a helper against the numpy form it
replaced (kept here as the reference) on random inputs, byte for byte.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from agv_runtime.planning.adaptive_window import _free_ahead
from agv_runtime.planning.clearance import corridor_free_distance, near_field_blocked
from agv_runtime.planning.motion import _people_frame
from agv_runtime.planning.obstacle_memory import points_within
from agv_runtime.planning.robust import _any_within
from agv_runtime.planning.window import travelable_runs, widen_obstacles
from agv_runtime.types import Pose2D


def _widen_ref(dw: np.ndarray, r_win: float, r_rob: float, inc: float) -> np.ndarray:
    n = dw.size
    out = dw.copy()
    if n < 2:
        return out
    obst = dw < r_win
    up = np.flatnonzero(obst[:-1] & ~obst[1:])
    down = np.flatnonzero(~obst[:-1] & obst[1:]) + 1
    if up.size == 0 and down.size == 0:
        return out
    j = np.concatenate([up, down])
    direction = np.concatenate([np.ones(up.size, np.int64), -np.ones(down.size, np.int64)])
    dj = dw[j]
    count = np.minimum(np.floor(np.arctan2(r_rob, dj) / inc + 1e-9).astype(np.int64), n)
    offsets = np.arange(int(count.max()) + 1, dtype=np.int64)
    idx = j[:, None] + direction[:, None] * offsets[None, :]
    keep = (offsets[None, :] <= count[:, None]) & (idx >= 0) & (idx < n)
    np.minimum.at(out, idx[keep], np.broadcast_to(dj[:, None], idx.shape)[keep])
    return out


def _runs_ref(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edges = np.diff(np.concatenate(([0], free.view(np.int8), [0])))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1


def _near_ref(ranges: np.ndarray, valid: np.ndarray, inc: float, radius: float, near_range: float) -> np.ndarray:
    n = ranges.size
    near = np.flatnonzero(valid & (ranges < near_range))
    if near.size == 0:
        return np.zeros(n, dtype=bool)
    half = np.arcsin(np.minimum(radius / np.maximum(ranges[near], 1e-9), 1.0))
    width = np.floor(half / inc + 1e-9).astype(np.int64)
    diff = np.zeros(n + 1, dtype=np.int64)
    np.add.at(diff, np.maximum(near - width, 0), 1)
    np.add.at(diff, np.minimum(near + width, n - 1) + 1, -1)
    return np.cumsum(diff[:n]) > 0


def test_window_helpers_match_numpy_bitwise() -> None:
    rng = np.random.default_rng(5)
    for _ in range(400):
        n = int(rng.choice([1, 2, 7, 181, 541]))
        r_win = float(rng.uniform(0.5, 4.0))
        ranges = np.where(rng.random(n) < 0.6, 8.0, rng.uniform(0.0, 6.0, n))
        if rng.random() < 0.3:  # grid-like distances: ties between edges and their neighbours
            ranges = np.round(ranges / 0.05) * 0.05
        dw = np.minimum(ranges, r_win)
        r_rob, inc = float(rng.uniform(0.0, 0.5)), float(rng.choice([math.radians(0.5), math.radians(0.25)]))
        assert widen_obstacles(dw, r_win, r_rob, inc).tobytes() == _widen_ref(dw, r_win, r_rob, inc).tobytes()
        free = dw == r_win
        for got, ref in zip(travelable_runs(free), _runs_ref(free)):
            assert got.dtype == ref.dtype and got.tobytes() == ref.tobytes()
        valid = rng.random(n) < 0.9
        near_range = float(rng.uniform(0.2, 2.0))
        assert (near_field_blocked(ranges, valid, inc, r_rob, near_range).tobytes()
                == _near_ref(ranges, valid, inc, r_rob, near_range).tobytes())


def test_free_ahead_matches_corridor_free_distance() -> None:
    rng = np.random.default_rng(3)
    angles = np.linspace(-2.35, 2.35, 541)
    for _ in range(300):
        ranges = rng.uniform(0.0, 5.0, 541)
        valid = rng.random(541) < 0.9
        radius = float(rng.uniform(0.1, 0.6))
        ok = valid & (ranges >= 0.05)
        ref = corridor_free_distance(ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok]), radius)
        got = _free_ahead(ranges, valid, angles, 0.05, radius)
        assert got == ref or (math.isinf(got) and math.isinf(ref))


def test_any_within_is_the_tree_query_strict_bound() -> None:
    # Exactly on the bound is not within (cKDTree's distance_upper_bound is strict).
    a = np.array([[0.0, 0.0]])
    assert not _any_within(np.array([[3.0, 4.0]]), a, 5.0)
    assert _any_within(np.array([[3.0, 4.0]]), a, math.nextafter(5.0, 6.0))
    rng = np.random.default_rng(7)
    for _ in range(300):
        pts = np.round(rng.uniform(-4, 4, (int(rng.integers(1, 200)), 2)) / 0.05) * 0.05 + 0.025
        ahead = np.cumsum(rng.normal(0, 0.05, (int(rng.integers(1, 120)), 2)), axis=0)
        radius = float(rng.choice([0.25, 0.3, rng.uniform(0.05, 1.0)]))
        d, _ = cKDTree(pts).query(ahead, distance_upper_bound=radius)
        assert _any_within(pts, ahead, radius) == bool(np.isfinite(d).any())


def test_points_within_matches_the_mask() -> None:
    rng = np.random.default_rng(11)
    for _ in range(200):
        pts = np.round(rng.uniform(-5, 5, (int(rng.integers(0, 300)), 2)) / 0.05) * 0.05
        x, y, r = float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), float(rng.uniform(0.1, 4.0))
        ref = pts[(pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2 <= r * r]
        assert points_within(pts, x, y, r).tobytes() == ref.tobytes()


def _people_ref(rows: np.ndarray, pose: Pose2D) -> np.ndarray:
    c, sn = math.cos(pose.theta), math.sin(pose.theta)

    def to_robot(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = xy[:, 0] - pose.x, xy[:, 1] - pose.y
        return c * dx + sn * dy, -sn * dx + c * dy

    ppl = np.zeros((rows.shape[0], 14))
    qx, qy = to_robot(rows[:, :2])
    ppl[:, 0], ppl[:, 1] = qx, qy
    ppl[:, 2] = c * rows[:, 2] + sn * rows[:, 3]
    ppl[:, 3] = -sn * rows[:, 2] + c * rows[:, 3]
    ppl[:, 4] = rows[:, 4]
    walk = rows[:, 10] > 0.0
    if walk.any():
        ax, ay = to_robot(rows[:, 5:7])
        bx, by = to_robot(rows[:, 7:9])
        length = np.hypot(bx - ax, by - ay)
        ok_len = walk & (length > 1e-6)
        safe = np.where(ok_len, length, 1.0)
        ux, uy = (bx - ax) / safe, (by - ay) / safe
        ppl[:, 5], ppl[:, 6], ppl[:, 7], ppl[:, 8] = ax, ay, ux, uy
        ppl[:, 9], ppl[:, 10], ppl[:, 11] = length, np.clip((qx - ax) * ux + (qy - ay) * uy, 0.0, length), rows[:, 9]
        ppl[:, 12] = np.where(ok_len, rows[:, 10], 0.0)
        along = ppl[:, 2] * ux + ppl[:, 3] * uy
        ppl[:, 13] = np.where(np.abs(along) >= 0.2, np.sign(along), 0.0)
    return ppl


def test_people_frame_matches_numpy_bitwise() -> None:
    rng = np.random.default_rng(9)
    for _ in range(500):
        j = int(rng.integers(1, 6))
        rows = np.zeros((j, 11))
        rows[:, :2] = rng.uniform(-5, 5, (j, 2))
        rows[:, 2:4] = rng.uniform(-1.5, 1.5, (j, 2))
        rows[:, 4], rows[:, 9] = 0.3, 0.4
        rows[:, 5:9] = rng.uniform(-5, 5, (j, 4))
        rows[:, 10] = np.where(rng.random(j) < 0.5, rng.uniform(0, 1.5, j), 0.0)
        if rng.random() < 0.3:
            rows[:, 0:2] = rows[:, 5:7]  # standing at the walkway's start: the clip's -0.0 case
        pose = Pose2D(*rng.uniform(-3, 3, 2), rng.uniform(-3.2, 3.2))
        got = _people_frame(rows, pose, math.cos(pose.theta), math.sin(pose.theta))
        assert got.tobytes() == _people_ref(rows, pose).tobytes()


def test_scalar_clip_follows_numpy_scalar_rules() -> None:
    from agv_runtime.planning.motion import _clip

    values = [-0.0, 0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 0.5, 2.0, 1e-300, -1e-300]
    bounds = [(0.0, 1.0), (-1.0, 1.0), (0.0, 0.0), (0.0, math.inf), (-0.0, 0.0), (0.0, -0.0)]
    for v in values:
        for lo, hi in bounds:
            assert np.float64(_clip(v, lo, hi)).tobytes() == np.float64(np.clip(v, lo, hi)).tobytes()
