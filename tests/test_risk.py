"""C-space and risk map (paper §1.2-1.3) against scipy's Euclidean distance transform."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.risk import build_risk_map, edt_squared


def _grid(obstacles: np.ndarray, res: float = 0.05, unknown: np.ndarray | None = None) -> GridMap:
    occ = np.where(obstacles, 100, 0).astype(np.int8)
    if unknown is not None:
        occ[unknown & ~obstacles] = -1
    return GridMap(occ, res, 0.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 30), st.integers(1, 30), st.floats(0.0, 0.6), st.integers(0, 2**31 - 1))
def test_edt_matches_scipy(ny, nx, p, seed):
    sites = np.random.default_rng(seed).random((ny, nx)) < p
    d2 = edt_squared(sites)
    if not sites.any():
        assert np.isinf(d2).all()
    else:
        ref = ndimage.distance_transform_edt(~sites) ** 2
        np.testing.assert_allclose(d2, ref, rtol=0, atol=1e-9)


def test_cspace_is_a_euclidean_disk_including_the_boundary():
    obs = np.zeros((21, 21), bool)
    obs[10, 10] = True
    rm = build_risk_map(_grid(obs), 0.25, GlobalPlannerConfig(), use_cache=False)  # 5 cells
    jj, ii = np.mgrid[0:21, 0:21]
    d2 = (ii - 10) ** 2 + (jj - 10) ** 2
    np.testing.assert_array_equal(rm.cspace, d2 <= 25)
    assert rm.cspace[10, 15] and rm.cspace[14, 13]  # distance exactly 5: (5, 0) and (3, 4)
    assert not rm.cspace[14, 14]  # (4, 4): 5.66 cells, a square dilation would take it


def test_radius_that_is_not_exact_in_floating_point_keeps_the_boundary_cells():
    obs = np.zeros((21, 21), bool)
    obs[10, 10] = True
    # 0.35 / 0.05 = 6.999999999999999 in floating point; the cell at exactly 7 cells is C-space.
    rm = build_risk_map(_grid(obs), 0.35, GlobalPlannerConfig(), use_cache=False)
    assert rm.cspace[10, 17] and not rm.cspace[10, 18]


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 25), st.integers(3, 25), st.floats(0.0, 0.15), st.integers(0, 2**31 - 1),
       st.sampled_from([0.05, 0.1, 0.12, 0.25, 0.35]), st.floats(0.1, 50.0))
def test_risk_is_alpha_over_squared_distance_to_cspace(ny, nx, p, seed, radius, alpha):
    rng = np.random.default_rng(seed)
    obs = rng.random((ny, nx)) < p
    rm = build_risk_map(_grid(obs), radius, GlobalPlannerConfig(risk_alpha=alpha), use_cache=False)
    if not obs.any():
        assert not rm.cspace.any() and (rm.risk == 0).all()
        return
    rad_cells = radius / 0.05
    cs_ref = ndimage.distance_transform_edt(~obs) <= rad_cells + 1e-9
    np.testing.assert_array_equal(rm.cspace, cs_ref)
    r = ndimage.distance_transform_edt(~cs_ref)
    with np.errstate(divide="ignore"):
        ref = np.where(cs_ref, np.inf, alpha / r**2)
    np.testing.assert_allclose(rm.risk, ref, rtol=1e-12)
    np.testing.assert_allclose(rm.distance, r, rtol=1e-6)


def test_risk_cutoff_zeroes_risk_beyond_the_distance():
    obs = np.zeros((5, 40), bool)
    obs[:, 0] = True
    cfg = GlobalPlannerConfig(risk_alpha=4.0, risk_cutoff=0.5)  # 10 cells at 0.05 m
    rm = build_risk_map(_grid(obs), 0.05, cfg, use_cache=False)  # C-space: columns 0-1
    row = rm.risk[2]
    assert np.isinf(row[:2]).all()
    # r = i - 1 cells from the C-space column 1
    assert row[2] == pytest.approx(4.0) and row[11] == pytest.approx(4.0 / 100)
    assert (row[12:] == 0).all()


def test_outside_of_the_map_is_not_an_obstacle():
    rm = build_risk_map(_grid(np.zeros((6, 6), bool)), 0.25, GlobalPlannerConfig(), use_cache=False)
    assert not rm.cspace.any()
    assert (rm.risk == 0).all()


def test_unknown_cells_follow_the_config_switch():
    unknown = np.zeros((9, 9), bool)
    unknown[4, 4] = True
    grid = _grid(np.zeros((9, 9), bool), unknown=unknown)
    as_obstacle = build_risk_map(grid, 0.05, GlobalPlannerConfig(unknown_is_obstacle=True), use_cache=False)
    as_free = build_risk_map(grid, 0.05, GlobalPlannerConfig(unknown_is_obstacle=False), use_cache=False)
    assert as_obstacle.cspace[4, 4] and as_obstacle.cspace[4, 5]
    assert not as_free.cspace.any()


def test_cache_per_map_and_config_and_extra_obstacles_not_cached():
    obs = np.zeros((20, 20), bool)
    obs[0, :] = True
    grid = _grid(obs)
    cfg = GlobalPlannerConfig()
    a = build_risk_map(grid, 0.1, cfg)
    assert build_risk_map(grid, 0.1, cfg) is a
    assert build_risk_map(grid, 0.15, cfg) is not a
    assert build_risk_map(grid, 0.1, GlobalPlannerConfig(risk_alpha=2.0)) is not a
    assert build_risk_map(_grid(obs), 0.1, cfg) is not a  # another map object
    extra = build_risk_map(grid, 0.1, cfg, extra_obstacle_cells=np.array([[10, 10], [99, 99]]))
    assert extra is not a and build_risk_map(grid, 0.1, cfg) is a
    assert extra.cspace[10, 10] and extra.cspace[10, 12] and not extra.cspace[10, 13]
    assert not a.cspace[10, 10]
