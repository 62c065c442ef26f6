"""`control.*`: the control loop's timing."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class ControlConfig:
    period: float = spec(0.05, gt=0.0, le=1.0, doc="control period T (s); paper sim 0.05, real AGV 0.08")
