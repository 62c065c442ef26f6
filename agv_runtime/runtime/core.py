"""The runtime's deterministic heart: one control tick as a function of recorded inputs.

:class:`RuntimeCore` joins the pose estimator, the hybrid planner, the safety supervisor and the
wheel kinematics. It reads no clock and does no I/O: the shell (live runtime, fast simulator or
offline replay) hands it a :class:`TickInputs` value every period and gets a
:class:`TickOutput` back. Global planning is not done inside a tick: a tick may return a
:class:`PlanJob`; the shell runs :meth:`RuntimeCore.compute_plan` off the loop (a worker
thread live, synchronously in the simulator and replay) and hands the result back with
:meth:`RuntimeCore.deliver_plan` *between* ticks. Because every input, including the tick
before which a plan was delivered, is recorded, replay reproduces every command bit for bit.

Frames and units: map frame poses (m, rad, REP-103); scans in the robot frame; times in
seconds on the shell's clock (monotonic live, simulated time in the simulator).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Optional, Protocol, Union

import numpy as np

from agv_runtime.config import Config
from agv_runtime.control.fields import FieldSet
from agv_runtime.control.kinematics import odometry_velocity, wheel_speeds
from agv_runtime.control.safety import SafetyDecision, SafetyInputs, SafetySupervisor, StopReason, stop_zone_gap
from agv_runtime.localization.interface import PoseEstimate, PoseEstimator, WheelOdometry
from agv_runtime.localization.localizer import make_pose_estimator
from agv_runtime.perception import Track, make_tracker, pose_at
from agv_runtime.perception.walkways import WalkwayMemory, no_walkway
from agv_runtime.planning.global_planner import GlobalPlan, GlobalPlanner, PlanningError
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.hybrid import FAILED, GOAL_REACHED, RECOVERING, HybridPlanner, LocalDiagnostics, StepResult
from agv_runtime.planning.obstacle_memory import ObstacleMemory
from agv_runtime.planning.robust import NO_PERCEPTION, Perception
from agv_runtime.runtime.goal_motion import GoalMotion
from agv_runtime.types import STOP, Pose2D, Scan, VelocityCommand

# A confirmed track faster than this (m/s) is predicted before the tracker flags it moving.
PREDICT_SPEED = 0.25
# A replan starts where the robot is, which after squeezing past an obstacle may be a few cm
# inside the C-space of the map cells; it then starts from the nearest free cell this near (m).
REPLAN_START_TOLERANCE = 0.15


# --------------------------------------------------------------------------- modes and events
class RuntimeMode(StrEnum):
    """What the core is doing (:attr:`CoreOutput.mode`). A StrEnum: logs, telemetry and the CLI
    carry its value ("idle", ...), and it compares equal to that string."""

    IDLE = "idle"
    PLANNING = "planning"  # a goal's first plan is being computed
    DRIVING = "driving"
    ARRIVED = "arrived"
    RECOVERING = "recovering"  # the robust planner runs a recovery behaviour
    FAILED = "failed"  # the planner gave the goal up


class CoreEventKind(StrEnum):
    """What a :class:`CoreEvent` reports."""

    PLAN_SUPERSEDED = "plan_superseded"
    PLAN_INSTALLED = "plan_installed"
    GOAL_REJECTED = "goal_rejected"
    REPLAN_FAILED = "replan_failed"
    ESTOP = "estop"
    ESTOP_RELEASED = "estop_released"
    GOAL_CANCELLED = "goal_cancelled"
    PAUSED = "paused"
    RESUMED = "resumed"
    GOAL_REACHED = "goal_reached"
    GOAL_FAILED = "goal_failed"
    RECOVERING = "recovering"
    POSE_SET = "pose_set"


class CoreEvent(str):
    """One entry of :attr:`CoreOutput.events`. It is the event's text (what the log line, the tick
    record, telemetry and ``agv sim`` carry, unchanged), with ``kind`` saying what happened, so
    code matches on the kind instead of the wording. Decoded logs hold the plain text."""

    kind: CoreEventKind

    def __new__(cls, kind: CoreEventKind, text: str) -> CoreEvent:
        event = super().__new__(cls, text)
        event.kind = kind
        return event

    def __reduce__(self) -> tuple[Any, ...]:  # pickled with its kind (worker processes)
        return CoreEvent, (self.kind, str(self))


# ----------------------------------------------------------------------------- commands
@dataclass(frozen=True)
class GoalRequest:
    """Drive to (x, y) in the map frame (m); ``source`` says who asked (config, zenoh, cli).

    Optional, all None by default (see :mod:`agv_runtime.runtime.goal_motion`): ``theta`` (rad)
    the heading to turn to on arrival, within ``theta_tolerance`` (rad); ``tolerance`` (m) a
    position tolerance tighter than ``planner.local.goal_tolerance``; ``max_speed`` (m/s) and
    ``max_omega`` (rad/s) caps on the way (e.g. a VDA 5050 edge's maxSpeed, maxRotationSpeed).
    """

    x: float
    y: float
    source: str = "config"
    theta: Optional[float] = None
    tolerance: Optional[float] = None
    theta_tolerance: Optional[float] = None
    max_speed: Optional[float] = None
    max_omega: Optional[float] = None


@dataclass(frozen=True)
class EStop:
    """Latched emergency stop; only a :class:`Release` clears it."""

    reason: str = ""


@dataclass(frozen=True)
class Release:
    """Clear a latched e-stop (other stop causes still hold the robot until they clear)."""


@dataclass(frozen=True)
class SetPose:
    """Reset the pose estimate (initial pose); ``rough`` asks the localizer for a wide search."""

    pose: Pose2D
    rough: bool = False


@dataclass(frozen=True)
class CancelGoal:
    """Drop the current goal: the planner goes idle and the robot stops."""


@dataclass(frozen=True)
class Pause:
    """Hold the wheels at zero, keeping the goal (VDA 5050 startPause); :class:`Resume` ends it."""


@dataclass(frozen=True)
class Resume:
    """End a :class:`Pause`: driving resumes, ramped up at the acceleration limits."""


CoreCommand = Union[GoalRequest, EStop, Release, SetPose, CancelGoal, Pause, Resume]


# ----------------------------------------------------------------------------- tick values
@dataclass(frozen=True, eq=False)
class TickInputs:
    """Everything one tick may use, as the shell saw it at time ``now`` (s).

    ``scan``: the newest scan (None before the first); ``scan_seq``: its sequence number in
    the shell's scan stream, so a tick that sees no new scan does not feed the estimator twice.
    ``odometry``: the newest cumulative wheel travel (None before the first feedback);
    ``odometry_seq`` likewise. ``commands``: commands received since the previous tick, in
    order.
    """

    now: float
    scan: Optional[Scan] = None
    scan_seq: int = -1
    odometry: Optional[WheelOdometry] = None
    odometry_seq: int = -1
    drive_fault: bool = False
    lidar_connected: bool = True
    overrun_streak: int = 0
    commands: tuple[CoreCommand, ...] = ()


@dataclass(frozen=True, eq=False)
class PlanJob:
    """A global plan to compute off the loop: from ``start_xy`` to ``goal_xy`` (m, map frame).

    ``obstacles_xy`` (M, 2): extra obstacle points for a replan (None for a new goal).
    """

    job_id: int
    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    obstacles_xy: Optional[np.ndarray] = None
    reason: str = "goal"  # "goal", or the replan reason ("stall", "blocked", "memory", "recovery")
    start_tolerance: float = 0.0  # m: a replan may start from the nearest free cell this near


@dataclass(frozen=True, eq=False)
class PlanOutcome:
    """What came of a :class:`PlanJob`: a plan, or the planner's error message."""

    job_id: int
    plan: Optional[GlobalPlan] = None
    error: str = ""
    error_type: str = ""


@dataclass(frozen=True, eq=False)
class TickOutput:
    """The tick's result. ``command`` goes to the wheels; ``planner_command`` is what the
    planner wanted (before the goal's own shaping, :mod:`~agv_runtime.runtime.goal_motion`, and
    the safety supervisor); ``wheels`` = (left, right) wheel speeds (rad/s
    at the wheel, + drives the robot forward)."""

    now: float
    pose: Optional[PoseEstimate]
    command: VelocityCommand
    planner_command: VelocityCommand
    wheels: tuple[float, float]
    safety: SafetyDecision
    diagnostics: Optional[LocalDiagnostics]
    nearest_obstacle: float
    plan_job: Optional[PlanJob] = None
    mode: RuntimeMode = RuntimeMode.IDLE
    goal: Optional[tuple[float, float]] = None
    events: tuple[CoreEvent, ...] = ()
    localization: dict[str, Any] = field(default_factory=dict)
    # The accepted goal command being driven to (the object given in TickInputs.commands), and
    # whether a Pause holds the wheels.
    goal_request: Optional[GoalRequest] = None
    paused: bool = False
    tracks: tuple[Track, ...] = ()  # perception.tracking: obstacles tracked as of the newest scan


# ----------------------------------------------------------------------------- the parts
class PeriodPlanner(Protocol):
    """The per-period planner the core drives: the hybrid planner, or a baseline in the benchmark.

    Plans are handed over between ticks (:meth:`install_plan`, ``is_replan`` False for a new
    goal's plan); :meth:`step` runs once per tick and may ask for a replan in its diagnostics.
    ``memory``: the obstacle memory it keeps (None when it keeps none)."""

    @property
    def memory(self) -> Optional[ObstacleMemory]: ...

    def install_plan(self, plan: GlobalPlan, is_replan: Optional[bool] = None) -> int: ...

    def cancel(self) -> None: ...

    def replan_failed(self, t: float) -> None: ...

    def step(self, scan: Scan, pose: Pose2D, t: float, perception: Optional[Perception] = None) -> StepResult: ...


# ----------------------------------------------------------------------------- the core
class RuntimeCore:
    """Deterministic per-tick logic shared by the live runtime, the simulator and replay.

    The parts come in through the constructor (each built from ``cfg`` when not given): the
    ``global_planner`` (safe A*), the per-period ``planner`` (:class:`PeriodPlanner`; the hybrid
    planner owns the obstacle memory in the robust profile, :attr:`memory`) and the pose
    ``estimator`` (:class:`~agv_runtime.localization.interface.PoseEstimator`).

    Not thread-safe except :meth:`compute_plan`, which only reads the immutable risk map and
    may run in a worker thread while ticks go on.
    """

    def __init__(self, cfg: Config, grid: GridMap, global_planner: Optional[GlobalPlanner] = None, *,
                 planner: Optional[PeriodPlanner] = None, estimator: Optional[PoseEstimator] = None):
        self.cfg = cfg
        self.grid = grid
        robust = cfg.planner.profile == "robust"
        self.global_planner = global_planner or GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_,
                                                              thin_keys=robust)
        self.planner: PeriodPlanner = planner if planner is not None else HybridPlanner(grid, cfg, self.global_planner)
        self.memory: Optional[ObstacleMemory] = self.planner.memory
        self.estimator: PoseEstimator = estimator if estimator is not None else make_pose_estimator(cfg, grid)
        # Safety fields (issue 12): the FieldSet replaces the fixed stop zone when enabled; the
        # measured body speed from consecutive wheel odometry picks the field range.
        self.fields: Optional[FieldSet] = FieldSet.from_config(cfg) if cfg.safety.fields.enabled else None
        self.safety = SafetySupervisor(cfg.safety, self.fields)
        self._odom_prev: Optional[WheelOdometry] = None
        self.measured = STOP
        # None when perception.tracking is off; the memory explains what it has held a while.
        self.tracker = make_tracker(cfg, grid, () if self.memory is None else (self.memory,))
        mcfg = cfg.planner.motion
        self.walkways = WalkwayMemory(mcfg.walkway_memory, mcfg.walkway_min_length)
        self._tracks: tuple[Track, ...] = ()
        self._moving_beams: Optional[np.ndarray] = None
        # The wheels were held last tick for a cause other than an obstacle (a device, the e-stop,
        # localization): the planner's stall clocks stand still (Perception.held).
        self._held = False
        self.scan_period = 1.0 / cfg.lidar.frequency
        self.max_wheel = cfg.drives.max_wheel_rad_s
        self._last_scan_seq = -1
        self._last_odom_seq = -1
        self._next_job = 0
        self._open_job: Optional[PlanJob] = None
        self._goal: Optional[tuple[float, float]] = None
        self._mode = RuntimeMode.IDLE
        self._failure = ""
        self._now = 0.0
        self._events: list[CoreEvent] = []
        x, y, th = cfg.mission.initial_pose
        self._reset_pending: Optional[SetPose] = SetPose(Pose2D(float(x), float(y), float(th)), rough=False)
        self._goal_pending: Optional[GoalRequest] = None
        self._goal_request: Optional[GoalRequest] = None
        self.motion = GoalMotion(cfg.planner.local.goal_tolerance, cfg.robot.omega_max, cfg.robot.acc_max,
                                 cfg.robot.alpha_max, cfg.control.period)
        if cfg.mission.goal is not None:
            self._goal_pending = GoalRequest(float(cfg.mission.goal[0]), float(cfg.mission.goal[1]), "config")

    # ------------------------------------------------------------------ planning (off loop)
    def compute_plan(self, job: PlanJob) -> PlanOutcome:
        """Run safe A* + key points for ``job``; thread-safe, pure. Never raises PlanningError."""
        try:
            plan = self.global_planner.plan(job.start_xy, job.goal_xy, extra_obstacles_xy=job.obstacles_xy,
                                            start_tolerance=job.start_tolerance)
        except PlanningError as exc:
            return PlanOutcome(job.job_id, None, str(exc), type(exc).__name__)
        return PlanOutcome(job.job_id, plan)

    def deliver_plan(self, outcome: PlanOutcome) -> None:
        """Hand a finished job back (between ticks). Stale jobs (superseded) are ignored."""
        job = self._open_job
        if job is None or outcome.job_id != job.job_id:
            self._event(CoreEventKind.PLAN_SUPERSEDED, f"plan {outcome.job_id} ignored (superseded)")
            return
        self._open_job = None
        if outcome.plan is not None:
            self.planner.install_plan(outcome.plan, is_replan=job.reason != "goal")
            if job.reason == "goal" or self._mode is not RuntimeMode.RECOVERING:
                self._mode = RuntimeMode.DRIVING
            self._event(CoreEventKind.PLAN_INSTALLED, f"plan {outcome.job_id} installed ({job.reason})")
        elif job.reason == "goal":
            self._mode = RuntimeMode.IDLE
            self._goal = None
            self._set_goal_request(None)
            self.planner.cancel()
            self._failure = f"goal rejected: {outcome.error}"
            self._event(CoreEventKind.GOAL_REJECTED, f"goal rejected: {outcome.error}")
        else:
            # A failed replan keeps the current plan; the local planner keeps dodging.
            self.planner.replan_failed(self._now)
            self._event(CoreEventKind.REPLAN_FAILED, f"replan failed: {outcome.error}")

    @property
    def open_job(self) -> Optional[PlanJob]:
        return self._open_job

    @property
    def goal(self) -> Optional[tuple[float, float]]:
        return self._goal

    @property
    def failure(self) -> str:
        """Why the last goal failed ("" when none did): rejected, or the recovery budget spent."""
        return self._failure

    # ------------------------------------------------------------------ one tick
    def tick(self, inp: TickInputs) -> TickOutput:
        now = float(inp.now)
        self._now = now
        estop = release = False
        for cmd in inp.commands:
            if isinstance(cmd, GoalRequest):
                self._goal_pending = cmd
                self._failure = ""
            elif isinstance(cmd, EStop):
                estop = True
                self._event(CoreEventKind.ESTOP, f"e-stop: {cmd.reason or 'command'}")
            elif isinstance(cmd, Release):
                release = True
                self._event(CoreEventKind.ESTOP_RELEASED, "e-stop released")
            elif isinstance(cmd, SetPose):
                self._reset_pending = cmd
            elif isinstance(cmd, CancelGoal):
                self._goal_pending = None
                self._goal = None
                self._set_goal_request(None)
                self._open_job = None
                self._mode = RuntimeMode.IDLE
                self.planner.cancel()
                self._event(CoreEventKind.GOAL_CANCELLED, "goal cancelled")
            elif isinstance(cmd, Pause):
                if not self.motion.paused:
                    self.motion.pause()
                    self._event(CoreEventKind.PAUSED, "paused")
            elif isinstance(cmd, Resume):
                if self.motion.paused:
                    self.motion.resume()
                    self._event(CoreEventKind.RESUMED, "resumed")

        # Pose: reset (at the first odometry, so the estimator's clock starts there), then
        # odometry, then the scan.
        if inp.odometry is not None:
            if self._reset_pending is not None:
                self._reset(self._reset_pending, inp.odometry)
                self._reset_pending = None
            if inp.odometry_seq != self._last_odom_seq:
                self.estimator.update_odometry(inp.odometry)
                self._last_odom_seq = inp.odometry_seq
                self.measured = odometry_velocity(self._odom_prev, inp.odometry, self.cfg.drives.track_width,
                                                  self.measured)
                self._odom_prev = inp.odometry
        new_scan = inp.scan if inp.scan is not None and inp.scan_seq != self._last_scan_seq else None
        if new_scan is not None and self._reset_pending is None:
            self.estimator.update_scan(new_scan)
        if new_scan is not None:
            self._last_scan_seq = inp.scan_seq
        estimate = self.estimator.estimate() if self._reset_pending is None else None
        if new_scan is not None and estimate is not None and self.tracker is not None:
            # Tracking runs on each new scan, with the pose carried back to the scan's instant.
            at_scan = pose_at(estimate.pose, estimate.v, estimate.omega, new_scan.stamp - estimate.stamp)
            tracked = self.tracker.update(new_scan, at_scan, new_scan.stamp)
            self._tracks = tracked.tracks
            self._moving_beams = tracked.beam_mask(moving_only=True)
            self.walkways.update(self._tracks, new_scan.stamp)
        perception = self._perception(now)

        plan_job: Optional[PlanJob] = None
        if self._goal_pending is not None and estimate is not None:
            g = self._goal_pending
            self._goal_pending = None
            self._goal = (g.x, g.y)
            self._set_goal_request(g)
            self._mode = RuntimeMode.PLANNING
            plan_job = self._new_job((estimate.pose.x, estimate.pose.y), self._goal, None, "goal")

        diagnostics: Optional[LocalDiagnostics] = None
        planner_cmd = STOP
        if inp.scan is not None and estimate is not None:
            result = self.planner.step(inp.scan, estimate.pose, now, perception)
            planner_cmd = result.command
            diagnostics = result.diagnostics
            req = diagnostics.replan_request
            if req is not None and plan_job is None and self._open_job is None:
                plan_job = self._new_job(req.start_xy, req.goal_xy, req.obstacles_xy, req.reason or "replan",
                                         REPLAN_START_TOLERANCE)
            status = diagnostics.status
            # Heading, tight tolerance, speed caps and pause act on the planner's command here.
            reached = status == GOAL_REACHED and self._mode in (RuntimeMode.DRIVING, RuntimeMode.RECOVERING)
            shaped, finished = self.motion.step(planner_cmd, reached, estimate.pose)
            if reached and finished:
                self._mode = RuntimeMode.ARRIVED
                self._event(CoreEventKind.GOAL_REACHED,
                            f"goal reached at ({self._goal[0]:.2f}, {self._goal[1]:.2f})" if self._goal else "goal reached")
            elif status == FAILED and self._mode in (RuntimeMode.DRIVING, RuntimeMode.RECOVERING):
                self._mode = RuntimeMode.FAILED
                self._failure = diagnostics.failure
                self._goal = None
                self._set_goal_request(None)
                self._open_job = None
                self.planner.cancel()
                self._event(CoreEventKind.GOAL_FAILED, f"goal failed: {diagnostics.failure}")
            elif status == RECOVERING and self._mode is RuntimeMode.DRIVING:
                self._mode = RuntimeMode.RECOVERING
                self._event(CoreEventKind.RECOVERING, f"recovering ({diagnostics.recovery}): {diagnostics.recovery_reason}")
            elif status != RECOVERING and self._mode is RuntimeMode.RECOVERING:
                self._mode = RuntimeMode.DRIVING
        else:
            shaped = planner_cmd

        gap = (stop_zone_gap(inp.scan, self.cfg.robot.radius, self.cfg.safety.lateral_margin)
               if inp.scan is not None else math.inf)
        loc_lost = bool(self.estimator.lost)
        decision = self.safety.step(
            SafetyInputs(
                now=now,
                scan_stamp=None if inp.scan is None else inp.scan.stamp,
                scan_period=self.scan_period,
                odometry_stamp=None if inp.odometry is None else inp.odometry.stamp,
                drive_fault=inp.drive_fault,
                lidar_connected=inp.lidar_connected,
                overrun_streak=inp.overrun_streak,
                nearest_obstacle=gap,
                estop=estop,
                release=release,
                localization_lost=loc_lost,
                # Fields: obstacle points in the robot frame (the scan's returns; the obstacle
                # memory's points join here), measured speed, the command about to be limited.
                points_xy=None if (inp.scan is None or self.fields is None) else inp.scan.points(),
                measured=self.measured,
                command=shaped,
            )
        )
        command = decision.limit(shaped)
        self._held = not decision.allowed and decision.reasons != frozenset((StopReason.OBSTACLE,))
        self.motion.sent(command)
        wheels = wheel_speeds(command, self.cfg.drives.track_width, self.cfg.drives.wheel_radius, self.max_wheel)
        events = tuple(self._events)
        self._events.clear()
        loc = self.estimator.status_dict()
        return TickOutput(
            now=now,
            pose=estimate,
            command=command,
            planner_command=planner_cmd,
            wheels=wheels,
            safety=decision,
            diagnostics=diagnostics,
            nearest_obstacle=gap,
            plan_job=plan_job,
            mode=self._mode,
            goal=self._goal,
            events=events,
            localization=loc,
            goal_request=self._goal_request,
            paused=self.motion.paused,
            tracks=self._tracks,
        )

    # ------------------------------------------------------------------ helpers
    def _event(self, kind: CoreEventKind, text: str) -> None:
        self._events.append(CoreEvent(kind, text))

    def _new_job(self, start_xy: Sequence[float], goal_xy: Sequence[float], obstacles_xy: Optional[np.ndarray],
                 reason: str, start_tolerance: float = 0.0) -> PlanJob:
        self._next_job += 1
        job = PlanJob(self._next_job, (float(start_xy[0]), float(start_xy[1])),
                      (float(goal_xy[0]), float(goal_xy[1])), obstacles_xy, reason, start_tolerance)
        self._open_job = job
        return job

    def _perception(self, now: float) -> Perception:
        """The people the planner yields to: confirmed tracks that move (or already go faster
        than PREDICT_SPEED while the tracker still weighs its moving flag) or that have a walkway
        (someone pausing where they pace), carried on from their scan's instant to ``now`` at
        their velocity, with their walkways; and the beams of moving tracks, which are not
        static obstacles."""
        rows = []
        moving = []
        use_walkways = self.cfg.planner.motion.walkway_stop_time > 0.0
        for tr in self._tracks:
            if not tr.confirmed:
                continue
            walk = self.walkways.walkway(tr.id) if use_walkways else None
            if tr.moving or tr.speed > PREDICT_SPEED or walk is not None:
                dt = max(now - tr.stamp, 0.0)
                lane = walk.row() if walk is not None else no_walkway()
                rows.append((tr.x + tr.vx * dt, tr.y + tr.vy * dt, tr.vx, tr.vy, tr.radius, *lane))
                moving.append(tr.moving)
        if not rows and self._moving_beams is None and not self._held:
            return NO_PERCEPTION
        people = np.array(rows, dtype=np.float64).reshape(-1, 11)
        return Perception(people, self._moving_beams, self._held, np.array(moving, dtype=bool))

    def _set_goal_request(self, goal: Optional[GoalRequest]) -> None:
        self._goal_request = goal
        self.motion.set_goal(goal)

    def _reset(self, cmd: SetPose, odom: WheelOdometry) -> None:
        if self.tracker is not None:  # map-frame tracks do not survive a pose jump
            self.tracker.reset()
            self.walkways.reset()
            self._tracks = ()
            self._moving_beams = None
        self.estimator.reset(cmd.pose, odom.stamp, rough=cmd.rough)
        self._event(CoreEventKind.POSE_SET, f"pose set to ({cmd.pose.x:.2f}, {cmd.pose.y:.2f}, {cmd.pose.theta:.3f})")
