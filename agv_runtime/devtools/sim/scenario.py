"""Scenario files (YAML) for the simulator, and the run summary.

Format (issue 7; keep it stable, documented in the README)::

    description: free text                      # optional
    map: maps/hall.yaml                         # ROS map_server YAML, relative to this file
    start: [x, y, theta]                        # m, m, rad (map frame)
    goal: [x, y]                                # or
    goals: [[x, y], [x, y]]                     # visited in turn (round trips)
    time_limit: 120                             # s of simulated time
    unknown_obstacles:                          # not in the map; the robot must see them
      - {type: box, center: [x, y], size: [w, h], yaw: 0.0}
      - {type: circle, center: [x, y], radius: 0.3}
    dynamic_obstacles:
      - {type: circle, radius: 0.3, waypoints: [[x, y], ...], speed: 0.5, loop: true, start_time: 0}
    lidar: {frequency: 50, resolution: 0.5, noise_std: 0.01}
    odometry: {scale_std: 0.0, track_bias: 0.02, noise_std: 0.01, slip_rate: 0.2, slip_length: 0.3, slip_gain: 0.3}
    set: {planner.local.goal_tolerance: 0.2}   # config overrides, as --set
    allow_overlap: false                        # true: obstacles may overlap the map (all of them)

``allow_overlap: true`` may also be set on one obstacle (``{type: box, ..., allow_overlap: true}``).
Without it, :func:`load_scenario_map` checks every unknown obstacle and every dynamic obstacle's
whole route against the map's obstacle cells (sim.overlap) and reports the first overlap as a
ScenarioError on that obstacle's key, with the point where it cuts into the map.

``odometry:`` (wheel slip and encoder noise, issue 8) is shorthand for ``set:`` of the
``sim.odometry.*`` config keys (see agv_runtime/config/sections/sim.py); ``lidar.frequency``
and ``lidar.resolution`` also set ``lidar.frequency`` / ``lidar.resolution`` of the runtime's
config, so the runtime expects the scan rate the simulated sensor has.

Every problem is a :class:`ScenarioError` whose message names the file and the key.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from agv_runtime.devtools.sim.raycast import LidarModel
from agv_runtime.devtools.sim.world import BoxObstacle, CircleObstacle, DynamicObstacle, World
from agv_runtime.textfile import TextFileError, read_text, yaml_error_line
from agv_runtime.types import Pose2D


class ScenarioError(ValueError):
    """A scenario file problem, one line: ``<file>: <key>: <what was expected>``."""

    def __init__(self, path: str | Path, key: str, message: str):
        self.path = str(path)
        self.key = key
        self.detail = message
        super().__init__(f"{path}: {key + ': ' if key else ''}{message}")


@dataclass(frozen=True)
class LidarSettings:
    """``lidar:`` of a scenario: scan frequency (Hz, 25 or 50), resolution (deg, 0.25 or 0.5),
    range noise (m, 1 sigma)."""

    frequency: float = 50.0
    resolution: float = 0.5
    noise_std: float = 0.01

    def model(self, **kw) -> LidarModel:
        return LidarModel.lms111(self.resolution, self.frequency, self.noise_std, **kw)


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario. Coordinates in the map frame (m, rad); ``map_path`` absolute."""

    path: Path
    map_path: Path
    start: Pose2D
    goals: tuple[tuple[float, float], ...]
    time_limit: float
    boxes: tuple[BoxObstacle, ...] = ()
    circles: tuple[CircleObstacle, ...] = ()
    dynamic: tuple[DynamicObstacle, ...] = ()
    lidar: LidarSettings = LidarSettings()
    overrides: tuple[tuple[str, Any], ...] = ()
    description: str = ""
    odometry: tuple[tuple[str, float], ...] = ()
    # The YAML key of each box, circle and dynamic obstacle (for messages), and the keys whose
    # overlap with the map was declared intended (allow_overlap: true; "" = the whole scenario).
    box_keys: tuple[str, ...] = ()
    circle_keys: tuple[str, ...] = ()
    dynamic_keys: tuple[str, ...] = ()
    overlap_allowed: frozenset = frozenset()
    # The YAML key of each goal: ("goal",) or ("goals[0]", "goals[1]", ...).
    goal_keys: tuple[str, ...] = ()

    def config_arguments(self) -> list[str]:
        """Every config override the scenario implies, as ``--set`` strings, in the order they
        apply: its LiDAR's frequency and resolution, its ``odometry:`` keys (``sim.odometry.*``),
        then its own ``set:`` (which may override either)."""
        out = [f"lidar.frequency={json.dumps(self.lidar.frequency)}",
               f"lidar.resolution={json.dumps(self.lidar.resolution)}"]
        out += [f"sim.odometry.{k}={json.dumps(v)}" for k, v in self.odometry]
        return out + self.set_arguments()

    @property
    def name(self) -> str:
        return self.path.stem

    def set_arguments(self) -> list[str]:
        """The ``set:`` overrides as ``--set`` strings (``dotted.key=<JSON value>``)."""
        return [f"{k}={json.dumps(v)}" for k, v in self.overrides]

    def world(self, grid, unknown_is_obstacle: bool = True) -> World:
        """The simulated world of this scenario on the (already loaded) ``grid``."""
        return World(grid, self.boxes, self.circles, self.dynamic, unknown_is_obstacle)


