"""Are a scenario's start and goals somewhere the robot can be? Checked before a run starts.

A start or goal outside the map, or with the robot disk (``robot.radius``) in the map's C-space
(the planner would refuse it: the run would end ``goal_rejected``, or idle to the time limit in
real time) or overlapping an unknown obstacle, is a :class:`ScenarioError` on the scenario key
(``start``, ``goal``, ``goals[k]``) saying why. The C-space is the global planner's own
(:func:`agv_runtime.planning.risk.build_risk_map`, cached per map), so the check agrees with what
the runtime will do. People (dynamic obstacles) move and are not checked. Units: metres, map frame.
"""

from __future__ import annotations

import math

from agv_runtime.devtools.sim.scenario import Scenario, ScenarioError


def check_poses(scn: Scenario, grid, cfg, goals: bool = True) -> None:
    """ScenarioError on the first of start, goals that is outside the map or in an obstacle
    (``goals=False``: the start only, for runs whose goals come from elsewhere)."""
    from agv_runtime.planning.risk import build_risk_map

    radius = cfg.robot.radius
    cspace = build_risk_map(grid, radius, cfg.planner.global_).cspace
    x0, x1, y0, y1 = grid.extent
    points = [("start", (scn.start.x, scn.start.y))]
    keys = scn.goal_keys or tuple(f"goals[{k}]" for k in range(len(scn.goals)))
    if goals:
        points += list(zip(keys, scn.goals))
    for key, (x, y) in points:
        what = "the start" if key == "start" else "the goal"
        i, j = (int(v) for v in grid.world_to_cell(x, y))
        if not grid.in_bounds(i, j):
            raise ScenarioError(scn.path, key, f"{what} ({x:g}, {y:g}) is outside the map {grid.name!r} "
                                f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m)")
        if cspace[j, i]:
            raise ScenarioError(scn.path, key, f"{what} ({x:g}, {y:g}) is inside a map obstacle or within "
                                f"robot.radius {radius:g} m of one (the planner refuses it)")
        hit = _shape_hit(scn, x, y, radius)
        if hit is not None:
            raise ScenarioError(scn.path, key, f"{what} ({x:g}, {y:g}): the robot disk (robot.radius {radius:g} m) "
                                f"overlaps {hit}")


def _shape_hit(scn: Scenario, x: float, y: float, radius: float) -> str | None:
    """The key of the first unknown obstacle the disk at (x, y) cuts into, or None."""
    for key, box in zip(scn.box_keys or [f"unknown_obstacles (box {k})" for k in range(len(scn.boxes))], scn.boxes):
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        dx, dy = x - box.center[0], y - box.center[1]
        lx, ly = c * dx + s * dy, -s * dx + c * dy  # the point in the box's frame
        ex = max(abs(lx) - 0.5 * box.size[0], 0.0)
        ey = max(abs(ly) - 0.5 * box.size[1], 0.0)
        if math.hypot(ex, ey) < radius:
            return key
    for key, circle in zip(scn.circle_keys or [f"unknown_obstacles (circle {k})" for k in range(len(scn.circles))],
                           scn.circles):
        if math.hypot(x - circle.center[0], y - circle.center[1]) < radius + circle.radius:
            return key
    return None
