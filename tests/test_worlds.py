"""Generated worlds: deterministic per (family, seed), solvable by their own computed check, the
check exact at the narrowest passage and failing when the way is closed, the optimal path."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agv_runtime.devtools.sim.overlap import route_overlaps, shape_overlaps
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle
from agv_runtime.devtools.worlds import FAMILIES, generate_world
from agv_runtime.devtools.worlds.base import Draft, Reject, check_solvable, rng_for
from agv_runtime.devtools.worlds.cspace import CHECK_MARGIN, StaticField
from agv_runtime.devtools.worlds.export import scenario_document
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.types import Pose2D

RES = 0.05


def draft_of(w, **change) -> Draft:
    d = Draft(grid=w.grid, start=w.start, goals=w.goals, radius=w.robot_radius, boxes=w.boxes, circles=w.circles,
              dynamic=w.dynamic)
    return dataclasses.replace(d, **change)


@pytest.mark.parametrize("family", FAMILIES)
def test_generation_is_deterministic_and_seeds_differ(family):
    a, b = generate_world(family, 7), generate_world(family, 7)
    assert scenario_document(a, "m.yaml") == scenario_document(b, "m.yaml")
    assert np.array_equal(a.grid.occupancy, b.grid.occupancy) and a.attempt == b.attempt
    assert a.optimal_length_m == b.optimal_length_m and a.params == b.params
    c = generate_world(family, 8)
    assert scenario_document(c, "m.yaml") != scenario_document(a, "m.yaml")
    # Sub-seeds are independent of each other and of the family.
    assert rng_for(family, 7, 0).random() != rng_for(family, 7, 1).random()


def ring(x: float, y: float, half: float) -> tuple[BoxObstacle, ...]:
    """A closed square of thin boxes round (x, y), ``half`` m from it."""
    t = 0.06
    return (BoxObstacle((x, y + half), (2 * half + t, t)), BoxObstacle((x, y - half), (2 * half + t, t)),
            BoxObstacle((x + half, y), (t, 2 * half + t)), BoxObstacle((x - half, y), (t, 2 * half + t)))


@pytest.mark.parametrize("family", FAMILIES)
def test_every_world_passes_its_own_check_and_fails_it_when_the_way_is_closed(family):
    for seed in (0, 1, 2, 10000):
        w = generate_world(family, seed)
        check_r, length = check_solvable(draft_of(w))
        assert check_r == pytest.approx(w.robot_radius + CHECK_MARGIN) == w.check_radius
        assert length == pytest.approx(w.optimal_length_m)
        assert length >= math.hypot(w.goals[0][0] - w.start.x, w.goals[0][1] - w.start.y) - 1e-9
        assert w.time_limit == (100.0 if family == "clutter" else max(60.0, math.ceil(3 * length / 0.5 + 30)))
        for ob in (*w.boxes, *w.circles):
            assert shape_overlaps(w.grid, ob) is None
        for person in w.dynamic:
            assert route_overlaps(w.grid, person) is None
        gx, gy = w.goals[0]
        with pytest.raises(Reject, match="no C-space path"):
            check_solvable(draft_of(w, boxes=w.boxes + ring(gx, gy, w.robot_radius + 0.2)))


def test_doors_fail_the_check_when_one_doorway_is_shut():
    w = generate_world("doors", 3)
    door = w.params["doors"][1]
    plug = BoxObstacle((door["x"] + 0.5 * door["thickness"], door["y"]), (door["thickness"], door["width"] + 0.02))
    check_solvable(draft_of(w))
    with pytest.raises(Reject, match="no C-space path"):
        check_solvable(draft_of(w, boxes=(plug,)))
    # The doorways are as narrow as the family says: 2 (r + 0.05) .. 2 (r + 0.15), on the grid.
    r = w.robot_radius
    assert all(2 * (r + 0.05) - 1e-9 <= d["width"] <= 2 * (r + 0.15) + 1e-9 for d in w.params["doors"])


@pytest.mark.parametrize("family", ["warehouse", "detour"])
def test_unknown_obstacles_sit_on_the_planned_route(family):
    from agv_runtime.devtools.worlds.layouts import PLANNER
    from agv_runtime.planning.global_planner import GlobalPlanner

    for seed in (0, 1, 2):
        w = generate_world(family, seed)
        plan = GlobalPlanner(w.grid, w.robot_radius, PLANNER).plan((w.start.x, w.start.y), w.goals[0])
        empty = GridMap(np.zeros_like(w.grid.occupancy), RES, 0.0, 0.0)
        near = StaticField(empty, w.boxes, w.circles, r_max=2.0)
        d = np.array([near.distance_at(x, y) for x, y in plan.path_xy])
        assert d.min() < w.robot_radius + 0.6, (seed, d.min())  # on or beside the planned path
        if family == "detour":
            assert d.min() < w.robot_radius  # the planned route is blocked


def test_clutter_is_half_mapless_half_mapped_with_a_carved_corridor_where_needed():
    worlds = [generate_world("clutter", s) for s in range(6)]
    for w in worlds:
        if w.params["variant"] == "mapless":
            assert not w.grid.obstacle_mask(True).any() and len(w.boxes) > 20  # walls included
        else:
            assert w.grid.obstacle_mask(True).any() and not w.boxes
        assert w.time_limit == 100.0 and w.static
    assert [w.params["variant"] for w in worlds] == ["mapless", "map"] * 3


# -------------------------------------------------------------------------- the check itself


def brute_distance(grid: GridMap, boxes, circles, x: float, y: float) -> float:
    j, i = np.nonzero(grid.obstacle_mask(True))
    cx, cy = grid.cell_to_world(i, j)
    h = 0.5 * grid.resolution
    d = [np.hypot(np.maximum(np.abs(x - cx) - h, 0), np.maximum(np.abs(y - cy) - h, 0)).min() if i.size else np.inf]
    for b in boxes:
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        px, py = x - b.center[0], y - b.center[1]
        lx, ly = abs(c * px + s * py) - 0.5 * b.size[0], abs(-s * px + c * py) - 0.5 * b.size[1]
        d.append(math.hypot(max(lx, 0.0), max(ly, 0.0)))
    for ci in circles:
        d.append(max(math.hypot(x - ci.center[0], y - ci.center[1]) - ci.radius, 0.0))
    return min(d)


def test_static_field_is_the_exact_distance_to_map_squares_boxes_and_circles():
    rng = np.random.default_rng(4)
    occ = np.where(rng.random((60, 80)) < 0.02, 100, 0).astype(np.int8)
    occ[0, :] = -1  # unknown cells are obstacles too
    g = GridMap(occ, RES, 0.0, 0.0)
    boxes = (BoxObstacle((1.3, 1.1), (0.5, 0.3), 0.4), BoxObstacle((3.0, 2.2), (0.2, 0.9), -1.0))
    circles = (CircleObstacle((2.2, 0.8), 0.15),)
    f = StaticField(g, boxes, circles, spacing=0.025, r_max=0.4)
    L = f.lattice
    for _ in range(300):
        i, j = int(rng.integers(L.nx)), int(rng.integers(L.ny))
        x, y = L.point(i, j)
        assert f.distance[j, i] == pytest.approx(min(brute_distance(g, boxes, circles, float(x), float(y)), 0.4),
                                                 abs=1e-12)


@pytest.mark.parametrize("radius", [0.2, 0.22, 0.25, 0.3])
def test_the_check_passes_the_narrowest_passage_at_any_offset_and_refuses_a_narrower_one(radius):
    # Two unknown boxes across a 4 m wide room leave a gap of width w at an arbitrary position:
    # the families' narrowest passage 2 (r + 0.05) always passes (it leaves a 0.04 m band of
    # lattice centres at distance >= r + 0.03), one narrower than the check disk never does.
    g = GridMap(np.zeros((80, 120), np.int8), RES, 0.0, 0.0)  # 6 x 4 m, open
    rng = np.random.default_rng(int(radius * 100))
    for w, ok in ((2 * (radius + 0.05), True), (2 * (radius + CHECK_MARGIN) - 0.002, False)):
        for _ in range(8):
            y0 = float(rng.uniform(1.2, 2.2))
            lower = BoxObstacle((3.0, y0 / 2 - 0.5), (0.3, y0 + 1.0))  # from below the map up to y0
            upper = BoxObstacle((3.0, y0 + w + 2.0), (0.3, 4.0))  # from y0 + w up beyond the map
            f = StaticField(g, (lower, upper), (), spacing=0.025, r_max=0.5)
            assert f.connected((1.0, 2.0), (5.0, 2.0), radius + CHECK_MARGIN) is ok, (w, y0)


def test_shortest_path_is_straight_in_the_open_and_bends_round_a_wall():
    g = GridMap(np.zeros((80, 120), np.int8), RES, 0.0, 0.0)
    f = StaticField(g, spacing=RES, r_max=0.5)
    length, pts = f.shortest_path((1.0, 1.0), (5.0, 3.0), 0.25)
    assert length == pytest.approx(math.hypot(4.0, 2.0), abs=1e-9) and len(pts) <= 4
    occ = np.zeros((80, 120), np.int8)
    occ[:60, 59:61] = 100  # a wall at x = 2.95..3.05 from y = 0 to 3 m
    f = StaticField(GridMap(occ, RES, 0.0, 0.0), spacing=RES, r_max=1.2)
    length, pts = f.shortest_path((1.0, 1.0), (5.0, 1.0), 0.25)
    # Exact: tangent from the start to the 0.25 m circle round the wall's corner (2.95, 3.0),
    # the arc to its top, 0.1 m along the wall's end, and the mirror image down to the goal.
    d = math.hypot(1.95, 2.0)
    tangent = math.sqrt(d * d - 0.25 ** 2)
    up = math.atan2(-2.0, -1.95) % (2 * math.pi) - math.acos(0.25 / d)  # tangent point, from the corner
    exact = 2 * (tangent + 0.25 * (up - math.pi / 2)) + 0.1
    assert exact - 0.05 < length < exact * 1.02, (length, exact)
    occ[-1, :] = 100  # a top wall: 0.95 m free above the wall's end
    f = StaticField(GridMap(occ, RES, 0.0, 0.0), spacing=RES, r_max=1.2)
    assert f.connected((1.0, 1.0), (5.0, 1.0), 0.45)
    assert not f.connected((1.0, 1.0), (5.0, 1.0), 0.5)  # a 1 m disk does not fit through 0.95 m
    assert f.shortest_path((1.0, 1.0), (5.0, 1.0), 0.6)[0] > length


def test_a_draft_with_its_start_against_an_obstacle_is_rejected():
    g = GridMap(np.zeros((40, 60), np.int8), RES, 0.0, 0.0)
    d = Draft(grid=g, start=Pose2D(1.0, 1.0, 0.0), goals=((2.5, 1.0),), radius=0.25,
              boxes=(BoxObstacle((1.0, 1.45), (0.4, 0.2)),))
    with pytest.raises(Reject, match="within radius"):
        check_solvable(d)
