"""`safety.*`: the safety supervisor's limits (metres, seconds)."""

from __future__ import annotations

from dataclasses import dataclass

from agv_runtime.config.loader import spec


@dataclass(frozen=True)
class SafetyConfig:
    stop_distance: float = spec(
        0.15, ge=0.0, doc="a return the robot's disk would touch within this much straight-ahead travel stops it (m)"
    )
    lateral_margin: float = spec(0.05, ge=0.0, doc="the stop zone is the disk widened by this on each side (m)")
    turn_when_blocked: bool = spec(
        True, doc="while only an obstacle ahead holds the robot, let it turn in place (a disk sweeps no new floor)"
    )
    clear_hysteresis: float = spec(
        0.05, ge=0.0, doc="after an obstacle stop, the gap must exceed stop_distance + this before resuming (m)"
    )
    stale_scan_periods: float = spec(
        2.0, gt=0.0, doc="the newest scan is stale when older than this many scan periods"
    )
    odometry_timeout: float = spec(0.2, gt=0.0, doc="wheel odometry older than this is stale (s)")
    overrun_streak_limit: int = spec(3, ge=1, doc="this many consecutive loop overruns stop the robot")
    resume_delay: float = spec(
        0.5, ge=0.0, doc="every check must pass continuously for this long before driving resumes (s)"
    )
