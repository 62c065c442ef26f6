"""`planner.global.*`: safe A* and key path points (paper §1-2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class GlobalPlannerConfig:
    # Defaults for 0.05 m cells, chosen with agv bench-nav (README "planner.global"): alpha = 20
    # keeps paths off walls and centred in doors and aisles (alpha = 1 only weighs the last few
    # cells); eps = 0.8 keeps the key-point test at sqrt(alpha / eps) = 5 cells from the C-space,
    # as alpha = 1, eps = 0.05 had it (4.5), so key points stay sparse in 1.2 m aisles.
    risk_alpha: float = spec(
        20.0, ge=0.0,
        doc="alpha of the risk R = alpha / r^2, r = Euclidean distance in cells to the nearest C-space cell",
    )
    risk_mode: Literal["accumulated", "paper"] = spec(
        "accumulated",
        doc="accumulated: entering a cell costs 1 + R, the path is optimal for that cost; paper: eq. 2 as "
            "written, R only in F (G counts steps)",
    )
    key_point_eps: float = spec(
        0.8, gt=0.0,
        doc="eps of the key-point segment test: consecutive key points are joined by segments whose cells all "
            "have R < eps",
    )
    key_point_min_spacing: float = spec(
        0.4,
        ge=0.0,
        doc="robust profile: a key point nearer than this (m) to the previous one is dropped when the straight "
        "line past it stays out of the C-space (no pile-up of key points in tight spots); the paper profile keeps all",
    )
    unknown_is_obstacle: bool = spec(True, doc="treat unknown map cells as obstacles")
    risk_cutoff: Optional[float] = spec(
        None, gt=0.0,
        doc="R = 0 beyond this distance (m) from the C-space; null = no cutoff",
    )
