"""Perception: moving-obstacle tracking from the LiDAR (pure, deterministic; see the README).

- :mod:`.explain`: which returns static structure explains (the map, and the obstacle memory through the same protocol)
- :mod:`.clustering`: jump segmentation of the rest, disk centre and radius per cluster
- :mod:`.kalman`: the constant-velocity Kalman filter, vectorised over tracks
- :mod:`.tracker`: association, track life cycle, the moving flag, per-beam labels
- :mod:`.prediction`: future centres and radii for the planner
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from agv_runtime.perception.explain import MapExplainer, StaticExplainer
from agv_runtime.perception.prediction import Prediction, predict
from agv_runtime.perception.tracker import Track, Tracker, TrackerOutput, pose_at

if TYPE_CHECKING:
    from agv_runtime.config import Config
    from agv_runtime.planning.grid_map import GridMap

__all__ = ["MapExplainer", "StaticExplainer", "Prediction", "predict", "Track", "Tracker", "TrackerOutput",
           "pose_at", "make_tracker"]


def make_tracker(cfg: Config, grid: GridMap, extra: Sequence[StaticExplainer] = ()) -> Tracker | None:
    """The runtime's tracker from a root Config (``perception.tracking``) and the map, or None
    when tracking is disabled. The map explains its obstacle cells (``planner.global.
    unknown_is_obstacle`` decides about unknown ones) return by return; ``extra`` explainers
    (the obstacle memory) judge whole clusters (see Tracker)."""
    tc = cfg.perception.tracking
    if not tc.enabled:
        return None
    return Tracker(tc, [MapExplainer(grid, tc.explain_tolerance, cfg.planner.global_.unknown_is_obstacle)], extra)
