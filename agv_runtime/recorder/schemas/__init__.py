"""JSON Schemas for the MCAP channels, loaded from the files beside this module.

``foxglove/``: the well-known Foxglove schemas, vendored verbatim from @foxglove/schemas 2.1.0
(see foxglove/README.md). ``agv/``: agv-runtime's own schemas. A schema is addressed by its
name (its ``title``), e.g. ``foxglove.LaserScan`` or ``agv.Health``.
"""

from __future__ import annotations

import functools
import json
from importlib import resources


def _split(name: str) -> tuple[str, str]:
    family, _, short = name.partition(".")
    if family not in ("foxglove", "agv") or not short:
        raise KeyError(f"unknown schema {name!r} (expected foxglove.NAME or agv.NAME)")
    return family, short


@functools.cache
def schema_bytes(name: str) -> bytes:
    """The schema file's bytes, exactly as stored (what goes into the MCAP Schema record)."""
    family, short = _split(name)
    path = resources.files(__name__).joinpath(family, f"{short}.json")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise KeyError(f"unknown schema {name!r}: no {family}/{short}.json") from None
    title = json.loads(data).get("title")
    if title != name:
        raise ValueError(f"schema file {family}/{short}.json has title {title!r}, expected {name!r}")
    return data


def schema_json(name: str) -> dict:
    """The schema as a parsed JSON object."""
    return json.loads(schema_bytes(name))
