"""`map.*` and `mission.*`: which map to drive on, where the robot starts, where it goes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class MapConfig:
    file: Optional[str] = spec(None, doc="map_server YAML (relative: to the config file's folder)")


@dataclass(frozen=True)
class MissionConfig:
    initial_pose: tuple[float, float, float] = spec((0.0, 0.0, 0.0), doc="x, y (m), theta (rad) in the map frame")
    goal: Optional[tuple[float, float]] = spec(None, doc="x, y (m): a goal to drive to at start-up")
