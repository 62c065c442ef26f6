"""`planner.memory.*`, `planner.motion.*`, `planner.recovery.*`: the layers of the robust profile.

The paper's method (safe A*, key points, adaptive window, switching) stays the core of both
profiles; ``planner.profile: robust`` (the default) adds an obstacle memory marked and cleared by
the scans, a candidate-motion layer that scores short rollouts against the memory, the scan and
the predicted positions of tracked people, periodic replanning on the memory, and recoveries with
a budget. ``planner.profile: paper`` is the paper's reading alone. Units: metres, seconds,
radians, m/s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class MemoryConfig:
    """`planner.memory.*`: the obstacle layer over the map (marked by returns, cleared by rays)."""

    hit: int = spec(4, ge=1, le=100, doc="evidence added to a cell holding a return")
    miss: int = spec(1, ge=0, le=100, doc="evidence removed from a cell a ray passes through")
    max_evidence: int = spec(8, ge=1, le=120, doc="evidence is capped here (how many clear passes undo a wall)")
    occupied: int = spec(
        3, ge=1, le=120, doc="a cell with at least this much evidence is an obstacle (hit >= occupied: one return marks it)"
    )
    mark_range: float = spec(8.0, gt=0.0, doc="returns farther than this (m) do not mark; rays clear up to here at most")
    clear_invalid: bool = spec(
        False, doc="clear along beams with no return up to mark_range (off: a black or glass surface gives no echo)"
    )
    clear_stop: float = spec(
        0.08, ge=0.0, doc="rays stop clearing this far (m) short of their return (grazing rays do not erode edges)"
    )
    map_tolerance: float = spec(
        0.15, ge=0.0, doc="a return within this distance (m) of a map obstacle is the map's and is not remembered"
    )
    local_radius: float = spec(3.5, gt=0.0, doc="memory cells within this radius (m) feed the local planner")
    explain_age: float = spec(
        0.5, ge=0.0, doc="a cluster of returns mostly in cells the memory has held occupied this long (s) is static "
        "structure and is not tracked (a remembered post seen from a moving robot makes no false track); 0 = only "
        "the map explains returns"
    )
    explain_radius: float = spec(
        0.05, ge=0.0, doc="a return this close (m) to such a cell counts as in it (the newly seen face of a remembered "
        "post)"
    )

    def validate(self) -> None:
        if self.occupied > self.max_evidence:
            raise ConfigError("occupied", f"expected <= max_evidence ({self.max_evidence}), got {self.occupied}")


@dataclass(frozen=True)
class MotionConfig:
    """`planner.motion.*`: the candidate-motion layer after the adaptive window (robust profile).

    Each period, arcs of constant curvature at several speeds (forward, stop, turn in place, a
    slow reverse) are rolled out for ``horizon`` seconds with the acceleration limits, checked
    exactly against the obstacle points (scan, memory, map) with a margin that grows with speed,
    and against the predicted positions of moving tracks, and scored: progress to a carrot on the
    global path, distance to the path, heading, clearance, speed, closeness to the paper's
    command. The best admissible one is commanded.
    """

    horizon: float = spec(3.0, gt=0.0, doc="rollout length (s)")
    dt: float = spec(0.1, gt=0.0, doc="rollout step (s) for the path, progress and people checks")
    speeds: int = spec(6, ge=2, le=20, doc="forward speeds sampled in (0, robot.v_max], besides the 0.05 m/s creep")
    curvatures: tuple[float, ...] = spec(
        (0.0, 0.3, -0.3, 0.7, -0.7, 1.2, -1.2, 2.0, -2.0, 3.2, -3.2, 5.0, -5.0),
        doc="arc curvatures (1/m, + left) of the forward candidates; a speed whose turn rate would exceed "
        "robot.omega_max on an arc is left out",
    )
    turn_rates: int = spec(9, ge=3, le=41, doc="turn-in-place rates sampled in [-robot.omega_max, robot.omega_max] (odd)")
    reverse_speed: float = spec(0.15, ge=0.0, doc="speed (m/s) of the reverse candidates (0: never reverse)")
    contact_margin: float = spec(
        0.01, ge=0.0, doc="a motion is ruled out when it would bring the disk this close (m) to a point"
    )
    margin_min: float = spec(
        0.02, ge=0.0, doc="clearance (m) beyond robot.radius below which the robot only creeps (0.05 m/s)"
    )
    margin_per_speed: float = spec(
        0.1, ge=0.0, doc="the clearance needed grows by this (s) times the speed (m/s): v <= (c - margin_min) / this"
    )
    reaction_time: float = spec(0.15, ge=0.0, doc="the robot keeps going this long (s) before it brakes")
    stop_margin: float = spec(
        0.05, ge=0.0, doc="free travel (m) a motion must leave beyond its reaction and braking distance"
    )
    brake_decel: float = spec(1.0, gt=0.0, doc="deceleration (m/s^2) assumed for a stop before an obstacle")
    people_margin: float = spec(0.15, ge=0.0, doc="clearance (m) kept from a tracked person's predicted disk")
    people_hard_time: float = spec(2.0, gt=0.0, doc="a predicted contact sooner than this (s) rules a motion out")
    people_growth: float = spec(0.1, ge=0.0, doc="a predicted person's disk grows by this (m/s) with lookahead")
    walkway_memory: float = spec(
        8.0, gt=0.0, doc="a tracked person's walkway is the line their positions of the last this many seconds cover"
    )
    walkway_min_length: float = spec(1.0, gt=0.0, doc="positions spanning less than this (m) make no walkway")
    walkway_stop_time: float = spec(
        5.0, ge=0.0, doc="a motion never ends standing where a person, walking their walkway either way, can be "
        "within this (s); 0 = no walkways at all (constant-velocity predictions only)"
    )
    carrot_min: float = spec(0.8, gt=0.0, doc="the carrot on the path is at least this far ahead (m)")
    carrot_max: float = spec(2.5, gt=0.0, doc="and at most this far (m); in between: the adaptive window r_win")
    carrot_reach: bool = spec(
        True, doc="the carrot is also at least as far as a rollout at robot.v_max goes (v_max x horizon, m), so a "
        "near carrot does not make a slow motion the best one on an open path"
    )
    w_carrot: float = spec(1.0, ge=0.0, doc="weight: distance of the rollout's end to the carrot")
    w_path: float = spec(0.6, ge=0.0, doc="weight: mean distance of the rollout to the path")
    w_heading: float = spec(0.3, ge=0.0, doc="weight: heading at the end against the bearing to the carrot")
    w_clearance: float = spec(0.4, ge=0.0, doc="weight: static clearance below the soft clearance of the motion's speed")
    clearance_soft: float = spec(
        0.3, gt=0.0, doc="clearance (m) below which a motion at v_max is penalised (margin_min at standstill, linear between)"
    )
    w_speed: float = spec(0.2, ge=0.0, doc="weight: slower than robot.v_max")
    w_people: float = spec(2.0, ge=0.0, doc="weight: predicted closeness to people within the horizon")
    w_nominal: float = spec(0.2, ge=0.0, doc="weight: distance to the paper's command (eq. 16-17)")
    w_reverse: float = spec(0.6, ge=0.0, doc="weight: driving backwards")
    lane_offsets: tuple[float, ...] = spec(
        (0.0, -0.4, 0.4, -0.8, 0.8, -1.2, 1.2),
        doc="lateral offsets (m, + = left of the path) tried, in order of preference, to let people who walk along "
        "the path pass (right first: people keep right); () = never leave the path for people",
    )
    lane_lookahead: float = spec(8.0, gt=0.0, doc="path length (m) over which a lane is checked against people")
    lane_clearance: float = spec(0.25, ge=0.0, doc="clearance (m) a lane keeps from a person's predicted disk (gaps) or band (bands)")
    lane_wall_clearance: float = spec(0.08, ge=0.0, doc="clearance (m) a lane keeps from map and memory obstacles")
    lane_hold: float = spec(1.5, ge=0.0, doc="a lane is kept at least this long (s) before going back")
    lane_mode: Literal["bands", "gaps"] = spec(
        "bands", doc="how a lane is judged: bands = against the lateral bands (line + body) of people who walk "
        "along the path, seen now or within lane_memory, keeping one side per encounter; gaps = against their "
        "constant-velocity predictions at the robot's arrival, in lane_offsets order"
    )
    lane_memory: float = spec(
        20.0, ge=0.0, doc="bands: a walker's band is kept this long (s) after they were last seen (behind the robot "
        "they are out of view and may overtake it on the same line)"
    )
    lane_step: float = spec(
        0.1, gt=0.0, doc="bands: spacing (m) of the lanes tried, out to the largest of lane_offsets on each side"
    )

    def validate(self) -> None:
        if self.carrot_max < self.carrot_min:
            raise ConfigError("carrot_max", f"expected >= carrot_min ({self.carrot_min}), got {self.carrot_max}")
        if self.dt > self.horizon:
            raise ConfigError("dt", f"expected <= horizon ({self.horizon}), got {self.dt}")


@dataclass(frozen=True)
class RecoveryConfig:
    """`planner.recovery.*`: what the robust profile does when progress stalls, and its budget.

    In order, each followed by a replan on the memory: replan with the blocked passage ahead
    marked for ``block_time`` (another gap, or a detour through another aisle), rotate in place to
    see, back up along the driven track, wait. After ``max_attempts`` recoveries (or
    ``max_time`` s since the last real progress) the goal fails with a reason.
    """

    stall_time: float = spec(6.0, gt=0.0, doc="no progress along the path for this long (s) starts a recovery")
    stall_distance: float = spec(0.3, gt=0.0, doc="progress: the path still to drive shrank by this much (m)")
    yield_time: float = spec(
        20.0, ge=0.0, doc="waiting for moving people does not count as a stall for up to this long (s) in a row"
    )
    replan_period: float = spec(
        5.0, gt=0.0, doc="replan on the memory at most this often (s) when it changed (a blocked path: at once)"
    )
    route_hysteresis: float = spec(
        0.15, ge=0.0, lt=1.0, doc="a periodic replan (the memory changed) replaces a route that is still clear only "
        "when its path is shorter by this fraction of the path still to drive (0: always replace); not while "
        "people are tracked"
    )
    blocked_hold_time: float = spec(
        15.0, ge=0.0, doc="the remembered cells that blocked a path stay obstacles for the replans this long (s), "
        "even if the memory clears them meanwhile (0: never held)"
    )
    walkway_detour_time: float = spec(
        8.0, ge=0.0, doc="waiting this long (s) in a row for a person who walks back and forth across the path "
        "marks their walkway blocked for block_time and replans (a detour, if one exists; else the robot waits "
        "on); 0 = never"
    )
    block_radius: float = spec(0.4, gt=0.0, doc="radius (m) of the passage marked blocked ahead of a stalled robot")
    block_time: float = spec(40.0, gt=0.0, doc="a passage marked blocked stays so for this long (s)")
    rotate_angle: float = spec(6.283185307179586, gt=0.0, doc="rotate in place this far (rad) to see around")
    backup_distance: float = spec(0.5, gt=0.0, doc="back up this far (m) along the driven track")
    backup_speed: float = spec(0.1, gt=0.0, doc="backing-up speed (m/s)")
    wait_time: float = spec(5.0, gt=0.0, doc="wait this long (s) for the way to clear")
    max_attempts: int = spec(8, ge=1, doc="recoveries per goal before it fails")
    max_time: float = spec(180.0, gt=0.0, doc="time (s) without progress (recoveries included) before the goal fails")
