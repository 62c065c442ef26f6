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
from agv_runtime.planning import astar, clearance, motion, obstacle_memory, robust
from agv_runtime.runtime.warm import warm_up
warm_up(load_config(None, sys.argv[1:]))
kernels = {"astar._search": astar._search, "motion._evaluate_fused": motion._evaluate_fused,
           "robust._static_points": robust._static_points, "obstacle_memory._scan_update": obstacle_memory._scan_update,
           "clustering._segment": clustering._segment, "tracker._commit": tracker._commit,
           "fields._first_hit": fields._first_hit, "clearance._mark_spans": clearance._mark_spans}
print(json.dumps({name: len(k.signatures) for name, k in kernels.items()}))
"""

# After warm_up, a whole generated mission (people walking, an unknown box) through the core:
# every runtime kernel signature it calls must already be there, i.e. nothing compiles inside
# the control loop. The simulator's own kernels (agv_runtime.devtools) are not the robot's.
_MISSION_PROBE = """
import json, sys
from numba.core.registry import CPUDispatcher
from agv_runtime.config import load_config
from agv_runtime.runtime.warm import warm_up
from agv_runtime.devtools.worlds import generate_world
from agv_runtime.devtools.bench.nav_worlds import world_config
from agv_runtime.devtools.sim.fast import run_scenario_core

def signatures():
    out = {}
    for name in list(sys.modules):
        if name.startswith("agv_runtime") and not name.startswith("agv_runtime.devtools"):
            for key, value in vars(sys.modules[name]).items():
                if isinstance(value, CPUDispatcher) and value.__module__ == name:
                    out[name + "." + key] = {str(sig) for sig in value.signatures}
    return out

world = generate_world(sys.argv[1], int(sys.argv[2]))
cfg = world_config(world, None, [])
warm_up(cfg)
before = signatures()
res = run_scenario_core(world.scenario(), cfg, world.grid, "hybrid")
after = signatures()
new = {k: sorted(v - before.get(k, set())) for k, v in after.items() if v - before.get(k, set())}
print(json.dumps({"end": res.end, "ticks_s": res.summary.time_s, "new": new}))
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


@pytest.mark.timeout(900)
@pytest.mark.parametrize("family,seed", [("people", 3), ("warehouse", 1)])
def test_after_warm_up_a_whole_mission_compiles_nothing_in_the_loop(family, seed):
    proc = subprocess.run([sys.executable, "-c", _MISSION_PROBE, family, str(seed)], capture_output=True,
                          text=True, timeout=840, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["ticks_s"] > 5.0, out  # the robot drove a while, not a refused goal
    assert out["new"] == {}, out["new"]
