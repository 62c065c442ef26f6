"""`recorder.*`: MCAP logging."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class RecorderConfig:
    enabled: bool = spec(True)
    dir: str = spec("logs", doc="directory for MCAP files (relative paths: to the working directory)")
