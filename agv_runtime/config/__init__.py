"""Configuration: YAML files and ``--set`` overrides loaded into typed, validated dataclasses."""

from agv_runtime.config.loader import ConfigError, spec
from agv_runtime.config.schema import PATH_KEYS, Config, load_config, resolve_path, with_absolute_paths

__all__ = ["PATH_KEYS", "Config", "ConfigError", "load_config", "resolve_path", "spec", "with_absolute_paths"]
