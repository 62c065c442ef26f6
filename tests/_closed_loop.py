"""A tiny closed loop for planner tests: a unicycle, a grid world and a ray-cast LiDAR.

Not the simulator (agv_runtime/devtools/sim): just enough physics to exercise HybridPlanner in a test. The world
grid holds what the LiDAR sees (map + unknown obstacles); the planner gets only the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.hybrid import PlannerStatus
from agv_runtime.types import Pose2D, Scan

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Plan:
    """Duck-typed stand-in for GlobalPlan (the fields HybridPlanner reads)."""

    path_xy: np.ndarray
    key_point_indices: np.ndarray
    key_points_xy: np.ndarray


def polyline_plan(corners, step=0.05) -> Plan:
    nodes = [np.asarray(corners[0], float)]
    idx = [0]
    for a, b in zip(corners[:-1], corners[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(round(float(np.hypot(*(b - a))) / step)))
        nodes.extend(a + (b - a) * k / n for k in range(1, n + 1))
        idx.append(len(nodes) - 1)
    path = np.array(nodes)
    return Plan(path, np.array(idx), path[np.array(idx)])


@dataclass
class World:
    """Occupancy (bool [ny, nx]) at ``res`` m per cell, origin (0, 0)."""

    occ: np.ndarray
    res: float
    cells_xy: np.ndarray = field(init=False)

    def __post_init__(self):
        j, i = np.nonzero(self.occ)
        self.cells_xy = np.stack([(i + 0.5) * self.res, (j + 0.5) * self.res], axis=1)

    @classmethod
    def box(cls, width, height, res=0.05) -> World:
        occ = np.zeros((int(round(height / res)), int(round(width / res))), bool)
        occ[0, :] = occ[-1, :] = True
        occ[:, 0] = occ[:, -1] = True
        return cls(occ, res)

    def add_rect(self, x0, x1, y0, y1) -> None:
        r = self.res
        self.occ[int(round(y0 / r)):int(round(y1 / r)), int(round(x0 / r)):int(round(x1 / r))] = True
        self.__post_init__()

    def copy(self) -> World:
        return World(self.occ.copy(), self.res)

    def grid(self) -> GridMap:
        return GridMap(np.where(self.occ, 100, 0).astype(np.int8), self.res, 0.0, 0.0)

    def clearance(self, x, y) -> float:
        """Distance (m) from (x, y) to the nearest obstacle cell's square."""
        h = 0.5 * self.res
        dx = np.maximum(np.abs(self.cells_xy[:, 0] - x) - h, 0.0)
        dy = np.maximum(np.abs(self.cells_xy[:, 1] - y) - h, 0.0)
        return float(np.sqrt(np.min(dx * dx + dy * dy)))

    def scan(self, pose: Pose2D, t: float, angles: np.ndarray, range_max: float = 20.0) -> Scan:
        """Ray-march every beam at res / 2 steps (vectorised over beams and samples)."""
        s = np.arange(0.5 * self.res, min(range_max, self.occ.shape[0] * self.res + self.occ.shape[1] * self.res),
                      0.5 * self.res)
        a = angles + pose.theta
        i = np.floor((pose.x + np.cos(a)[:, None] * s[None, :]) / self.res).astype(np.int64)
        j = np.floor((pose.y + np.sin(a)[:, None] * s[None, :]) / self.res).astype(np.int64)
        ny, nx = self.occ.shape
        out = (i < 0) | (i >= nx) | (j < 0) | (j >= ny)
        hit = out | self.occ[np.clip(j, 0, ny - 1), np.clip(i, 0, nx - 1)]
        first = np.argmax(hit, axis=1)
        r = np.where(hit.any(axis=1), s[first], math.inf)
        return Scan.from_ranges(t, float(angles[0]), float(angles[1] - angles[0]), r, range_max=range_max)


def unicycle(pose: Pose2D, v: float, omega: float, dt: float) -> Pose2D:
    """Exact arc integration of (v, omega) over dt."""
    if abs(omega) < 1e-12:
        return Pose2D(pose.x + v * dt * math.cos(pose.theta), pose.y + v * dt * math.sin(pose.theta), pose.theta)
    th = pose.theta + omega * dt
    return Pose2D(pose.x + v / omega * (math.sin(th) - math.sin(pose.theta)),
                  pose.y - v / omega * (math.cos(th) - math.cos(pose.theta)),
                  math.atan2(math.sin(th), math.cos(th)))


@dataclass
class Run:
    commands: list
    diagnostics: list
    poses: list
    min_clearance: float
    steps: int


def run_loop(planner, world: World, pose: Pose2D, max_steps: int, angles=None, on_step=None) -> Run:
    """Scan -> step -> integrate until goal_reached or ``max_steps``; ``on_step(k, result)`` is
    called every period and ends the run early by returning True."""
    if angles is None:
        angles = (-135.0 + np.arange(271)) * DEG
    dt = planner.period
    cmds, diags, poses = [], [], [pose]
    clear = world.clearance(pose.x, pose.y)
    k = 0
    for k in range(max_steps):
        t = k * dt
        res = planner.step(world.scan(pose, t, angles), pose, t)
        cmds.append((res.command.v, res.command.omega))
        diags.append(res.diagnostics)
        stop = on_step(k, res) if on_step is not None else False
        if res.diagnostics.status is PlannerStatus.GOAL_REACHED or stop:
            break
        pose = unicycle(pose, res.command.v, res.command.omega, dt)
        poses.append(pose)
        clear = min(clear, world.clearance(pose.x, pose.y))
    return Run(cmds, diags, poses, clear, k + 1)
