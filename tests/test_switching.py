"""Key-point switching (paper §4), steps 2-4, with hand-placed paths and window distances."""

from __future__ import annotations

import math

import numpy as np

from agv_runtime.planning.switching import DISTANCE, KEEP, KEY_POINT, PATH_NODE, switch_subgoal, visible

DEG = math.pi / 180.0
AMIN = -135 * DEG  # 271 beams at 1 deg: -135..135 deg
N = 271


def polyline(corners, step=0.1):
    """Path nodes every ``step`` m along the corners, and the node index of each corner."""
    nodes = [np.asarray(corners[0], float)]
    idx = [0]
    for a, b in zip(corners[:-1], corners[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = int(round(np.hypot(*(b - a)) / step))
        for k in range(1, n + 1):
            nodes.append(a + (b - a) * k / n)
        idx.append(len(nodes) - 1)
    path = np.array(nodes)
    kpi = np.array(idx)
    return path, kpi, path[kpi]


# S (0,0) -> KP1 (4,0) -> KP2 (4,3) -> G (8,3)
PATH, KPI, KP = polyline([(0, 0), (4, 0), (4, 3), (8, 3)])


def sw(index, x, y, theta, dw, rg_min=0.5):
    dw = np.full(N, dw) if np.isscalar(dw) else dw
    return switch_subgoal(index, KP, KPI, PATH, x, y, theta, dw, AMIN, DEG, rg_min)


def test_visibility_is_fov_and_distance_below_dw():
    dw = np.full(N, 2.0)
    pts = np.array([[1.9, 0.0], [2.1, 0.0], [-1.0, 0.0], [0.0, 1.5], [-1.0, -1.0]])
    # ahead inside, ahead beyond dw, behind (180 deg, outside +-135), left (90 deg), 225 deg = -135 deg edge
    assert visible(pts, 0.0, 0.0, 0.0, dw, AMIN, DEG).tolist() == [True, False, False, True, True]
    dw[135 + 90] = 1.0  # the beam at +90 deg is blocked at 1 m
    assert visible(pts, 0.0, 0.0, 0.0, dw, AMIN, DEG).tolist() == [True, False, False, False, True]


def test_step2_switch_within_rg_min():
    # KP1 is 0.4 m ahead (< 0.5); nothing else in sight (dw = 0.2): go to KP2.
    r = sw(1, 3.6, 0.0, 0.0, 0.2)
    assert (r.index, r.reason) == (2, DISTANCE)
    # 0.6 m away: keep.
    assert sw(1, 3.4, 0.0, 0.0, 0.2) == type(r)(1, KEEP)
    # Every key point nearer than rg_min is skipped in one period; the goal is the end.
    path, kpi, kp = polyline([(0, 0), (1, 0), (1.2, 0), (1.3, 0), (3, 0)])
    r = switch_subgoal(1, kp, kpi, path, 1.1, 0.0, 0.0, np.full(N, 0.05), AMIN, DEG, 0.5)
    assert (r.index, r.reason) == (4, DISTANCE)
    r = switch_subgoal(1, kp, kpi, path, 1.1, 0.0, 0.0, np.full(N, 0.05), AMIN, DEG, 2.5)
    assert r.index == 4


def test_step3_path_node_before_next_key_point_in_sight():
    # From (1, 0) facing +x: KP1 is 3.0 m ahead; the first node after it, (4, 0.1), is 3.0017 m.
    r = sw(1, 1.0, 0.0, 0.0, 3.05)
    assert (r.index, r.reason) == (2, PATH_NODE)
    # A slightly smaller window sees neither KP1 nor any node after it: keep.
    assert sw(1, 1.0, 0.0, 0.0, 2.99).index == 1
    # Seeing KP1 itself is not enough: dw 3.001 sees KP1 (3.0) but not (4, 0.1) at 3.0017.
    assert sw(1, 1.0, 0.0, 0.0, 3.001).index == 1


def test_step4_farthest_later_key_point_in_sight():
    # From (1, 0): KP2 (4, 3) is 4.243 m at +45 deg; G (8, 3) is 7.616 m at +23.2 deg. The
    # first node after KP2, (4.1, 3), is 4.314 m: with dw 4.25 only KP2 is in sight.
    r = sw(1, 1.0, 0.0, 0.0, 4.25)
    assert (r.index, r.reason) == (2, KEY_POINT)
    # A long window sees G too: the farthest visible key point wins.
    r = sw(1, 1.0, 0.0, 0.0, 10.0)
    assert (r.index, r.reason) == (3, KEY_POINT)
    # G blocked on its beam (+23 deg) by an obstacle at 5 m: KP2, then step 3 sees (4.1, 3).
    dw = np.full(N, 10.0)
    dw[135 + 23] = 5.0
    r = sw(1, 1.0, 0.0, 0.0, dw)
    assert (r.index, r.reason) == (3, PATH_NODE)
    # A key point behind the robot (outside the field of view) is never in sight.
    r = sw(1, 9.0, 3.0, 0.0, 100.0)
    assert r.index == 1


def test_index_never_decreases_and_stops_at_goal():
    assert sw(3, 0.0, 0.0, 0.0, 100.0).index == 3
    assert sw(2, 0.0, 0.0, 0.0, 0.01).index == 2
    # A single-key-point plan (start == goal).
    kp = np.array([[1.0, 1.0]])
    r = switch_subgoal(0, kp, np.array([0]), kp, 0.0, 0.0, 0.0, np.full(N, 5.0), AMIN, DEG, 0.5)
    assert r.index == 0


def test_step3_waits_while_the_next_key_point_is_not_reachable_in_a_straight_line():
    # As in the step-3 case above, but the caller's straight-line test says KP2 lies behind a
    # wall (the robot is not on the KP1 -> KP2 segment): keep KP1, do not head for KP2.
    asked = []

    def blocked(k):
        asked.append(k)
        return False

    dw = np.full(N, 3.05)
    r = switch_subgoal(1, KP, KPI, PATH, 1.0, 0.0, 0.0, dw, AMIN, DEG, 0.5, blocked)
    assert (r.index, r.reason) == (1, KEEP) and asked == [2]
    r = switch_subgoal(1, KP, KPI, PATH, 1.0, 0.0, 0.0, dw, AMIN, DEG, 0.5, lambda k: True)
    assert (r.index, r.reason) == (2, PATH_NODE)
