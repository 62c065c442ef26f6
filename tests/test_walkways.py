"""Walkways: where tracked people have been walking (agv_runtime.perception.walkways)."""

from __future__ import annotations

import math

from agv_runtime.perception.tracker import Track
from agv_runtime.perception.walkways import WalkwayMemory


def track(tid, x, y, vx, vy, t, confirmed=True):
    return Track(tid, x, y, vx, vy, 0.25, True, confirmed, 1.0, 5, 0, t, 0.05, 0.1, (0.01, 0.0, 0.01))


def test_a_person_pacing_across_an_aisle_has_a_walkway_across_it_also_when_standing():
    mem = WalkwayMemory(memory=8.0, min_length=1.0)
    t = 0.0
    # Walk from y = 0 to y = 2 at 0.5 m/s, then stand at the end.
    for k in range(41):
        y = min(0.05 * k, 2.0)
        v = 0.5 if 0.05 * k < 2.0 else 0.0
        mem.update([track(7, 3.0, y, 0.0, v, t)], t)
        t += 0.1
    w = mem.walkway(7)
    assert w is not None
    ys = sorted((w.a[1], w.b[1]))
    assert abs(ys[0] - 0.0) < 0.06 and abs(ys[1] - 2.0) < 0.06
    assert abs(w.a[0] - 3.0) < 1e-6 and abs(w.b[0] - 3.0) < 1e-6
    assert w.half_width < 0.05 and math.isclose(w.speed, 0.5)


def test_no_walkway_for_standing_or_wandering_or_forgotten_tracks():
    mem = WalkwayMemory(memory=4.0, min_length=1.0)
    for k in range(30):  # 0.6 m of walking: too short
        mem.update([track(1, 0.02 * k, 0.0, 0.2, 0.0, 0.1 * k)], 0.1 * k)
    assert mem.walkway(1) is None
    mem.reset()
    for k in range(40):  # a zig-zag 1.2 m wide: no line
        mem.update([track(2, 0.05 * k, 1.2 * (k % 2), 0.5, 0.0, 0.1 * k)], 0.1 * k)
    assert mem.walkway(2) is None
    mem.reset()
    for k in range(40):
        mem.update([track(3, 0.05 * k, 0.0, 0.5, 0.0, 0.1 * k)], 0.1 * k)
    assert mem.walkway(3) is not None
    mem.update([], 4.1)  # the track is gone: so is its walkway
    assert mem.walkway(3) is None
    for k in range(40):  # tentative tracks are not remembered
        mem.update([track(4, 0.05 * k, 0.0, 0.5, 0.0, 0.1 * k, confirmed=False)], 0.1 * k)
    assert mem.walkway(4) is None
