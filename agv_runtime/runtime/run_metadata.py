"""The run's effective configuration, stored in every MCAP file for offline replay.

The live runtime passes :func:`run_metadata` as ``McapRecorder(metadata=...)``, which writes it
as the ``run`` metadata record of each file. ``agv replay`` rebuilds the exact
:class:`~agv_runtime.config.Config` with :func:`config_from_metadata`, optionally with
``--set`` overrides on top ("what would another parameter set have done").
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Optional

from agv_runtime.config import Config, ConfigError
from agv_runtime.config.loader import apply_override, build_section, parse_override

CONFIG_KEY = "config_json"
BASE_DIR_KEY = "config_base_dir"
MAP_THRESH_KEY = "map_occupied_thresh"


def config_to_raw(section: Any) -> Any:
    """The raw mapping (YAML key names, e.g. ``planner.global``) that builds ``section`` back."""
    if dataclasses.is_dataclass(section) and not isinstance(section, type):
        out = {}
        for f in dataclasses.fields(section):
            if not f.init or f.metadata.get("internal"):
                continue
            out[f.metadata.get("yaml", f.name)] = config_to_raw(getattr(section, f.name))
        return out
    if isinstance(section, (list, tuple)):
        return [config_to_raw(v) for v in section]
    return section


def run_metadata(cfg: Config, grid: Any = None) -> dict[str, str]:
    """String-valued metadata for the recorder: the effective config (JSON; floats round-trip
    exactly), the folder relative paths in it are resolved against, and the map's
    occupied threshold (not in the recorded ``foxglove.Grid``)."""
    meta = {CONFIG_KEY: json.dumps(config_to_raw(cfg), allow_nan=False), BASE_DIR_KEY: str(cfg.base_dir)}
    if grid is not None:
        meta[MAP_THRESH_KEY] = str(int(grid.occupied_thresh))
    return meta


def config_from_raw(raw: Mapping[str, Any], overrides: Sequence[str] = (), base_dir: Optional[Path] = None,
                    source: str = "log") -> Config:
    """Build a Config from a raw mapping plus ``--set`` overrides; ConfigError names the key and
    whether the log or the override supplied it."""
    tree: dict[str, Any] = json.loads(json.dumps(raw))  # a deep copy the overrides may change
    set_keys: dict[str, str] = {}
    for text in overrides:
        key, value = parse_override(text)
        apply_override(tree, key, value)
        set_keys[key] = text
    try:
        cfg = build_section(Config, tree)
    except ConfigError as exc:
        src = source
        for key, text in set_keys.items():
            if exc.key == key or exc.key.startswith(key + ".") or exc.key.startswith(key + "[") or key.startswith(exc.key + "."):
                src = f"--set {text}"
                break
        raise ConfigError(exc.key, exc.detail, source=src) from None
    if base_dir is not None:
        cfg = dataclasses.replace(cfg, base_dir=Path(base_dir))
    return cfg


def config_from_metadata(meta: Mapping[str, str], overrides: Sequence[str] = (), source: str = "log") -> Config:
    """The Config a run used (from its ``run`` metadata), with ``overrides`` applied."""
    if CONFIG_KEY not in meta:
        raise ConfigError("", f"no {CONFIG_KEY!r} in the run metadata", source=source)
    try:
        raw = json.loads(meta[CONFIG_KEY])
    except ValueError as exc:
        raise ConfigError("", f"run metadata {CONFIG_KEY!r} is not JSON: {exc}", source=source) from None
    base = meta.get(BASE_DIR_KEY)
    return config_from_raw(raw, overrides, Path(base) if base else None, source)
