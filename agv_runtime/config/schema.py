"""The one config schema shared by every subcommand."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from agv_runtime.config.loader import ConfigError, load
from agv_runtime.config.sections.can import CanConfig, DrivesConfig
from agv_runtime.config.sections.control import ControlConfig
from agv_runtime.config.sections.lidar import LidarConfig
from agv_runtime.config.sections.localization import LocalizationConfig
from agv_runtime.config.sections.mission import MapConfig, MissionConfig
from agv_runtime.config.sections.perception import PerceptionConfig
from agv_runtime.config.sections.planner import PlannerConfig
from agv_runtime.config.sections.recorder import RecorderConfig
from agv_runtime.config.sections.robot import RobotConfig
from agv_runtime.config.sections.safety import SafetyConfig
from agv_runtime.config.sections.sim import SimConfig
from agv_runtime.config.sections.telemetry import TelemetryConfig
from agv_runtime.config.sections.vda5050 import Vda5050Config


@dataclass(frozen=True)
class Config:
    robot: RobotConfig = field(default_factory=RobotConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    can: CanConfig = field(default_factory=CanConfig)
    drives: DrivesConfig = field(default_factory=DrivesConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    map: MapConfig = field(default_factory=MapConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    vda5050: Vda5050Config = field(default_factory=Vda5050Config)
    # Folder of the loaded file, for resolving relative paths (not a YAML key).
    base_dir: Path = field(default=Path("."), metadata={"internal": True}, compare=False)

    def validate(self) -> None:
        """Rules across sections (each section checks its own keys)."""
        fields = self.safety.fields
        if fields.enabled and fields.speed_ranges[-1] < self.robot.v_max:
            raise ConfigError("safety.fields.speed_ranges", f"the last range must reach robot.v_max "
                              f"({self.robot.v_max:g} m/s), got {fields.speed_ranges[-1]:g}")


def load_config(path: Optional[str | Path] = None, overrides: Sequence[str] = ()) -> Config:
    """Load ``path`` (or the defaults) with ``--set`` overrides; raises ConfigError on bad input."""
    cfg = load(Config, path, overrides)
    base = Path(path).resolve().parent if path is not None else Path.cwd()
    return _with_base(cfg, base)


def _with_base(cfg: Config, base: Path) -> Config:
    import dataclasses

    return dataclasses.replace(cfg, base_dir=base)


def resolve_path(cfg: Config, value: str | Path) -> Path:
    """A path from the config, relative to the config file's folder."""
    p = Path(value)
    return p if p.is_absolute() else (cfg.base_dir / p)


# Keys whose values are file or folder paths; relative ones are relative to the config file's
# folder (to the working directory without a file).
PATH_KEYS = (
    "map.file",
    "recorder.dir",
    "telemetry.zenoh.config_file",
    "telemetry.zenoh.tls.root_ca_certificate",
    "telemetry.zenoh.tls.certificate",
    "telemetry.zenoh.tls.private_key",
)


def with_absolute_paths(cfg: Config) -> Config:
    """``cfg`` with every relative :data:`PATH_KEYS` value resolved against its folder (the same
    config wherever it is copied to)."""

    def replace(section, dotted: list[str]):
        import dataclasses

        name = dotted[0]
        if len(dotted) > 1:
            return dataclasses.replace(section, **{name: replace(getattr(section, name), dotted[1:])})
        value = getattr(section, name)
        if value is None or Path(value).is_absolute():
            return section
        return dataclasses.replace(section, **{name: str(resolve_path(cfg, value).resolve())})

    out = cfg
    for key in PATH_KEYS:
        attrs = [("global_" if k == "global" else k) for k in key.split(".")]
        out = replace(out, attrs)
    return out
