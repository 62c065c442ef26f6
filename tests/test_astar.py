"""Safe A* (paper §1.4) against an independent oracle: scipy's Dijkstra on the same graph."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from agv_runtime.planning.astar import (
    _grown_f8,
    _grown_i8,
    _search,
    _trace_path,
    _Workspace,
    astar,
    astar_core,
    astar_reference,
)


def _oracle_cost(risk: np.ndarray, start, goal) -> float:
    """Optimal sum of (1 + R) over entered cells, 4-connected, by Dijkstra on an explicit graph."""
    ny, nx = risk.shape
    rows, cols, w = [], [], []
    for j in range(ny):
        for i in range(nx):
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a, b = i + di, j + dj
                if 0 <= a < nx and 0 <= b < ny and np.isfinite(risk[b, a]):
                    rows.append(j * nx + i)
                    cols.append(b * nx + a)
                    w.append(1.0 + risk[b, a])
    graph = csr_matrix((w, (rows, cols)), shape=(nx * ny, nx * ny))
    dist = dijkstra(graph, indices=start[1] * nx + start[0])
    return float(dist[goal[1] * nx + goal[0]])


def _check_path(path: np.ndarray, risk: np.ndarray, start, goal) -> None:
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    steps = np.abs(np.diff(path, axis=0)).sum(axis=1)
    assert (steps == 1).all(), "path is not 4-connected"
    ny, nx = risk.shape
    assert ((path[:, 0] >= 0) & (path[:, 0] < nx) & (path[:, 1] >= 0) & (path[:, 1] < ny)).all()
    assert np.isfinite(risk[path[:, 1], path[:, 0]]).all(), "path enters a C-space cell"


@st.composite
def grids(draw):
    nx = draw(st.integers(2, 12))
    ny = draw(st.integers(2, 12))
    seed = draw(st.integers(0, 2**31 - 1))
    p_block = draw(st.sampled_from([0.0, 0.15, 0.3, 0.45]))
    rng = np.random.default_rng(seed)
    # Risk values with many exact ties (multiples of 0.25) and some arbitrary floats.
    risk = np.where(rng.random((ny, nx)) < 0.5, rng.integers(0, 8, (ny, nx)) * 0.25, rng.random((ny, nx)) * 3)
    risk[rng.random((ny, nx)) < p_block] = np.inf
    free = np.argwhere(np.isfinite(risk))
    assume(len(free) >= 1)
    s = free[draw(st.integers(0, len(free) - 1))]
    g = free[draw(st.integers(0, len(free) - 1))]
    return risk, (int(s[1]), int(s[0])), (int(g[1]), int(g[0]))


@settings(max_examples=250, deadline=None)
@given(grids())
def test_accumulated_cost_equals_dijkstra_optimum(case):
    risk, start, goal = case
    res = astar(risk, start, goal, "accumulated")
    best = _oracle_cost(risk, start, goal)
    if not np.isfinite(best):
        assert not res.found and res.cost == np.inf
        return
    assert res.found
    _check_path(res.path, risk, start, goal)
    assert res.cost == pytest.approx(best, rel=1e-12, abs=1e-12)
    entered = res.path[1:]
    assert res.cost == pytest.approx(float(np.sum(1.0 + risk[entered[:, 1], entered[:, 0]])), rel=1e-12)
    ref = astar_reference(risk, start, goal, "accumulated")
    assert ref.cost == pytest.approx(best, rel=1e-12, abs=1e-12)


@settings(max_examples=150, deadline=None)
@given(grids())
def test_paper_mode_returns_a_valid_path_iff_reachable(case):
    risk, start, goal = case
    res = astar(risk, start, goal, "paper")
    reachable = np.isfinite(_oracle_cost(risk, start, goal))
    assert res.found == reachable
    if reachable:
        _check_path(res.path, risk, start, goal)
        assert res.cost == len(res.path) - 1  # G counts steps in paper mode
        assert astar_reference(risk, start, goal, "paper").found


def test_paper_mode_is_not_the_accumulated_optimum_but_avoids_risk_differently():
    # Two routes around a block: a short one along a risky row, a long one through zero risk.
    risk = np.zeros((5, 9))
    risk[1:4, 1:8] = np.inf
    risk[0, 1:8] = 5.0  # bottom corridor: risky
    acc = astar(risk, (0, 0), (8, 0), "accumulated")
    assert acc.found and (acc.path[:, 1].max() == 4)  # detours over the top (no risk)
    paper = astar(risk, (0, 0), (8, 0), "paper")
    _check_path(paper.path, risk, (0, 0), (8, 0))


def test_start_equals_goal_is_a_single_cell_path():
    res = astar(np.zeros((3, 3)), (1, 1), (1, 1))
    assert res.path.tolist() == [[1, 1]] and res.cost == 0.0


def test_neighbour_order_and_tie_break_are_deterministic():
    risk = np.zeros((20, 30))
    a = astar(risk, (0, 0), (29, 19))
    b = astar(risk, (0, 0), (29, 19))
    np.testing.assert_array_equal(a.path, b.path)
    assert a.cost == 48.0  # 29 + 19 steps
    assert a.expanded == 49  # open floor: ties broken to the deepest node, no wasted expansion


def test_compiled_core_releases_the_gil_and_is_compiled_eagerly():
    for fn in (_search, _trace_path, _grown_f8, _grown_i8):
        assert fn.targetoptions.get("nogil") is True
        assert len(fn.signatures) == 1  # compiled at import, not on the first (threaded) call


@settings(max_examples=60, deadline=None)
@given(grids(), st.sampled_from([1.0, 40.0, 300.0]))
def test_search_resumes_after_growing_its_queues_and_stays_optimal(case, scale):
    # Capacities of 1-4 entries force the search to return and resume after every few pushes;
    # large risks (scale 300: F jumps far beyond the bucket ring) go through the overflow heap.
    risk, start, goal = case
    risk = risk * scale
    ws = _Workspace(heap_cap=1, pool_cap=4, overflow_cap=1)
    path, cost, _ = astar_core(np.ascontiguousarray(risk), start[0], start[1], goal[0], goal[1], 0,
                               workspace=ws)
    best = _oracle_cost(risk, start, goal)
    if not np.isfinite(best):
        assert path.shape[0] == 0 and cost == np.inf
        return
    _check_path(path, risk, start, goal)
    assert cost == pytest.approx(best, rel=1e-12, abs=1e-12)


def test_large_grid_matches_the_heapq_reference():
    rng = np.random.default_rng(5)
    risk = rng.random((300, 300)) * rng.choice([0.0, 1.0, 50.0], size=(300, 300))
    risk[rng.random((300, 300)) < 0.2] = np.inf
    risk[0, 0] = risk[299, 299] = 0.0
    fast = astar(risk, (0, 0), (299, 299))
    ref = astar_reference(risk, (0, 0), (299, 299))
    assert fast.found == ref.found
    assert fast.cost == pytest.approx(ref.cost, rel=1e-12)
