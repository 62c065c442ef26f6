"""Generated navigation worlds for `agv bench-nav --family`: seeded families, each with a
solvability check that is computed on the true world (see :mod:`.base` and :mod:`.cspace`).

``generate_world(family, seed)`` is the one entry point; ``FAMILIES`` lists the families in their
report order.
"""

from __future__ import annotations

import importlib

from agv_runtime.devtools.worlds.base import GeneratedWorld, GenerationError, generate, world_name

FAMILIES = ("warehouse", "people", "clutter", "detour", "doors")


def generate_world(family: str, seed: int) -> GeneratedWorld:
    """World ``seed`` of ``family`` (deterministic: the same arguments give the same world)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r} (expected one of {', '.join(FAMILIES)})")
    module = importlib.import_module(f"agv_runtime.devtools.worlds.{family}")
    return generate(family, seed, module.build, getattr(module, "extra_check", None))


__all__ = ["FAMILIES", "GeneratedWorld", "GenerationError", "generate_world", "world_name"]
