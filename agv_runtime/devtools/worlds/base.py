"""What every world family shares: the generated world, seeding, the map canvas, the checks.

A family is a function ``build(rng, seed) -> Draft`` that draws one candidate world from a
seeded :class:`numpy.random.Generator`. :func:`generate` turns drafts into a
:class:`GeneratedWorld`: attempt ``a`` of world ``seed`` draws from
``SeedSequence([family id, seed, a])``; a draft that fails a check (an obstacle or a person's
route overlapping the map, no C-space path in the true world, a family's own condition) is
dropped and attempt ``a + 1`` is drawn, so the same (family, seed) always gives the same world
bit for bit. Generation does not read the runtime config: the robot radius is part of the world
(written as the scenario's ``set: {robot.radius: ...}``) and time limits use the nominal
:data:`NOMINAL_V_MAX`. Units: metres, radians, seconds; map frame (REP-103).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agv_runtime.devtools.sim.overlap import route_overlaps, shape_overlaps
from agv_runtime.devtools.sim.scenario import LidarSettings, Scenario
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.devtools.worlds.cspace import CHECK_MARGIN, StaticField
from agv_runtime.planning.grid_map import OCCUPIED, GridMap
from agv_runtime.types import Pose2D

RES = 0.05  # m per map cell of every generated map
WALL = 0.2  # m, outer wall thickness
NOMINAL_V_MAX = 0.5  # m/s: the sim config's robot.v_max, used for time limits
DEFAULT_RADIUS = 0.25  # m: robot.radius of the sim config
MAX_ATTEMPTS = 64
FAMILY_IDS = {"warehouse": 1, "people": 2, "clutter": 3, "detour": 4, "doors": 5}


class Reject(Exception):
    """A draft that fails a check; the generator moves on to the next sub-seed."""


class GenerationError(RuntimeError):
    """No acceptable draft within :data:`MAX_ATTEMPTS` sub-seeds (a family bug, never expected)."""


def snap(v: float) -> float:
    """``v`` (m) rounded to the map grid, so rectangles drawn from it are exact cell squares."""
    return round(round(v / RES) * RES, 6)


class Canvas:
    """A map being drawn: occupancy int8 [ny, nx] at :data:`RES` with the origin at (0, 0).
    Rectangles are given in metres on the grid (use :func:`snap`); cell (i, j) covers
    [i * RES, (i + 1) * RES) x [j * RES, (j + 1) * RES)."""

    def __init__(self, width: float, height: float):
        self.width = snap(width)
        self.height = snap(height)
        self.occ = np.zeros((int(round(self.height / RES)), int(round(self.width / RES))), dtype=np.int8)

    def rect(self, x0: float, y0: float, x1: float, y1: float, value: int = OCCUPIED) -> None:
        i0, i1 = sorted((int(round(x0 / RES)), int(round(x1 / RES))))
        j0, j1 = sorted((int(round(y0 / RES)), int(round(y1 / RES))))
        ny, nx = self.occ.shape
        self.occ[max(j0, 0):min(j1, ny), max(i0, 0):min(i1, nx)] = value

    def clear(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.rect(x0, y0, x1, y1, 0)

    def border(self, t: float = WALL) -> None:
        w, h = self.width, self.height
        self.rect(0, 0, w, t)
        self.rect(0, h - t, w, h)
        self.rect(0, 0, t, h)
        self.rect(w - t, 0, w, h)

    def grid(self, name: str) -> GridMap:
        return GridMap(self.occ.copy(), RES, 0.0, 0.0, name=name)


@dataclass
class Draft:
    """One candidate world as a family draws it (see :func:`generate`)."""

    grid: GridMap
    start: Pose2D
    goals: tuple[tuple[float, float], ...]
    radius: float = DEFAULT_RADIUS
    boxes: tuple[BoxObstacle, ...] = ()
    circles: tuple[CircleObstacle, ...] = ()
    dynamic: tuple[DynamicObstacle, ...] = ()
    params: dict = field(default_factory=dict)
    description: str = ""
    time_limit: float | None = None  # None: max(60, 3 x optimal + 30) s
    static: bool = True  # True: a static family (time / optimal is reported)


@dataclass(frozen=True, eq=False)
class GeneratedWorld:
    """A generated, checked world: everything a scenario file holds, plus how it was made.

    ``optimal_length_m``: the near-any-angle shortest C-space path through start and goals in
    the true static world (cspace.StaticField.shortest_path, radius = robot radius);
    ``check_radius``: the disk radius the solvability check used (robot radius +
    cspace.CHECK_MARGIN); ``attempt``: the sub-seed that passed; ``rejected``: why earlier
    sub-seeds were dropped.
    """

    family: str
    seed: int
    attempt: int
    grid: GridMap
    start: Pose2D
    goals: tuple[tuple[float, float], ...]
    time_limit: float
    robot_radius: float
    boxes: tuple[BoxObstacle, ...]
    circles: tuple[CircleObstacle, ...]
    dynamic: tuple[DynamicObstacle, ...]
    optimal_length_m: float
    check_radius: float
    static: bool
    params: dict
    description: str
    rejected: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return world_name(self.family, self.seed)

    @property
    def overrides(self) -> tuple[tuple[str, Any], ...]:
        """The scenario's ``set:``: the robot radius, always written so the world carries it."""
        return (("robot.radius", self.robot_radius),)

    def optimal_time(self, v_max: float = NOMINAL_V_MAX) -> float:
        """Optimal time (s): optimal length / ``v_max`` (m/s)."""
        return self.optimal_length_m / v_max

    def world(self) -> World:
        return World(self.grid, self.boxes, self.circles, self.dynamic)

    def scenario(self, path: str | Path | None = None, map_path: str | Path | None = None) -> Scenario:
        """The world as a :class:`Scenario` (in memory unless ``path`` names its exported file)."""
        p = Path(path) if path is not None else Path(f"<generated>/{self.name}.yaml")
        m = Path(map_path) if map_path is not None else p.with_name(f"{self.name}_map.yaml")
        return Scenario(path=p, map_path=m, start=self.start, goals=self.goals, time_limit=self.time_limit,
                        boxes=self.boxes, circles=self.circles, dynamic=self.dynamic, lidar=LidarSettings(),
                        overrides=self.overrides, description=self.description)


