"""Key path points (paper §2): eq. 5-7 cells worked by hand, the greedy rule, the safety property."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.planning.global_planner import GlobalPlanner, PlanningError
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.keypoints import extract_key_points, segment_cells, segment_is_safe


def cells(o, n):
    return [tuple(c) for c in segment_cells(o[0], o[1], n[0], n[1]).tolist()]


# Worked by hand from eq. 5-7 (x_i = O.x + sign(dx) i, y_i = O.y + sign(dy) floor(dy' i + 0.5)).
@pytest.mark.parametrize("o, n, expected", [
    # |dx| >= |dy|, dy' = 2/5: floor(0.9)=0, floor(1.3)=1, floor(1.7)=1, floor(2.1)=2
    ((0, 0), (5, 2), [(1, 0), (2, 1), (3, 1), (4, 2)]),
    ((0, 0), (-5, 2), [(-1, 0), (-2, 1), (-3, 1), (-4, 2)]),
    ((0, 0), (5, -2), [(1, 0), (2, -1), (3, -1), (4, -2)]),
    ((10, 10), (5, 8), [(9, 10), (8, 9), (7, 9), (6, 8)]),
    # |dx| < |dy|, dx' = 2/5 (the other octant case), all four sign combinations
    ((0, 0), (2, 5), [(0, 1), (1, 2), (1, 3), (2, 4)]),
    ((0, 0), (-2, 5), [(0, 1), (-1, 2), (-1, 3), (-2, 4)]),
    ((0, 0), (2, -5), [(0, -1), (1, -2), (1, -3), (2, -4)]),
    ((3, 7), (1, 2), [(3, 6), (2, 5), (2, 4), (1, 3)]),
    # exact halves round up: dy' = 1/2 -> floor(1.0)=1, floor(1.5)=1, floor(2.0)=2
    ((0, 0), (4, 2), [(1, 1), (2, 1), (3, 2)]),
    ((0, 0), (-4, -2), [(-1, -1), (-2, -1), (-3, -2)]),
    # dy' = 1/6: floor(0.667)=0, floor(0.833)=0, floor(1.0)=1, floor(1.167)=1, floor(1.333)=1
    ((0, 0), (6, 1), [(1, 0), (2, 0), (3, 1), (4, 1), (5, 1)]),
    # diagonal (|dx| = |dy| takes the first case), straight lines
    ((0, 0), (3, 3), [(1, 1), (2, 2)]),
    ((0, 0), (-3, 3), [(-1, 1), (-2, 2)]),
    ((2, 2), (6, 2), [(3, 2), (4, 2), (5, 2)]),
    ((2, 2), (2, -1), [(2, 1), (2, 0)]),
    # neighbours and O == N: no cells strictly between
    ((0, 0), (1, 0), []),
    ((0, 0), (1, 1), []),
    ((4, 4), (4, 4), []),
])
def test_segment_cells_by_hand(o, n, expected):
    assert cells(o, n) == expected


def _eq57_fraction(o, n):
    """Eq. 5-7 in exact rational arithmetic: an independent oracle."""
    o, n = (int(o[0]), int(o[1])), (int(n[0]), int(n[1]))
    dx, dy = n[0] - o[0], n[1] - o[1]
    sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
    out = []
    if abs(dx) >= abs(dy):
        for i in range(1, abs(dx)):
            out.append((o[0] + sx * i, o[1] + sy * math.floor(Fraction(abs(dy), abs(dx)) * i + Fraction(1, 2))))
    else:
        for i in range(1, abs(dy)):
            out.append((o[0] + sx * math.floor(Fraction(abs(dx), abs(dy)) * i + Fraction(1, 2)), o[1] + sy * i))
    return out


@settings(max_examples=300, deadline=None)
@given(st.integers(-40, 40), st.integers(-40, 40), st.integers(-40, 40), st.integers(-40, 40))
def test_segment_cells_match_exact_rational_eq57(ox, oy, nx, ny):
    assert cells((ox, oy), (nx, ny)) == _eq57_fraction((ox, oy), (nx, ny))


def test_segment_test_ignores_end_points_and_fails_on_risk_or_obstacle():
    risk = np.zeros((5, 10))
    risk[2, 0] = np.inf  # end points are not tested
    risk[2, 9] = np.inf
    assert segment_is_safe(risk, 0, 2, 9, 2, 0.1)
    risk[2, 5] = 0.1  # R >= eps fails
    assert not segment_is_safe(risk, 0, 2, 9, 2, 0.1)
    risk[2, 5] = 0.0999
    assert segment_is_safe(risk, 0, 2, 9, 2, 0.1)
    risk[2, 5] = np.inf
    assert not segment_is_safe(risk, 0, 2, 9, 2, 0.1)


def test_straight_safe_path_has_only_start_and_goal():
    path = np.array([[i, 3] for i in range(10)])
    assert extract_key_points(path, np.zeros((6, 12)), 0.05).tolist() == [0, 9]


def test_corner_blocked_by_an_obstacle_becomes_a_key_point():
    # L-shaped path (0,0) -> (6,0) -> (6,6); an obstacle inside the corner blocks the shortcut.
    path = np.array([[i, 0] for i in range(7)] + [[6, j] for j in range(1, 7)])
    risk = np.zeros((8, 8))
    risk[1:6, 1:6] = np.inf
    keys = extract_key_points(path, risk, 0.05).tolist()
    assert keys[0] == 0 and keys[-1] == len(path) - 1
    assert path[keys[1]].tolist() == [6, 0]
    assert keys == [0, 6, 12]


def test_short_paths():
    assert extract_key_points(np.array([[2, 2]]), np.zeros((4, 4)), 0.05).tolist() == [0]
    assert extract_key_points(np.array([[2, 2], [2, 3]]), np.zeros((4, 4)), 0.05).tolist() == [0, 1]
    assert extract_key_points(np.array([[2, 1], [2, 2], [2, 3]]), np.zeros((4, 4)), 0.05).tolist() == [0, 2]


def test_decision_goal_segment_is_tested_too():
    # O -> G fails, so M (the cell before G) is added before G.
    path = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1]])
    risk = np.zeros((3, 4))
    risk[1, 2] = 1.0  # cell (2, 1): only on the O->G segment (0,0)->(3,1), dy' = 1/3
    assert extract_key_points(path, risk, 0.5).tolist() == [0, 3, 4]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.02, 0.05, 0.2]), st.sampled_from(["accumulated", "paper"]))
def test_key_point_safety_and_greedy_properties_on_random_maps(seed, eps, mode):
    rng = np.random.default_rng(seed)
    occ = np.zeros((40, 50), dtype=np.int8)
    for _ in range(8):  # random boxes
        x, y = rng.integers(0, 45), rng.integers(0, 35)
        occ[y:y + rng.integers(1, 8), x:x + rng.integers(1, 8)] = 100
    cfg = GlobalPlannerConfig(risk_alpha=float(rng.uniform(0.5, 20)), key_point_eps=eps, risk_mode=mode)
    planner = GlobalPlanner(GridMap(occ, 0.1, 0.0, 0.0), 0.15, cfg)
    free = np.argwhere(~planner.risk_map.cspace)
    if len(free) < 2:
        return
    a, b = free[rng.integers(0, len(free), 2)]
    try:
        plan = planner.plan(((a[1] + 0.5) * 0.1, (a[0] + 0.5) * 0.1), ((b[1] + 0.5) * 0.1, (b[0] + 0.5) * 0.1))
    except PlanningError:
        return
    keys = plan.key_point_indices
    path = plan.path_cells
    risk = planner.risk_map.risk
    assert keys[0] == 0 and keys[-1] == len(path) - 1 and (np.diff(keys) > 0).all()
    np.testing.assert_array_equal(plan.key_points_xy, plan.path_xy[keys])
    for k0, k1 in zip(keys[:-1], keys[1:]):
        # [decision]: every consecutive pair is joined by a segment whose cells all have R < eps
        for x, y in _eq57_fraction(tuple(path[k0]), tuple(path[k1])):
            assert risk[y, x] < eps
        # greedy: the key point was added only because going one node further failed
        if k1 != len(path) - 1:
            assert not segment_is_safe(risk, *(int(v) for v in path[k0]), *(int(v) for v in path[k1 + 1]), eps)
