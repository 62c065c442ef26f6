"""`safety.*`: the safety supervisor's limits (metres, seconds), and `safety.fields.*`: the
speed-dependent protective and warning fields (see :mod:`agv_runtime.control.fields`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from agv_runtime.config.loader import ConfigError, spec
from agv_runtime.config.polygon_check import polygon_problem

# One field polygon: [x, y] vertices in the robot frame (m), a closed ring (last != first).
Polygon = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class FieldsConfig:
    """Field sets per speed range, after SICK's speed-switched field sets and Nav2's collision
    monitor. Range k covers speeds up to ``speed_ranges[k]`` (above the previous bound); its
    fields are sized for that top speed."""

    enabled: bool = spec(
        True, doc="use the speed-dependent fields; false: the fixed stop zone of stop_distance and lateral_margin"
    )
    speed_ranges: tuple[float, ...] = spec(
        (0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5), gt=0.0,
        doc="upper speed bound of each range (m/s), strictly increasing; the last must reach robot.v_max",
    )
    lateral_margins: tuple[float, ...] = spec(
        (0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.10), ge=0.0,
        doc="per range: the fields are the robot disk widened by this on each side (m); keep the first below "
            "0.05 so a passage 2 x (robot.radius + 0.05) wide can be crept through",
    )
    reaction_time: float = spec(
        0.15, ge=0.0, le=2.0, doc="loop period + scan age + drive latency: travel at full speed before braking starts (s)"
    )
    brake_decel: float = spec(1.0, gt=0.0, doc="deceleration the robot is sure to reach when commanded zero (m/s^2)")
    margin: float = spec(0.05, ge=0.0, doc="protective field supplement beyond the stopping distance (m)")
    warning_time: float = spec(
        0.5, ge=0.0, doc="the warning field reaches this many seconds of the range's top speed beyond the protective one (s)"
    )
    time_before_collision: float = spec(
        1.0, ge=0.0, le=10.0,
        doc="approach: v is capped so that the commanded arc touches no point sooner than this (s); 0 = off",
    )
    simulation_time_step: float = spec(0.1, gt=0.0, le=1.0, doc="approach: time step of the simulated arc (s)")
    min_points: int = spec(3, ge=1, doc="a field is violated by at least this many points inside it")
    protective_polygons: Optional[tuple[Polygon, ...]] = spec(
        None, doc="explicit front protective field per range (convex, robot frame, m); null = from the formula"
    )
    warning_polygons: Optional[tuple[Polygon, ...]] = spec(
        None, doc="explicit front warning field per range (convex, robot frame, m); null = from the formula"
    )
    rear_protective_polygons: Optional[tuple[Polygon, ...]] = spec(
        None, doc="explicit rear protective field per range, for v < 0; null = the front one mirrored (x -> -x)"
    )
    rear_warning_polygons: Optional[tuple[Polygon, ...]] = spec(
        None, doc="explicit rear warning field per range, for v < 0; null = the front one mirrored (x -> -x)"
    )

    def validate(self) -> None:
        r = self.speed_ranges
        if len(r) == 0:
            raise ConfigError("speed_ranges", "needs at least one speed range")
        for k in range(1, len(r)):
            if not r[k] > r[k - 1]:
                raise ConfigError("speed_ranges", f"must be strictly increasing, got {list(r)} "
                                  f"({r[k]:g} after {r[k - 1]:g})")
        if len(self.lateral_margins) != len(r):
            raise ConfigError("lateral_margins", f"needs one value per speed range ({len(r)}), "
                              f"got {len(self.lateral_margins)}")
        for name in ("protective_polygons", "warning_polygons", "rear_protective_polygons", "rear_warning_polygons"):
            polys = getattr(self, name)
            if polys is None:
                continue
            if len(polys) != len(r):
                raise ConfigError(name, f"needs one polygon per speed range ({len(r)}), got {len(polys)}")
            for k, poly in enumerate(polys):
                problem = polygon_problem(poly)
                if problem is not None:
                    raise ConfigError(f"{name}[{k}]", f"polygon {problem}")


@dataclass(frozen=True)
class SafetyConfig:
    stop_distance: float = spec(
        0.15, ge=0.0,
        doc="with safety.fields.enabled false: a return the robot's disk (widened by lateral_margin) would "
            "touch within this much straight-ahead travel stops it (m); the local planner's clearance "
            "stand-off derives from it either way (planner.local.respect_stop_zone)",
    )
    lateral_margin: float = spec(
        0.05, ge=0.0,
        doc="fields disabled: the stop zone is the disk widened by this on each side (m); the local planner's "
            "clearance disk derives from it either way",
    )
    turn_when_blocked: bool = spec(
        True, doc="while only an obstacle ahead holds the robot, let it turn in place (a disk sweeps no new floor)"
    )
    clear_hysteresis: float = spec(
        0.05, ge=0.0,
        doc="after an obstacle stop, resume only when the field lengthened by this (fields disabled: the gap beyond "
            "stop_distance + this) is clear (m)",
    )
    stale_scan_periods: float = spec(
        2.0, gt=0.0, doc="the newest scan is stale when older than this many scan periods"
    )
    odometry_timeout: float = spec(0.2, gt=0.0, doc="wheel odometry older than this is stale (s)")
    overrun_streak_limit: int = spec(3, ge=1, doc="this many consecutive loop overruns stop the robot")
    resume_delay: float = spec(
        0.5, ge=0.0, doc="every check must pass continuously for this long before driving resumes (s)"
    )
    fields: FieldsConfig = spec(default_factory=FieldsConfig, doc="speed-dependent protective and warning fields")
