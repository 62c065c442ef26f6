"""Remote commands (Zenoh `agv/<robot_id>/cmd/...`): parsing and goal validation, pure.

A goal is JSON ``{"x": m, "y": m}`` with an optional ``"theta"`` (rad), map frame. It must be
finite, then pass the validator the runtime supplies (inside the map, in free C-space).
``cmd/stop`` (e-stop, latched) and ``cmd/release`` take any payload (e.g. ``{"reason": ...}``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn, Optional, Union

import numpy as np

# (x, y) in the map frame (m) -> None if acceptable, else the reason for refusing.
GoalValidator = Callable[[float, float], Optional[str]]


class CommandRejected(ValueError):
    """A command refused before it reached the loop; ``reason`` is published."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class GoalCommand:
    x: float
    y: float
    theta: Optional[float]
    received_at: float  # loop clock (s)


@dataclass(frozen=True)
class StopCommand:
    received_at: float
    reason: str = ""


@dataclass(frozen=True)
class ReleaseCommand:
    received_at: float


@dataclass(frozen=True)
class InitialPoseCommand:
    """``cmd/initial_pose``: x, y (m), theta (rad), map frame; ``rough`` None = config default."""

    x: float
    y: float
    theta: float
    rough: Optional[bool]
    received_at: float


Command = Union[GoalCommand, StopCommand, ReleaseCommand, InitialPoseCommand]


def _reject_constant(name: str) -> NoReturn:
    raise CommandRejected(f"{name} is not a finite number")


def parse_goal(payload: bytes) -> tuple[float, float, Optional[float]]:
    """``(x, y, theta|None)`` from a goal payload; CommandRejected with the reason otherwise."""
    try:
        body = json.loads(payload.decode("utf-8"), parse_constant=_reject_constant)
    except CommandRejected:
        raise
    except (UnicodeDecodeError, ValueError) as exc:
        raise CommandRejected(f"payload is not JSON: {exc}") from None
    if not isinstance(body, dict):
        raise CommandRejected('expected a JSON object {"x": ..., "y": ...}')
    unknown = sorted(set(body) - {"x", "y", "theta"})
    if unknown:
        raise CommandRejected(f"unknown field(s) {', '.join(unknown)} (expected x, y, optional theta)")
    x = _goal_number(body, "x")
    y = _goal_number(body, "y")
    theta = _goal_number(body, "theta") if "theta" in body else None
    return x, y, theta


def _goal_number(body: dict[str, Any], key: str) -> float:
    if key not in body:
        raise CommandRejected(f"missing field {key!r}")
    v = body[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CommandRejected(f"{key} must be a number, got {v!r}")
    if not math.isfinite(v):
        raise CommandRejected(f"{key} is not a finite number")
    return float(v)


def parse_stop(payload: bytes) -> str:
    """The optional reason of a stop command (any payload is accepted)."""
    try:
        body = json.loads(payload.decode("utf-8")) if payload else {}
    except (UnicodeDecodeError, ValueError):
        return payload[:100].decode("utf-8", "replace")
    if isinstance(body, dict):
        return str(body.get("reason", ""))[:200]
    return str(body)[:200]


def map_goal_validator(grid: Any, cspace: Optional[np.ndarray] = None) -> GoalValidator:
    """Validator for a :class:`~agv_runtime.planning.grid_map.GridMap`: the goal cell must be in
    the map and, with ``cspace`` (bool[ny, nx], True = inside the inflated obstacles, from
    ``risk.RiskMap.cspace``), outside the C-space obstacles; without it, not an obstacle cell
    (unknown counts as an obstacle)."""
    blocked = np.asarray(cspace, dtype=bool) if cspace is not None else grid.obstacle_mask(True)

    def validate(x: float, y: float) -> Optional[str]:
        if not (math.isfinite(x) and math.isfinite(y)):
            return "goal is not finite"
        i, j = grid.world_to_cell(x, y)
        if not bool(grid.in_bounds(i, j)):
            x0, x1, y0, y1 = grid.extent
            return f"goal ({x:.3f}, {y:.3f}) is outside the map [{x0:.2f}, {x1:.2f}] x [{y0:.2f}, {y1:.2f}] m"
        if blocked[int(j), int(i)]:
            kind = "in C-space (too close to an obstacle)" if cspace is not None else "on an obstacle or unknown cell"
            return f"goal ({x:.3f}, {y:.3f}) is {kind}"
        return None

    return validate

