"""The `agv/<robot_id>/cmd/initial_pose` payload: parse and validate (pure).

JSON object: ``{"x": m, "y": m, "theta": rad}`` in the map frame, optional ``"rough": bool``
(default: ``localization.initial_pose_rough``): true -> the localizer runs its global search
around the pose; false -> the pose is taken as exact. ``theta`` may be omitted only for a rough
pose (then 0 and the search covers ``global_search_angular``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Optional

from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D, wrap_angle


class InitialPoseError(ValueError):
    """A rejected initial-pose command; the message is the reason to publish."""


@dataclass(frozen=True)
class InitialPoseCommand:
    pose: Pose2D
    rough: Optional[bool]  # None: use the config default


def parse_initial_pose(payload: bytes | str, grid: Optional[GridMap] = None) -> InitialPoseCommand:
    """Decode and validate a command; with ``grid``, the position must be a non-obstacle map cell."""
    try:
        data = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InitialPoseError(f"initial_pose: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InitialPoseError("initial_pose: expected a JSON object with x, y, theta")
    unknown = sorted(set(data) - {"x", "y", "theta", "rough"})
    if unknown:
        raise InitialPoseError(f"initial_pose: unknown key {unknown[0]!r} (known: x, y, theta, rough)")
    rough = data.get("rough")
    if rough is not None and not isinstance(rough, bool):
        raise InitialPoseError(f"initial_pose: rough must be true or false, got {rough!r}")
    if "theta" not in data and rough is not True:
        raise InitialPoseError("initial_pose: theta is required unless rough is true")
    values = {}
    for key in ("x", "y", "theta"):
        v = data.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InitialPoseError(f"initial_pose: {key} must be a finite number, got {v!r}")
        values[key] = float(v)
    pose = Pose2D(values["x"], values["y"], float(wrap_angle(values["theta"])))
    if grid is not None:
        i, j = grid.world_to_cell(pose.x, pose.y)
        if not bool(grid.in_bounds(i, j)):
            raise InitialPoseError(f"initial_pose: ({pose.x:.3f}, {pose.y:.3f}) is outside the map")
        if bool(grid.obstacle_mask(unknown_is_obstacle=False)[int(j), int(i)]):
            raise InitialPoseError(f"initial_pose: ({pose.x:.3f}, {pose.y:.3f}) is inside an obstacle")
    return InitialPoseCommand(pose, rough)
