"""`planner.global.*`: safe A* and key path points (paper §1-2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class GlobalPlannerConfig:
    risk_alpha: float = spec(1.0, ge=0.0, doc="alpha of R(n) = alpha / r^2, r in cells")
    risk_mode: Literal["accumulated", "paper"] = spec(
        "accumulated", doc="accumulated: entering a cell costs 1 + R; paper: R only in F"
    )
    key_point_eps: float = spec(0.05, gt=0.0, doc="eps of the key-point line test: segment cells need R < eps")
    unknown_is_obstacle: bool = spec(True, doc="treat unknown map cells as obstacles")
    risk_cutoff: Optional[float] = spec(None, gt=0.0, doc="R = 0 beyond this distance (m); null = no cutoff")