def world_name(family: str, seed: int) -> str:
    return f"{family}-{seed:05d}"


def rng_for(family: str, seed: int, attempt: int) -> np.random.Generator:
    """The generator of attempt ``attempt`` of world ``seed`` of ``family``."""
    return np.random.default_rng(np.random.SeedSequence([FAMILY_IDS[family], int(seed), int(attempt)]))


def pick_radius(rng: np.random.Generator, nominal: float = DEFAULT_RADIUS, lo: float = 0.2, hi: float = 0.3,
                fraction: float = 0.25) -> float:
    """``nominal`` for most worlds; a radius drawn from [lo, hi] (to the cm) in ``fraction`` of
    them, so nothing gets tuned to one size."""
    if rng.random() < fraction:
        return round(float(rng.uniform(lo, hi)), 2)
    return nominal


def default_time_limit(optimal_length_m: float) -> float:
    """max(60, 3 x optimal time + 30) s at :data:`NOMINAL_V_MAX`, rounded up to whole seconds."""
    return float(math.ceil(max(60.0, 3.0 * optimal_length_m / NOMINAL_V_MAX + 30.0)))


def check_overlaps(draft: Draft) -> None:
    """Reject a draft whose unknown obstacles or people overlap the map's obstacles (the same
    check the scenario loader makes), or whose people walk through an unknown obstacle or
    start/goal area."""
    grid = draft.grid
    for k, ob in enumerate((*draft.boxes, *draft.circles)):
        hit = shape_overlaps(grid, ob)
        if hit is not None:
            raise Reject(f"obstacle {k} overlaps the map at ({hit[0]:.2f}, {hit[1]:.2f})")
    static = World(grid.__class__(np.zeros_like(grid.occupancy), grid.resolution, grid.origin_x, grid.origin_y),
                   draft.boxes, draft.circles)
    for k, d in enumerate(draft.dynamic):
        hit = route_overlaps(grid, d)
        if hit is not None:
            raise Reject(f"person {k} walks through the map at ({hit[0]:.2f}, {hit[1]:.2f})")
        if draft.boxes or draft.circles:
            hit = route_overlaps(grid, d, world=static)
            if hit is not None:
                raise Reject(f"person {k} walks through an unknown obstacle at ({hit[0]:.2f}, {hit[1]:.2f})")


