"""`telemetry.*`: Zenoh publishing and remote commands."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class TelemetryConfig:
    enabled: bool = spec(True)
    robot_id: str = spec("robot1", doc="key-expression chunk: agv/<robot_id>/...")
    accept_commands: bool = spec(False, doc="accept cmd/goal, cmd/stop, cmd/release")
