"""`agv bench local` runs end to end and reports its figures (no timing assertions)."""

from __future__ import annotations

import argparse

import pytest

from agv_runtime.devtools.bench.local import bench_path, run


def test_bench_path_has_2000_connected_nodes_and_corner_key_points():
    plan = bench_path()
    assert plan.path_xy.shape == (2000, 2)
    steps = abs(plan.path_xy[1:] - plan.path_xy[:-1]).sum(axis=1)
    assert abs(steps - 0.05).max() < 1e-9
    assert plan.key_point_indices[0] == 0 and plan.key_point_indices[-1] == 1999


# In the whole suite this is the first test that runs the robust planner, so on a cold numba cache
# (a fresh clone) it pays the compile of its kernels: ~100 s on 2 cores at load 10, near the
# suite's 120 s default. The figures themselves take a few seconds.
@pytest.mark.timeout(600)
def test_bench_local_reports_both_beam_counts():
    out = run(argparse.Namespace(scans=25, seed=0))
    for beams in (541, 1081):
        row = out[f"beams_{beams}"]
        assert row["step_p50_ms"] > 0 and row["dwa_p50_ms"] > 0
        assert row["step_p50_ms"] <= row["step_p99_ms"] <= row["step_max_ms"]
        assert row["subgoal_changes"] >= 2  # switching moved along the path
