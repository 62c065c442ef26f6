"""`planner.local.*`: the adaptive-window local planner and key-point switching (paper §3-4)."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class LocalPlannerConfig:
    """Placeholder section: the local-planner issue fills in every key with the paper's values."""

    goal_tolerance: float = spec(0.2, gt=0.0, doc="goal reached when |RG| < this (m)")
