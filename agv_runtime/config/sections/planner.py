"""`planner.*`: groups the global and local planner sections."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from agv_runtime.config.loader import spec
from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.config.sections.planner_local import LocalPlannerConfig
from agv_runtime.config.sections.planner_robust import MemoryConfig, MotionConfig, RecoveryConfig


@dataclass(frozen=True)
class PlannerConfig:
    profile: Literal["robust", "paper"] = spec(
        "robust",
        doc="robust: the paper's planner with an obstacle memory, people-aware candidate motions, replanning on "
        "the memory and recoveries; paper: the paper's method alone (safe A*, key points, adaptive window)",
    )
    # "global" is a Python keyword, so the attribute is global_; the YAML key stays `global`.
    global_: GlobalPlannerConfig = field(default_factory=GlobalPlannerConfig, metadata={"yaml": "global"})
    local: LocalPlannerConfig = field(default_factory=LocalPlannerConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
