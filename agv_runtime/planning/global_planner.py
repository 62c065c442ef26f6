"""The safe global planner: risk map + compiled safe A* + key path points (paper §1-2).

Inputs and outputs at this boundary are metres in the map frame (REP-103, x right/forward, y
left/up on the map); the search itself works in cells (see :mod:`risk`, :mod:`astar`,
:mod:`keypoints`). Pure and deterministic: no clock other than the reported timings, no I/O.

Thread safety: a :class:`GlobalPlanner` holds only read-only state after construction, so
``plan`` may run in worker threads (even several at once). Every heavy step (risk-map rebuild for
``extra_obstacles_xy``, A*, key points) is one compiled call that releases the GIL, so the
control loop keeps its period while a plan runs.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Optional

import numpy as np

from agv_runtime.config.sections.planner_global import GlobalPlannerConfig
from agv_runtime.planning.astar import MODES, astar
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.keypoints import extract_key_points, thin_key_points
from agv_runtime.planning.risk import RiskMap, build_risk_map


class PlanningError(Exception):
    """A global plan could not be made; the message is one line for the user."""


class StartOutsideMap(PlanningError):
    pass


class GoalOutsideMap(PlanningError):
    pass


class StartInObstacle(PlanningError):
    pass


class GoalInObstacle(PlanningError):
    pass


class GoalUnreachable(PlanningError):
    pass


@dataclass(frozen=True, eq=False)
class GlobalPlan:
    """A safe path with its key points (paper eq. 3 and §2).

    ``path_cells`` int64 [N, 2] of (i, j), 4-connected, start first, goal last; ``path_xy``
    float64 [N, 2] the cell centres in metres (map frame). ``key_point_indices`` int64 [K] into the
    path (first 0, last N-1); ``key_points_xy`` float64 [K, 2] metres. ``cost`` is the search's G
    of the goal (``accumulated``: sum of 1 + R over the entered cells; ``paper``: steps).
    ``length_m`` = (N - 1) * resolution. ``expanded`` = A* nodes closed. ``plan_ms`` = search plus
    key points; ``risk_ms`` = build time of the risk map the plan used (the cached one, or the
    rebuild with ``extra_obstacles_xy``), both wall-clock milliseconds.
    """

    path_cells: np.ndarray
    path_xy: np.ndarray
    key_point_indices: np.ndarray
    key_points_xy: np.ndarray
    cost: float
    length_m: float
    expanded: int
    plan_ms: float
    risk_ms: float
    risk_mode: str = "accumulated"

    @property
    def key_point_cells(self) -> np.ndarray:
        """int64 [K, 2] of (i, j)."""
        cells: np.ndarray = self.path_cells[self.key_point_indices]
        return cells


class GlobalPlanner:
    """Safe A* planner for one map, robot radius (m) and ``planner.global`` config.

    The risk map is built (or taken from the per-map cache) at construction.
    """

    def __init__(self, grid: GridMap, robot_radius: float, cfg_global: GlobalPlannerConfig, thin_keys: bool = False):
        if abs(float(grid.origin_yaw)) > 1e-12:
            raise PlanningError(f"map {grid.name!r}: origin yaw {grid.origin_yaw} is not supported (only 0)")
        if cfg_global.risk_mode not in MODES:
            raise PlanningError(f"unknown risk_mode {cfg_global.risk_mode!r}")
        self.grid = grid
        self.robot_radius = float(robot_radius)
        self.cfg = cfg_global
        # Key-point thinning (robust profile): minimum spacing in cells, 0 = the paper's key points.
        self.min_spacing_cells = (float(cfg_global.key_point_min_spacing) / grid.resolution) if thin_keys else 0.0
        self.risk_map: RiskMap = build_risk_map(grid, self.robot_radius, cfg_global)

    def risk_map_with(self, extra_obstacles_xy: Optional[np.ndarray]) -> RiskMap:
        """The risk map with ``extra_obstacles_xy`` (M, 2) metres stamped as obstacles (not cached)."""
        if extra_obstacles_xy is None:
            return self.risk_map
        pts = np.asarray(extra_obstacles_xy, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if pts.shape[0] == 0:
            return self.risk_map
        i, j = self.grid.world_to_cell(pts[:, 0], pts[:, 1])
        inside = self.grid.in_bounds(i, j)
        cells = np.stack([i[inside], j[inside]], axis=1)
        if cells.shape[0] == 0:
            return self.risk_map
        return build_risk_map(self.grid, self.robot_radius, self.cfg, extra_obstacle_cells=cells)

    def plan(self, start_xy: Iterable[float], goal_xy: Iterable[float], extra_obstacles_xy: Optional[np.ndarray] = None,
             start_tolerance: float = 0.0) -> GlobalPlan:
        """Plan from ``start_xy`` to ``goal_xy`` (metres, map frame).

        ``start_tolerance`` (m, beyond the paper): a start inside the C-space (a robot squeezed
        past an obstacle, whose cell centre lies a few cm inside the inflation) moves to the
        nearest free cell within this distance; the path then begins there. 0 = refuse it.

        ``extra_obstacles_xy`` (M, 2) metres: points stamped as obstacles (then C-space inflated)
        into a copy of the map, for a replan around obstacles the LiDAR saw; points outside the
        map are ignored. Raises :class:`StartOutsideMap`, :class:`GoalOutsideMap`,
        :class:`StartInObstacle`, :class:`GoalInObstacle` or :class:`GoalUnreachable`.
        """
        sx, sy = _xy(start_xy, "start")
        gx, gy = _xy(goal_xy, "goal")
        grid = self.grid
        si, sj = (int(v) for v in grid.world_to_cell(sx, sy))
        gi, gj = (int(v) for v in grid.world_to_cell(gx, gy))
        x0, x1, y0, y1 = grid.extent
        if not grid.in_bounds(si, sj):
            raise StartOutsideMap(f"start ({sx:g}, {sy:g}) is outside the map "
                                  f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m)")
        if not grid.in_bounds(gi, gj):
            raise GoalOutsideMap(f"goal ({gx:g}, {gy:g}) is outside the map "
                                 f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m)")
        rm = self.risk_map_with(extra_obstacles_xy)
        if rm.cspace[sj, si] and start_tolerance > 0.0:
            si, sj = _nearest_free(rm.cspace, si, sj, start_tolerance / grid.resolution)
        if rm.cspace[sj, si]:
            raise StartInObstacle(f"start ({sx:g}, {sy:g}) cell ({si}, {sj}) is within the robot radius "
                                  f"{self.robot_radius:g} m of an obstacle")
        if rm.cspace[gj, gi]:
            raise GoalInObstacle(f"goal ({gx:g}, {gy:g}) cell ({gi}, {gj}) is within the robot radius "
                                 f"{self.robot_radius:g} m of an obstacle")
        t0 = time.perf_counter()
        result = astar(rm.risk, (si, sj), (gi, gj), self.cfg.risk_mode)
        if not result.found:
            raise GoalUnreachable(f"goal ({gx:g}, {gy:g}) is unreachable from start ({sx:g}, {sy:g}) "
                                  f"({result.expanded} cells searched)")
        keys = extract_key_points(result.path, rm.risk, self.cfg.key_point_eps)
        keys = thin_key_points(result.path, keys, rm.risk, self.min_spacing_cells)
        plan_ms = (time.perf_counter() - t0) * 1e3
        px, py = grid.cell_to_world(result.path[:, 0], result.path[:, 1])
        path_xy = np.stack([px, py], axis=1)
        return GlobalPlan(
            path_cells=result.path,
            path_xy=path_xy,
            key_point_indices=keys,
            key_points_xy=path_xy[keys],
            cost=result.cost,
            length_m=(result.path.shape[0] - 1) * grid.resolution,
            expanded=result.expanded,
            plan_ms=plan_ms,
            risk_ms=rm.build_ms,
            risk_mode=self.cfg.risk_mode,
        )


def _nearest_free(cspace: np.ndarray, i: int, j: int, radius_cells: float) -> tuple[int, int]:
    """The free (non C-space) cell nearest (i, j) within ``radius_cells``, or (i, j) itself."""
    k = int(np.ceil(radius_cells))
    ny, nx = cspace.shape
    i0, i1, j0, j1 = max(i - k, 0), min(i + k, nx - 1), max(j - k, 0), min(j + k, ny - 1)
    jj, ii = np.nonzero(~cspace[j0:j1 + 1, i0:i1 + 1])
    if ii.size == 0:
        return i, j
    ii, jj = ii + i0, jj + j0
    d2 = (ii - i) ** 2 + (jj - j) ** 2
    m = int(np.argmin(d2))  # first minimum: row-major order, deterministic
    if d2[m] > radius_cells * radius_cells:
        return i, j
    return int(ii[m]), int(jj[m])


def _xy(value: Iterable[float], what: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise PlanningError(f"{what} must be two numbers x, y (m), got {value!r}") from None
    if not (np.isfinite(x) and np.isfinite(y)):
        raise PlanningError(f"{what} must be finite, got ({x}, {y})")
    return x, y


def warm_up() -> None:
    """Load (or compile) every compiled core once, e.g. at start-up before the control loop runs.

    Importing the modules already compiles the cores with explicit signatures; this also runs
    them on a tiny map so any lazily compiled helper is ready.
    """
    from agv_runtime.config.sections.planner_global import GlobalPlannerConfig

    occ = np.zeros((8, 8), dtype=np.int8)
    occ[4, 2:6] = 100
    GlobalPlanner(GridMap(occ, 1.0, 0.0, 0.0, name="warm-up"), 0.5, GlobalPlannerConfig()).plan(
        (0.5, 0.5), (6.5, 6.5), extra_obstacles_xy=np.array([[6.5, 2.5]]))
