"""`planner.*`: groups the global and local planner sections."""

from __future__ import annotations

from dataclasses import dataclass, field

from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.config.sections.planner_local import LocalPlannerConfig


@dataclass(frozen=True)
class PlannerConfig:
    # "global" is a Python keyword, so the attribute is global_; the YAML key stays `global`.
    global_: GlobalPlannerConfig = field(default_factory=GlobalPlannerConfig, metadata={"yaml": "global"})
    local: LocalPlannerConfig = field(default_factory=LocalPlannerConfig)
