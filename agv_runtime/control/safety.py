"""The safety supervisor: a pure function from sensor freshness and device health to "may drive".

Each control tick the shell gathers :class:`SafetyInputs` (times in seconds on the loop's
monotonic clock, distances in metres) and calls :func:`evaluate` with the previous
:class:`SafetyState`. The result is a :class:`SafetyDecision` (allowed or stopped, with every
reason) and the next state. No clock and no I/O here: the same inputs always give the same
decision, so replay reproduces every stop.

Rules (issue 6):

* stale scan: no scan yet, or the newest is older than ``stale_scan_periods`` scan periods;
* stale odometry: no wheel feedback yet, or older than ``odometry_timeout``;
* a drive fault, a lost LiDAR link, ``overrun_streak_limit`` consecutive loop overruns;
* an obstacle: with ``safety.fields.enabled`` (the default), ``min_points`` obstacle points in
  the active front protective field of :mod:`agv_runtime.control.fields` (sized for the speed
  the robot has or is commanded), released only when the field lengthened by
  ``clear_hysteresis`` is clear; without fields, the fixed stop zone: a return the robot's disk
  (widened by ``lateral_margin``) would touch within ``stop_distance`` of straight-ahead travel
  (see :func:`stop_zone_gap`), released beyond ``stop_distance + clear_hysteresis``. Either way
  a reading that flickers at the limit does not make the robot jerk. This stop holds forward
  translation only: a round robot turning in place sweeps no new floor, so the planner may still
  rotate away (``turn_when_blocked``), which is what keeps a robot that faces a wall from being
  stuck there forever; with fields it may also back off while the rear protective field is clear;
* localization lost (the map-based localizer's confidence stayed low for its lost time);
* an e-stop command: latched until an explicit release command, whatever else happens.

A stop takes effect in the tick that sees the cause, so the wheels get zero within one period.
Driving resumes only after every check has passed continuously for ``resume_delay``.

The fields also limit speed without stopping (warning field, approach time to collision) and
hold reverse motion alone while the rear protective field is violated (not a stop reason: the
robot may drive forward); :attr:`SafetyDecision.fields` carries their reading and
:meth:`SafetyDecision.limit` applies the caps.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from agv_runtime.config.sections.safety import SafetyConfig
from agv_runtime.control.fields import FieldSet, FieldState
from agv_runtime.types import STOP, Scan, VelocityCommand


class StopReason(str, enum.Enum):
    """Why the supervisor holds the wheels; the value is the name used in logs and telemetry."""

    NO_SCAN = "no_scan"
    STALE_SCAN = "stale_scan"
    NO_ODOMETRY = "no_odometry"
    STALE_ODOMETRY = "stale_odometry"
    DRIVE_FAULT = "drive_fault"
    LIDAR_LINK_LOST = "lidar_link_lost"
    OVERRUN_STREAK = "overrun_streak"
    OBSTACLE = "obstacle"
    ESTOP = "estop"
    LOCALIZATION_LOST = "localization_lost"


class Health(str, enum.Enum):
    """Overall state: OK drives; RECOVERING waits out ``resume_delay``; STOPPED has a live cause;
    ESTOP is latched until a release command (it wins over STOPPED)."""

    OK = "ok"
    RECOVERING = "recovering"
    STOPPED = "stopped"
    ESTOP = "estop"


@dataclass(frozen=True)
class SafetyInputs:
    """One tick's view of the world. Stamps are seconds on the loop's monotonic clock.

    ``scan_stamp`` / ``odometry_stamp`` are None before the first one arrived.
    ``nearest_obstacle`` is the free travel (m) straight ahead before the robot's widened disk
    touches a valid return (``math.inf`` when none); compute it with :func:`stop_zone_gap`.
    ``estop`` / ``release`` are True in the tick where such a command arrived.
    For the fields (ignored without them): ``points_xy`` (N, 2) obstacle points in the robot
    frame (m; the scan's returns now), ``measured`` the body velocity from wheel odometry and
    ``command`` the command this tick's decision will limit (m/s, rad/s).
    """

    now: float
    scan_stamp: Optional[float]
    scan_period: float
    odometry_stamp: Optional[float]
    drive_fault: bool
    lidar_connected: bool
    overrun_streak: int
    nearest_obstacle: float
    estop: bool = False
    release: bool = False
    localization_lost: bool = False
    points_xy: Optional[np.ndarray] = field(default=None, compare=False)
    measured: VelocityCommand = STOP
    command: VelocityCommand = STOP


@dataclass(frozen=True)
class SafetyState:
    """What the supervisor remembers between ticks (start with ``SafetyState()``)."""

    estop_latched: bool = False
    obstacle_latched: bool = False
    # Since when every check has passed (None while something is failing).
    healthy_since: Optional[float] = None
    # Whether the previous decision allowed driving: once allowed, a tick needs no new wait.
    driving: bool = False
    # The rear protective field was violated in the previous tick (its release hysteresis).
    rear_latched: bool = False


@dataclass(frozen=True)
class SafetyDecision:
    """The verdict for one tick. ``reasons`` is empty exactly when nothing is failing."""

    allowed: bool
    health: Health
    reasons: frozenset[StopReason] = field(default_factory=frozenset)
    estop_latched: bool = False
    # Seconds until driving may resume while RECOVERING (0 otherwise).
    resume_in: float = 0.0
    # True when the only cause is an obstacle ahead: turning in place is still safe.
    turn_allowed: bool = False
    # Fields only: when the only cause is an obstacle ahead and the rear field is clear.
    reverse_allowed: bool = False
    # |v| limits per direction (m/s; inf = none) from the fields' warning and approach laws, 0
    # in a direction whose protective field is violated.
    cap_forward: float = math.inf
    cap_reverse: float = math.inf
    fields: Optional[FieldState] = None

    def limit(self, command: VelocityCommand) -> VelocityCommand:
        """The command to send to the wheels: ``command`` (v clamped to the caps) if allowed;
        when only an obstacle ahead holds the robot, the turn-in-place part of it, plus backing
        off (capped) if the rear is clear; else zero velocity."""
        v = command.v
        if self.allowed:
            if v > self.cap_forward:
                return VelocityCommand(self.cap_forward, command.omega)
            if v < -self.cap_reverse:
                return VelocityCommand(-self.cap_reverse, command.omega)
            return command
        if self.turn_allowed or self.reverse_allowed:
            back = max(v, -self.cap_reverse) if (v < 0.0 and self.reverse_allowed) else 0.0
            return VelocityCommand(back, command.omega if self.turn_allowed else 0.0)
        return STOP

    def reason_names(self) -> list[str]:
        """Sorted reason names, for JSON."""
        return sorted(r.value for r in self.reasons)


def active_faults(inputs: SafetyInputs, cfg: SafetyConfig, obstacle_latched: bool,
                  fields: Optional[FieldState] = None) -> set[StopReason]:
    """Every failing check except the e-stop latch (which is state, not a measurement). With a
    field reading, OBSTACLE is its front protective violation; without, the stop zone gap."""
    reasons: set[StopReason] = set()
    now = inputs.now
    if inputs.scan_stamp is None:
        reasons.add(StopReason.NO_SCAN)
    elif not (now - inputs.scan_stamp <= cfg.stale_scan_periods * inputs.scan_period):
        # Written as "not <=" so a NaN stamp counts as stale rather than fresh.
        reasons.add(StopReason.STALE_SCAN)
    if inputs.odometry_stamp is None:
        reasons.add(StopReason.NO_ODOMETRY)
    elif not (now - inputs.odometry_stamp <= cfg.odometry_timeout):
        reasons.add(StopReason.STALE_ODOMETRY)
    if inputs.drive_fault:
        reasons.add(StopReason.DRIVE_FAULT)
    if not inputs.lidar_connected:
        reasons.add(StopReason.LIDAR_LINK_LOST)
    if inputs.overrun_streak >= cfg.overrun_streak_limit:
        reasons.add(StopReason.OVERRUN_STREAK)
    if inputs.localization_lost:
        reasons.add(StopReason.LOCALIZATION_LOST)
    if fields is not None:
        if fields.protective_violated:
            reasons.add(StopReason.OBSTACLE)
        return reasons
    gap = inputs.nearest_obstacle
    limit = cfg.stop_distance + (cfg.clear_hysteresis if obstacle_latched else 0.0)
    if not (gap >= limit):  # NaN gap: unknown clearance, so stop
        reasons.add(StopReason.OBSTACLE)
    return reasons


def evaluate(state: SafetyState, inputs: SafetyInputs, cfg: SafetyConfig,
             fields: Optional[FieldSet] = None) -> tuple[SafetyDecision, SafetyState]:
    """One supervisor step: ``(decision, next_state)``; pure and deterministic.

    ``fields``: the robot's :class:`~agv_runtime.control.fields.FieldSet` (None: the fixed stop
    zone of ``inputs.nearest_obstacle``). A release in the same tick as an e-stop does not
    clear it (the stop wins). A release clears only the e-stop latch; other causes still hold
    the robot until they clear and the resume delay has passed.
    """
    estop = state.estop_latched
    if inputs.estop:
        estop = True
    elif inputs.release:
        estop = False
    reading = None
    if fields is not None:
        reading = fields.evaluate(inputs.points_xy, inputs.measured, inputs.command,
                                  state.obstacle_latched, state.rear_latched)
    faults = active_faults(inputs, cfg, state.obstacle_latched, reading)
    obstacle_latched = StopReason.OBSTACLE in faults
    rear_latched = reading is not None and reading.rear_violated
    caps = (math.inf, math.inf) if reading is None else (reading.cap_forward, reading.cap_reverse)
    reasons = set(faults)
    if estop:
        reasons.add(StopReason.ESTOP)

    if reasons:
        health = Health.ESTOP if estop else Health.STOPPED
        only_obstacle = reasons == {StopReason.OBSTACLE}
        turn = cfg.turn_when_blocked and only_obstacle
        back = only_obstacle and reading is not None and not reading.rear_violated
        decision = SafetyDecision(False, health, frozenset(reasons), estop, 0.0, turn, back, *caps, reading)
        return decision, SafetyState(estop, obstacle_latched, None, False, rear_latched)

    if state.driving:
        decision = SafetyDecision(True, Health.OK, frozenset(), False, 0.0, False, False, *caps, reading)
        return decision, SafetyState(False, False, state.healthy_since, True, rear_latched)

    since = state.healthy_since if state.healthy_since is not None else inputs.now
    waited = inputs.now - since
    if waited >= cfg.resume_delay:
        decision = SafetyDecision(True, Health.OK, frozenset(), False, 0.0, False, False, *caps, reading)
        return decision, SafetyState(False, False, since, True, rear_latched)
    decision = SafetyDecision(False, Health.RECOVERING, frozenset(), False, cfg.resume_delay - waited,
                              False, False, *caps, reading)
    return decision, SafetyState(False, False, since, False, rear_latched)


class SafetySupervisor:
    """Holds :class:`SafetyState` between ticks around the pure :func:`evaluate`; ``fields``
    (a :class:`~agv_runtime.control.fields.FieldSet`) replaces the fixed stop zone."""

    def __init__(self, cfg: SafetyConfig, fields: Optional[FieldSet] = None):
        self.cfg = cfg
        self.fields = fields
        self.state = SafetyState()
        self.last: Optional[SafetyDecision] = None

    def step(self, inputs: SafetyInputs) -> SafetyDecision:
        decision, self.state = evaluate(self.state, inputs, self.cfg, self.fields)
        self.last = decision
        return decision


def stop_zone_gap(scan: Scan, robot_radius: float, lateral_margin: float = 0.0) -> float:
    """Free travel (m) straight ahead before a disk of ``robot_radius + lateral_margin`` touches
    a valid return of ``scan`` (robot frame, beams from the robot origin); 0 when a return is
    already inside the front half of that disk, ``math.inf`` when nothing is in the way.

    Returns beside or behind the robot do not count: the planner only drives forward, so they
    cannot be hit, and counting them would freeze a robot passing close along a shelf.
    """
    if scan.count == 0:
        return math.inf
    r = scan.ranges[scan.valid]
    a = scan.angles[scan.valid]
    width = robot_radius + lateral_margin
    x = r * np.cos(a)
    y = r * np.sin(a)
    ahead = (x > 0.0) & (np.abs(y) < width)
    if not ahead.any():
        return math.inf
    xs, ys = x[ahead], y[ahead]
    return float(max(np.min(xs - np.sqrt(width * width - ys * ys)), 0.0))


def nearest_obstacle_distance(scan: Scan, robot_radius: float) -> float:
    """Gap (m) between the robot's disk and the closest valid return of ``scan``.

    The scan is in the robot frame with beams measured from the robot origin (see
    :class:`agv_runtime.types.Scan`), so a return at range r is ``r - robot_radius`` from the
    disk; negative means inside it. ``math.inf`` when the scan has no valid return. The check
    is omnidirectional on purpose: a stop must not depend on the planner's idea of the heading.
    """
    if scan.count == 0:
        return math.inf
    r = np.where(scan.valid, scan.ranges, np.inf)
    nearest = float(r.min())
    return nearest - robot_radius if math.isfinite(nearest) else math.inf
