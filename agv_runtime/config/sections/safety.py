"""`safety.*`: the safety supervisor's limits."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class SafetyConfig:
    stop_distance: float = spec(0.15, ge=0.0, doc="an obstacle closer than this to the robot's disk stops it (m)")
