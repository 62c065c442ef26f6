"""Adapters that feed the mock devices from the simulated world (for HIL runs)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Optional

import numpy as np

from agv_runtime.devtools.sim.raycast import LidarModel, SimScan, simulate_scan
from agv_runtime.devtools.sim.world import World
from agv_runtime.types import Pose2D


class LidarFeed:
    """The ``source`` callable of ``agv_runtime.devtools.mock_lidar.MockLms111``: ``feed(t_s)`` -> (N,) ranges
    (m) in SICK beam order, 0.0 where there is no return, ray-cast at simulated time ``t_s``
    from the pose ``pose_at(t_s)`` (map frame). ``last`` keeps the most recent SimScan (its
    noise-free ranges and robot-frame Scan) for the simulator's own checks.
    """

    def __init__(self, world: World, model: LidarModel, pose_at: Callable[[float], Pose2D], seed: int = 0):
        self.world = world
        self.model = model
        self.pose_at = pose_at
        self.rng = np.random.default_rng(seed)
        self.last: Optional[SimScan] = None

    def __call__(self, t_s: float) -> np.ndarray:
        self.last = simulate_scan(self.world, self.pose_at(t_s), t_s, self.model, self.rng)
        return self.last.sick_ranges
