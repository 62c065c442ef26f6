"""Config sections -> the drivers' own settings (the shell's side of the driver seam).

The drivers never import the config: each owns a plain settings dataclass whose fields carry the
same names as the config section they come from (``lidar.*`` -> :class:`Lms111Settings`,
``can.*`` -> :class:`BusSettings`, ``drives.*`` -> :class:`DriveSettings`). The mapping is by
name, so a settings field without a config key fails at once (tests/test_layers.py checks every
one), and the config stays the one place with defaults, bounds and documentation.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from agv_runtime.config.sections.can import CanConfig, DrivesConfig
from agv_runtime.config.sections.lidar import LidarConfig
from agv_runtime.drivers.cia402.settings import BusSettings, DriveSettings
from agv_runtime.drivers.lms111.settings import Lms111Settings

T = TypeVar("T")


def settings_from(section: Any, cls: type[T]) -> T:
    """``cls`` built from the same-named fields of the config ``section``."""
    return cls(**{f.name: getattr(section, f.name) for f in dataclasses.fields(cls)})  # type: ignore[arg-type]


def lidar_settings(section: LidarConfig) -> Lms111Settings:
    return settings_from(section, Lms111Settings)


def bus_settings(section: CanConfig) -> BusSettings:
    return settings_from(section, BusSettings)


def drive_settings(section: DrivesConfig) -> DriveSettings:
    return settings_from(section, DriveSettings)