TOP_KEYS = ("description", "map", "start", "goal", "goals", "time_limit", "unknown_obstacles",
            "dynamic_obstacles", "lidar", "odometry", "set", "allow_overlap")
ODOMETRY_KEYS = ("scale_std", "track_bias", "noise_std", "slip_rate", "slip_length", "slip_gain")


class _Reader:
    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, message: str):
        raise ScenarioError(self.path, key, message)

    def mapping(self, value: Any, key: str, known: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"expected a mapping, got {value!r}")
        for k in value:
            if k not in known:
                self.fail(_join(key, str(k)), f"unknown key (known keys here: {', '.join(known)})")
        for k in required:
            if k not in value:
                self.fail(_join(key, k), "required key is missing")
        return value

    def number(self, value: Any, key: str, *, ge: float | None = None, gt: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(key, f"expected a finite number, got {value!r}")
        v = float(value)
        if ge is not None and v < ge:
            self.fail(key, f"expected a number >= {ge}, got {value!r}")
        if gt is not None and v <= gt:
            self.fail(key, f"expected a number > {gt}, got {value!r}")
        return v

    def vector(self, value: Any, key: str, n: int, **kw) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            self.fail(key, f"expected a list of {n} numbers, got {value!r}")
        return tuple(self.number(v, f"{key}[{k}]", **kw) for k, v in enumerate(value))

    def point(self, value: Any, key: str, **kw: Any) -> tuple[float, float]:
        """``[x, y]``: :meth:`vector` of two."""
        x, y = self.vector(value, key, 2, **kw)
        return x, y

    def boolean(self, value: Any, key: str) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false, got {value!r}")
        return value

    def choice(self, value: Any, key: str, options: tuple) -> Any:
        if isinstance(value, bool) or value not in options:
            self.fail(key, f"expected one of {', '.join(repr(o) for o in options)}, got {value!r}")
        return value

    def items(self, value: Any, key: str) -> list:
        if value is None:
            return []
        if not isinstance(value, list):
            self.fail(key, f"expected a list, got {value!r}")
        return value


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` naming file and key."""
    path = Path(path)
    try:
        text = read_text(path, "scenario file")
    except TextFileError as exc:
        raise ScenarioError(path, "", str(exc)) from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(path, "", yaml_error_line(exc)) from None
    return parse_scenario(raw, path)


def parse_scenario(raw: Any, path: str | Path) -> Scenario:
    """Validate an already-parsed YAML document ``raw`` that came from ``path``."""
    path = Path(path)
    r = _Reader(path)
    if raw is None:
        raw = {}
    r.mapping(raw, "", TOP_KEYS, required=("map", "start", "time_limit"))

    if not isinstance(raw["map"], str) or not raw["map"]:
        r.fail("map", f"expected a path to a map YAML file, got {raw['map']!r}")
    map_path = Path(raw["map"])
    if not map_path.is_absolute():
        map_path = path.resolve().parent / map_path
    if not map_path.is_file():
        r.fail("map", f"map file not found: {map_path}")

    sx, sy, sth = r.vector(raw["start"], "start", 3)
    if ("goal" in raw) == ("goals" in raw):
        r.fail("goal", "give exactly one of 'goal: [x, y]' or 'goals: [[x, y], ...]'")
    if "goal" in raw:
        goals: tuple[tuple[float, float], ...] = (r.point(raw["goal"], "goal"),)
    else:
        lst = r.items(raw["goals"], "goals")
        if not lst:
            r.fail("goals", "expected at least one goal")
        goals = tuple(r.point(g, f"goals[{k}]") for k, g in enumerate(lst))
    time_limit = r.number(raw["time_limit"], "time_limit", gt=0.0)

    boxes: list[BoxObstacle] = []
    circles: list[CircleObstacle] = []
    box_keys: list[str] = []
    circle_keys: list[str] = []
    allowed: set[str] = set()
    if r.boolean(raw.get("allow_overlap", False), "allow_overlap"):
        allowed.add("")
    for k, ob in enumerate(r.items(raw.get("unknown_obstacles"), "unknown_obstacles")):
        key = f"unknown_obstacles[{k}]"
        if not isinstance(ob, dict) or "type" not in ob:
            r.fail(key, "expected a mapping with 'type: box' or 'type: circle'")
        kind = r.choice(ob["type"], f"{key}.type", ("box", "circle"))
        if r.boolean(ob.get("allow_overlap", False), f"{key}.allow_overlap"):
            allowed.add(key)
        if kind == "box":
            r.mapping(ob, key, ("type", "center", "size", "yaw", "allow_overlap"), required=("center", "size"))
            box_keys.append(key)
            boxes.append(BoxObstacle(
                r.point(ob["center"], f"{key}.center"),
                r.point(ob["size"], f"{key}.size", gt=0.0),
                r.number(ob.get("yaw", 0.0), f"{key}.yaw"),
            ))
        else:
            r.mapping(ob, key, ("type", "center", "radius", "allow_overlap"), required=("center", "radius"))
            circle_keys.append(key)
            circles.append(CircleObstacle(
                r.point(ob["center"], f"{key}.center"),
                r.number(ob["radius"], f"{key}.radius", gt=0.0),
            ))

    dynamic: list[DynamicObstacle] = []
    dynamic_keys: list[str] = []
    for k, ob in enumerate(r.items(raw.get("dynamic_obstacles"), "dynamic_obstacles")):
        key = f"dynamic_obstacles[{k}]"
        r.mapping(ob, key, ("type", "radius", "waypoints", "speed", "loop", "start_time", "allow_overlap"),
                  required=("radius", "waypoints", "speed"))
        if r.boolean(ob.get("allow_overlap", False), f"{key}.allow_overlap"):
            allowed.add(key)
        dynamic_keys.append(key)
        r.choice(ob.get("type", "circle"), f"{key}.type", ("circle",))
        wps = r.items(ob["waypoints"], f"{key}.waypoints")
        if not wps:
            r.fail(f"{key}.waypoints", "expected at least one waypoint [x, y]")
        dynamic.append(DynamicObstacle(
            radius=r.number(ob["radius"], f"{key}.radius", gt=0.0),
            waypoints=tuple(r.point(w, f"{key}.waypoints[{n}]") for n, w in enumerate(wps)),
            speed=r.number(ob["speed"], f"{key}.speed", ge=0.0),
            loop=r.boolean(ob.get("loop", False), f"{key}.loop"),
            start_time=r.number(ob.get("start_time", 0.0), f"{key}.start_time", ge=0.0),
        ))

    lidar = LidarSettings()
    if raw.get("lidar") is not None:
        li = r.mapping(raw["lidar"], "lidar", ("frequency", "resolution", "noise_std"))
        lidar = LidarSettings(
            frequency=float(r.choice(li.get("frequency", 50.0), "lidar.frequency", (25, 50, 25.0, 50.0))),
            resolution=float(r.choice(li.get("resolution", 0.5), "lidar.resolution", (0.25, 0.5))),
            noise_std=r.number(li.get("noise_std", lidar.noise_std), "lidar.noise_std", ge=0.0),
        )

    odometry: list[tuple[str, float]] = []
    if raw.get("odometry") is not None:
        od = r.mapping(raw["odometry"], "odometry", ODOMETRY_KEYS)
        for name in ODOMETRY_KEYS:
            if name in od:
                odometry.append((name, r.number(od[name], f"odometry.{name}", ge=None if name == "track_bias" else 0.0)))

    overrides: list[tuple[str, Any]] = []
    if raw.get("set") is not None:
        st = raw["set"]
        if not isinstance(st, dict):
            r.fail("set", f"expected a mapping of dotted.key: value, got {st!r}")
        for k, v in st.items():
            if not isinstance(k, str) or not k or any(not part for part in k.split(".")):
                r.fail("set", f"bad config key {k!r} (expected dotted.key)")
            overrides.append((k, v))

    desc = raw.get("description", "")
    if not isinstance(desc, str):
        r.fail("description", f"expected a string, got {desc!r}")

    return Scenario(
        path=path, map_path=map_path, start=Pose2D(sx, sy, sth), goals=goals, time_limit=time_limit,
        boxes=tuple(boxes), circles=tuple(circles), dynamic=tuple(dynamic), lidar=lidar,
        overrides=tuple(overrides), description=desc, odometry=tuple(odometry),
        box_keys=tuple(box_keys), circle_keys=tuple(circle_keys), dynamic_keys=tuple(dynamic_keys),
        overlap_allowed=frozenset(allowed),
        goal_keys=("goal",) if "goal" in raw else tuple(f"goals[{k}]" for k in range(len(goals))),
    )


def scenario_config(scn: Scenario, config_path: str | Path | None = None, extra_overrides=()):
    """The runtime Config for ``scn``: ``config_path`` (or defaults) + the scenario's implied
    keys and ``set:`` (:meth:`Scenario.config_arguments`) + ``extra_overrides`` (``--set``
    strings). A bad override is a ScenarioError on ``set.<key>`` (or ``odometry.<key>``)."""
    from agv_runtime.config import ConfigError, load_config

    try:
        return load_config(config_path, [*scn.config_arguments(), *extra_overrides])
    except ConfigError as exc:
        own = {k for k, _ in scn.overrides} | {f"sim.odometry.{k}" for k, _ in scn.odometry}
        hit = next((k for k in own if exc.key == k or exc.key.startswith(k + ".") or k.startswith(exc.key + ".")), None)
        if hit is not None:
            where = f"set.{hit}" if hit in {k for k, _ in scn.overrides} else hit.replace("sim.", "", 1)
            raise ScenarioError(scn.path, where, exc.detail) from None
        raise


def load_scenario_map(scn: Scenario, check_overlap: bool = True):
    """The scenario's GridMap via agv_runtime.planning.map_io.load_map (the global-planner
    issue's loader); with ``check_overlap``, :func:`check_map_overlap` on it."""
    from agv_runtime.planning.map_io import load_map  # noqa: PLC0415 - lands with issue 2

    grid = load_map(scn.map_path)
    if check_overlap:
        check_map_overlap(scn, grid)
    return grid


def check_map_overlap(scn: Scenario, grid) -> None:
    """ScenarioError on the first unknown obstacle, or dynamic obstacle anywhere on its route,
    that cuts into the map's obstacles (sim.overlap), unless the scenario or that obstacle says
    ``allow_overlap: true``."""
    from agv_runtime.devtools.sim.overlap import route_overlaps, shape_overlaps

    if "" in scn.overlap_allowed:
        return
    shapes = [*zip(scn.box_keys or [f"unknown_obstacles[box {k}]" for k in range(len(scn.boxes))], scn.boxes),
              *zip(scn.circle_keys or [f"unknown_obstacles[circle {k}]" for k in range(len(scn.circles))],
                   scn.circles)]
    for key, shape in sorted(shapes, key=lambda kv: kv[0]):
        if key in scn.overlap_allowed:
            continue
        hit = shape_overlaps(grid, shape)
        if hit is not None:
            raise ScenarioError(scn.path, key, f"overlaps a map obstacle at ({hit[0]:.2f}, {hit[1]:.2f}) "
                                "(move it, or set allow_overlap: true if intended)")
    keys = scn.dynamic_keys or [f"dynamic_obstacles[{k}]" for k in range(len(scn.dynamic))]
    for key, ob in zip(keys, scn.dynamic):
        if key in scn.overlap_allowed:
            continue
        hit = route_overlaps(grid, ob)
        if hit is not None:
            raise ScenarioError(scn.path, f"{key}.waypoints",
                                f"the route walks through a map obstacle at ({hit[0]:.2f}, {hit[1]:.2f}) "
                                "(move it, or set allow_overlap: true if intended)")


@dataclass
class SimSummary:
    """What a run reports (``--json`` keys, in this order; issue 7).

    time_s: simulated seconds until the last goal was reached (or the run ended);
    path_length_m: driven distance of the disk centre; min_clearance_m: smallest disk clearance
    seen (negative = overlap); ticks: control periods run; tick_ms_p50/p99: wall-clock compute
    time of the controller per tick (the only figures that are not deterministic); replans:
    global replans the controller made; stop_events: times the safety layer forced a stop.
    ``to_json`` adds ``collision_moving`` from ``extra`` (issue 12): at the first contact, was
    the robot moving (true or commanded linear speed above 0.02 m/s, see sim.contact), null
    without a collision or where the runner does not tell.
    """

    reached: bool
    collision: bool
    time_s: float
    path_length_m: float
    min_clearance_m: float
    ticks: int
    tick_ms_p50: float
    tick_ms_p99: float
    replans: int
    stop_events: int
    extra: dict = field(default_factory=dict)

    JSON_KEYS = ("reached", "collision", "time_s", "path_length_m", "min_clearance_m", "ticks",
                 "tick_ms_p50", "tick_ms_p99", "replans", "stop_events")
    EXTRA_JSON_KEYS = ("collision_moving",)  # added after the issue-7 keys, read from ``extra``

    def to_json(self) -> dict:
        """The issue's JSON object (finite floats; an infinite clearance becomes null)."""
        out: dict[str, Any] = {}
        for k in self.JSON_KEYS:
            v = getattr(self, k)
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            out[k] = v
        for k in self.EXTRA_JSON_KEYS:
            out[k] = (self.extra or {}).get(k)
        return out
