"""`localization.*`: pose estimation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class LocalizationConfig:
    method: Literal["odometry", "scan_match"] = spec("odometry", doc="pose source")