def check_solvable(draft: Draft) -> tuple[float, float]:
    """(check radius, optimal length): reject a draft without a C-space path for a disk of
    robot radius + CHECK_MARGIN through start and every goal in the true static world."""
    check_r = draft.radius + CHECK_MARGIN
    legs = [(draft.start.x, draft.start.y), *draft.goals]
    fine = StaticField(draft.grid, draft.boxes, draft.circles, spacing=0.5 * RES, r_max=check_r + 0.1)
    for x, y in legs:
        if fine.distance_at(x, y) < draft.radius + 0.1:
            raise Reject(f"({x:.2f}, {y:.2f}) is within radius + 0.1 m of an obstacle")
    for a, b in zip(legs[:-1], legs[1:]):
        if not fine.connected(a, b, check_r):
            raise Reject(f"no C-space path (radius {check_r:.2f} m) from ({a[0]:.2f}, {a[1]:.2f}) "
                         f"to ({b[0]:.2f}, {b[1]:.2f})")
    coarse = StaticField(draft.grid, draft.boxes, draft.circles, spacing=RES, r_max=check_r + 0.05)
    total = 0.0
    for a, b in zip(legs[:-1], legs[1:]):
        length, _ = coarse.shortest_path(a, b, draft.radius)
        if not math.isfinite(length):
            raise Reject(f"no optimal path from ({a[0]:.2f}, {a[1]:.2f}) to ({b[0]:.2f}, {b[1]:.2f})")
        total += length
    return check_r, total


def generate(family: str, seed: int, build: Callable[[np.random.Generator, int], Draft],
             extra_check: Callable[[Draft], None] | None = None) -> GeneratedWorld:
    """The world ``seed`` of ``family``: the first sub-seed whose draft passes every check."""
    rejected: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        rng = rng_for(family, seed, attempt)
        try:
            draft = build(rng, seed)
            check_overlaps(draft)
            check_r, optimal = check_solvable(draft)
            if extra_check is not None:
                extra_check(draft)
        except Reject as exc:
            rejected.append(f"attempt {attempt}: {exc}")
            continue
        limit = draft.time_limit if draft.time_limit is not None else default_time_limit(optimal)
        desc = (f"generated {family} world, seed {seed} (attempt {attempt}): {draft.description}; "
                f"optimal path {optimal:.2f} m")
        grid = GridMap(draft.grid.occupancy, draft.grid.resolution, draft.grid.origin_x, draft.grid.origin_y,
                       name=world_name(family, seed))
        return GeneratedWorld(
            family=family, seed=int(seed), attempt=attempt, grid=grid, start=draft.start,
            goals=tuple((float(x), float(y)) for x, y in draft.goals), time_limit=float(limit),
            robot_radius=float(draft.radius), boxes=tuple(draft.boxes), circles=tuple(draft.circles),
            dynamic=tuple(draft.dynamic), optimal_length_m=float(optimal), check_radius=float(check_r),
            static=draft.static, params=dict(draft.params), description=desc, rejected=tuple(rejected))
    raise GenerationError(f"{family} seed {seed}: no acceptable world in {MAX_ATTEMPTS} attempts "
                          f"(last: {rejected[-1] if rejected else '?'})")
