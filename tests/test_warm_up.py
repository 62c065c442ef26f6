"""The start-up warm-up runs every compiled kernel a control period needs before the loop does."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# In a fresh interpreter (nothing run yet), the kernels a period calls from Python, and how many
# compiled signatures each has after warm_up alone.
_PROBE = """
import json, sys
from agv_runtime.config import load_config
from agv_runtime.control import fields
from agv_runtime.perception import clustering, tracker
from agv_runtime.planning import astar, motion, obstacle_memory, robust
from agv_runtime.runtime.warm import warm_up
warm_up(load_config(None, sys.argv[1:]))
kernels = {"astar._search": astar._search, "motion._evaluate_fused": motion._evaluate_fused,
           "robust._static_points": robust._static_points, "obstacle_memory._scan_update": obstacle_memory._scan_update,
           "clustering._segment": clustering._segment, "tracker._commit": tracker._commit,
           "fields._first_hit": fields._first_hit}
print(json.dumps({name: len(k.signatures) for name, k in kernels.items()}))
"""


@pytest.mark.timeout(900)
def test_warm_up_readies_the_robust_kernels_and_leaves_the_paper_profile_alone():
    def probe(*overrides: str) -> dict:
        proc = subprocess.run([sys.executable, "-c", _PROBE, *overrides], capture_output=True, text=True,
                              timeout=840, cwd=REPO)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads(proc.stdout.strip().splitlines()[-1])

    robust = probe()
    assert all(n >= 1 for n in robust.values()), robust
    # The paper's method alone has no candidate motions to load; the rest runs as in robust.
    paper = probe("planner.profile=paper")
    robust_only = ("motion._evaluate_fused", "robust._static_points", "obstacle_memory._scan_update")
    assert all(paper.pop(k) == 0 for k in robust_only), paper
    assert all(n >= 1 for n in paper.values()), paper
