"""Configuration: YAML files and ``--set`` overrides loaded into typed, validated dataclasses."""

from agv_runtime.config.loader import ConfigError, spec
from agv_runtime.config.schema import Config, load_config, resolve_path

__all__ = ["Config", "ConfigError", "load_config", "resolve_path", "spec"]
