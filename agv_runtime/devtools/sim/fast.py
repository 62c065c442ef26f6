"""Fast lockstep simulation: controller, world, robot, LiDAR and collision in simulated time.

No sockets, no clock: tick k happens at simulated t = k * period. Each tick: ray-cast a scan at
the robot's pose (stamp t), check the goal, ask the controller for a command, turn it into wheel
speeds, drive the robot for one period in sub-steps and check every sub-step for contact. The
same world, start, goals, settings, seed and controller give the same result bit for bit (only
the wall-clock tick timings differ). Units: metres, radians, seconds; map frame.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Optional, Protocol

import numpy as np

from agv_runtime.devtools.sim.collision import ClearanceField, check_motion
from agv_runtime.devtools.sim.contact import ContactInfo, body_speeds, hit_kind, nearest_dynamic
from agv_runtime.devtools.sim.odometry_noise import OdometryCorruptor, OdometryNoiseParams
from agv_runtime.devtools.sim.raycast import LidarModel, simulate_scan
from agv_runtime.devtools.sim.robot import DriveGeometry, RobotState, body_to_wheels, step_robot
from agv_runtime.devtools.sim.scenario import Scenario, SimSummary
from agv_runtime.devtools.sim.world import World
from agv_runtime.types import Pose2D, Scan, VelocityCommand


class Controller(Protocol):
    """What the runner drives: ``controller(scan, pose, t) -> VelocityCommand``.

    Optional members, used when present: ``set_goal(pose, goal_xy)`` (called before the first
    tick and whenever the runner moves on to the next goal), and integer counters ``replans``
    and ``stop_events`` (read at the end for the summary).
    """

    def __call__(self, scan: Scan, pose: Pose2D, t: float) -> VelocityCommand: ...


@dataclass(frozen=True)
class FastSettings:
    """Runner settings. ``period``: control period T (s); ``robot_radius`` (m) for collision and
    clearance; ``goal_tolerance`` (m): a goal counts as reached when the centre is nearer;
    ``sample_step_m``: the most the robot and any obstacle may move relative to each other
    between two collision samples (m); ``stop_on_collision``: end the run at the first contact;
    ``seed``: LiDAR noise; ``to_wheels``: (cmd, drive) -> (left, right) rad/s."""

    period: float = 0.05
    robot_radius: float = 0.25
    goal_tolerance: float = 0.2
    drive: DriveGeometry = DriveGeometry()
    lidar: LidarModel = LidarModel()
    seed: int = 0
    sample_step_m: float = 0.01
    max_substeps: int = 200
    stop_on_collision: bool = True
    to_wheels: Callable[[VelocityCommand, DriveGeometry], tuple[float, float]] = body_to_wheels


@dataclass
class FastResult:
    """The summary plus the recorded run: tick times (s), poses at the ticks [x, y, theta],
    commands [v, omega], the densely sampled ``track`` [t, x, y, theta] (all sub-steps), the
    times the goals were reached, and where the first contact happened (if any): ``contact``
    (t, x, y) and ``contact_info`` (speeds at the contact, what was hit; see sim.contact)."""

    summary: SimSummary
    times: np.ndarray
    poses: np.ndarray
    commands: np.ndarray
    track: np.ndarray
    goal_times: list[float] = field(default_factory=list)
    contact: Optional[tuple[float, float, float]] = None  # (t, x, y)
    contact_info: Optional[ContactInfo] = None


class _Plant:
    """The physical side of a lockstep run: the true robot state in the world, stepped by wheel
    speeds, with contact and clearance checked on sub-steps and the driven track recorded."""

    def __init__(self, world: World, start: Pose2D, settings: FastSettings):
        self.world = world
        self.settings = settings
        self.field = ClearanceField(world, settings.robot_radius)
        self.obstacle_speed = world.max_obstacle_speed()
        self.state = RobotState(start)
        first = check_motion(self.field, np.array([[start.x, start.y, start.theta]]), np.array([0.0]))
        self.min_clear = first.min_clearance
        self.contact: Optional[tuple[float, float, float]] = (0.0, start.x, start.y) if first.collided else None
        self.contact_info: Optional[ContactInfo] = None
        if first.collided:
            self.contact_info = ContactInfo(0.0, start.x, start.y, 0.0, 0.0, (0.0, 0.0), 0.0, 0.0, (0.0, 0.0),
                                            hit_kind(self.field, (start.x, start.y), 0.0),
                                            *nearest_dynamic(world, start.x, start.y, start.theta, 0.0))
        self.track = [np.array([[0.0, start.x, start.y, start.theta]])]
        self.path_len = 0.0

    def advance(self, left: float, right: float, t0: float, dt: float,
                command: Optional[VelocityCommand] = None) -> None:
        """Drive for ``dt`` (s) from simulated time ``t0`` with wheel speeds (rad/s), in enough
        sub-steps that robot and obstacles move at most ``sample_step_m`` between checks.
        ``command``: the body command behind the wheel speeds, recorded at a first contact."""
        st, drive = self.settings, self.settings.drive
        state = self.state
        wheel_peak = max(abs(left), abs(right), abs(state.left_rad_s), abs(state.right_rad_s))
        travel = (wheel_peak * drive.wheel_radius + self.obstacle_speed) * dt
        n = min(st.max_substeps, max(1, math.ceil(travel / st.sample_step_m)))
        held = np.empty((n, 2))
        self.state, sub = step_robot(state, left, right, dt, drive, substeps=n, wheels_out=held)
        sub_t = t0 + dt * np.arange(1, n + 1) / n
        chk = check_motion(self.field, sub[1:], sub_t)
        self.min_clear = min(self.min_clear, chk.min_clearance)
        seg = np.diff(sub[:, :2], axis=0)
        self.path_len += float(np.hypot(seg[:, 0], seg[:, 1]).sum())
        self.track.append(np.column_stack([sub_t, sub[1:]]))
        if chk.collided and self.contact is None:
            k = chk.first_contact_index
            c = sub[1 + k]
            self.contact = (chk.first_contact_time, float(c[0]), float(c[1]))
            wl, wr = float(held[k, 0]), float(held[k, 1])
            tv, tw = body_speeds(wl, wr, drive.wheel_radius, drive.track_width)
            if command is None:
                command = VelocityCommand(*body_speeds(left, right, drive.wheel_radius, drive.track_width))
            bearing, which = nearest_dynamic(self.world, float(c[0]), float(c[1]), float(c[2]),
                                             float(chk.first_contact_time))
            self.contact_info = ContactInfo(
                t=float(chk.first_contact_time), x=float(c[0]), y=float(c[1]), true_v=tv, true_omega=tw,
                true_wheels=(wl, wr), cmd_v=float(command.v), cmd_omega=float(command.omega),
                cmd_wheels=(float(left), float(right)), hit=hit_kind(self.field, (float(c[0]), float(c[1])),
                                                                     float(chk.first_contact_time)),
                bearing=bearing, dynamic=which)


def run_fast(world: World, start: Pose2D, goals: Sequence[tuple[float, float]], controller: Controller,
             settings: FastSettings, time_limit: float) -> FastResult:
    """Run ``controller`` from ``start`` through ``goals`` in turn until all are reached, the
    robot collides (with ``stop_on_collision``) or ``time_limit`` (s, simulated) passes.

    The simple protocol (a scan every tick at the true pose, no safety layer): for unit tests of
    the simulator and for controllers written in a test. The runtime's own path, with the
    safety supervisor, odometry and the LiDAR's own rate, is :func:`run_core`.
    """
    if not goals:
        raise ValueError("run_fast needs at least one goal")
    rng = np.random.default_rng(settings.seed)
    plant = _Plant(world, start, settings)
    T = settings.period
    drive = settings.drive
    goal_idx = 0
    set_goal = getattr(controller, "set_goal", None)
    if set_goal is not None:
        set_goal(start, tuple(goals[0]))

    times, poses, cmds, tick_ms = [], [], [], []
    goal_times: list[float] = []
    n_ticks = int(math.floor(time_limit / T + 1e-9))
    t = 0.0
    k = 0
    while plant.contact is None or not settings.stop_on_collision:
        t = k * T
        pose = plant.state.pose
        gx, gy = goals[goal_idx]
        if math.hypot(gx - pose.x, gy - pose.y) < settings.goal_tolerance:
            goal_times.append(t)
            goal_idx += 1
            if goal_idx == len(goals):
                break
            if set_goal is not None:
                set_goal(pose, tuple(goals[goal_idx]))
        if k >= n_ticks:
            break
        sim = simulate_scan(world, pose, t, settings.lidar, rng)
        t0 = time.perf_counter()
        cmd = controller(sim.scan, pose, t)
        tick_ms.append((time.perf_counter() - t0) * 1e3)
        left, right = settings.to_wheels(cmd, drive)
        plant.advance(left, right, t, T, cmd)
        times.append(t)
        poses.append((pose.x, pose.y, pose.theta))
        cmds.append((cmd.v, cmd.omega))
        k += 1

    contact = plant.contact
    reached = goal_idx == len(goals)
    end_t = goal_times[-1] if reached else (contact[0] if contact and settings.stop_on_collision else k * T)
    ms = np.asarray(tick_ms) if tick_ms else np.zeros(1)
    summary = SimSummary(
        reached=reached,
        collision=contact is not None,
        time_s=float(end_t),
        path_length_m=plant.path_len,
        min_clearance_m=float(plant.min_clear),
        ticks=len(times),
        tick_ms_p50=float(np.percentile(ms, 50)),
        tick_ms_p99=float(np.percentile(ms, 99)),
        replans=int(getattr(controller, "replans", 0)),
        stop_events=int(getattr(controller, "stop_events", 0)),
        extra={"goals_reached": len(goal_times), **collision_extra(plant.contact_info)},
    )
    return FastResult(
        summary=summary,
        times=np.asarray(times, dtype=np.float64),
        poses=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
        commands=np.asarray(cmds, dtype=np.float64).reshape(-1, 2),
        track=np.vstack(plant.track),
        goal_times=goal_times,
        contact=contact,
        contact_info=plant.contact_info,
    )


def collision_extra(info: Optional[ContactInfo]) -> dict:
    """SimSummary.extra keys of the collision split: ``collision_moving`` (None without a
    contact) and ``contact`` (ContactInfo.as_dict(), None without one)."""
    if info is None:
        return {"collision_moving": None, "contact": None}
    return {"collision_moving": info.moving, "contact": info.as_dict()}


def settings_for(scn: Scenario, cfg=None, seed: int = 0, **kw) -> FastSettings:
    """FastSettings from a scenario and (optionally) a runtime Config: period, robot radius,
    goal tolerance, wheel geometry and the scenario's LiDAR (mount and orientation from
    ``cfg.lidar``)."""
    if cfg is None:
        return FastSettings(lidar=scn.lidar.model(), seed=seed, **kw)
    li = cfg.lidar
    return FastSettings(
        period=cfg.control.period,
        robot_radius=cfg.robot.radius,
        goal_tolerance=cfg.planner.local.goal_tolerance,
        drive=DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width),
        lidar=scn.lidar.model(mount=Pose2D(li.mount_x, li.mount_y, li.mount_yaw), upside_down=li.upside_down),
        seed=seed,
        **kw,
    )


def run_scenario_fast(scn: Scenario, grid, controller: Controller, settings: FastSettings) -> FastResult:
    """:func:`run_fast` on a loaded scenario and its (already loaded) map ``grid``."""
    return run_fast(scn.world(grid), scn.start, scn.goals, controller, settings, scn.time_limit)


# ============================================================================================
# The runtime's own tick in simulated time.


@dataclass(frozen=True)
class CoreSettings:
    """What :func:`run_core` needs beyond the runtime Config.

    ``lidar``: the simulated sensor (its ``frequency`` sets when scans exist); ``odometry``:
    the encoder corruption (wheel slip, noise); ``seed``: LiDAR range noise. ``arrival_slack``
    (m): a goal counts as reached when the runtime reports arrival and the *true* centre is
    within ``planner.local.goal_tolerance + arrival_slack`` of it (the runtime stops on its
    estimate; an arrival farther off is a wrong arrival and ends the run as a failure).
    ``progress``: called about every ``progress_every`` simulated seconds with a
    :class:`Progress`.
    """

    lidar: LidarModel = LidarModel()
    odometry: OdometryNoiseParams = OdometryNoiseParams()
    seed: int = 0
    planner: str = "hybrid"
    arrival_slack: float = 0.1
    sample_step_m: float = 0.01
    max_substeps: int = 200
    stop_on_collision: bool = True
    progress: Optional[Callable[[Progress], None]] = None
    progress_every: float = 1.0


@dataclass(frozen=True)
class Progress:
    """A live view of a run: simulated time (s), true distance to the current goal (m), speed
    commanded (m/s), safety health and mode, goal index."""

    t: float
    goal_index: int
    dist_to_goal: float
    v: float
    omega: float
    health: str
    mode: str


@dataclass
class CoreResult(FastResult):
    """:class:`FastResult` plus what the runtime thought: ``estimates`` [x, y, theta] beside the
    true ``poses`` at every tick, ``wheels`` [left, right] (rad/s), the per-tick safety
    ``health`` and planner ``status``, every plan installed (``plans``: (reason, GlobalPlan)),
    the core's ``events`` as (t, text), the ``end`` reason, and the stamp of the scan each tick
    used (``scan_stamps``, s)."""

    estimates: np.ndarray = None  # type: ignore[assignment]
    wheels: np.ndarray = None  # type: ignore[assignment]
    health: list = field(default_factory=list)
    status: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    events: list = field(default_factory=list)
    end: str = ""
    scan_stamps: np.ndarray = None  # type: ignore[assignment]


def pose_error_stats(truth: np.ndarray, estimate: np.ndarray) -> dict:
    """Position error |estimate - truth| (m) RMS and max, heading error (rad) RMS and max."""
    if truth.shape[0] == 0:
        return {"pose_rms_m": 0.0, "pose_max_m": 0.0, "heading_rms_rad": 0.0, "heading_max_rad": 0.0}
    e = np.hypot(estimate[:, 0] - truth[:, 0], estimate[:, 1] - truth[:, 1])
    dth = np.abs(np.arctan2(np.sin(estimate[:, 2] - truth[:, 2]), np.cos(estimate[:, 2] - truth[:, 2])))
    return {"pose_rms_m": float(np.sqrt(np.mean(e * e))), "pose_max_m": float(e.max()),
            "heading_rms_rad": float(np.sqrt(np.mean(dth * dth))), "heading_max_rad": float(dth.max())}


class Fleet(Protocol):
    """A master that drives the core instead of ``goals`` (e.g. the VDA 5050 bridge):
    ``commands(t)`` before each tick, ``observe(out, t)`` after it, ``done(t)`` ends the run."""

    def commands(self, now: float) -> tuple: ...

    def observe(self, out, now: float) -> None: ...

    def done(self, now: float) -> bool: ...


def run_core(world: World, start: Pose2D, goals: Sequence[tuple[float, float]], cfg, grid,
             settings: CoreSettings, time_limit: float, global_planner=None,
             fleet: Optional[Fleet] = None) -> CoreResult:
    """Lockstep run of :class:`agv_runtime.runtime.core.RuntimeCore` (exactly the robot's tick)
    against the simulated world, in simulated time, deterministic.

    Per tick k at t = k * control.period: the newest scan is the one stamped at the last scan
    time n / f <= t (f = ``settings.lidar.frequency``), ray-cast at the true pose at that
    instant (the motion between ticks is split there); the wheel odometry is the simulated
    wheels' cumulative travel at t passed through the odometry noise model; goals are sent as
    GoalRequest commands (the first at tick 0, the next on the tick after the core reports
    arrival); a PlanJob is computed synchronously and delivered before the next tick; the
    core's wheel speeds drive the simulated robot for one period (step_robot, exact arcs on
    sub-steps checked for contact). Replans = plan jobs other than a new goal's; stop events =
    ticks where the safety supervisor gains a stop reason after a tick with none.

    With a ``fleet`` (and no ``goals``) the fleet's commands drive the core instead and the run
    ends when ``fleet.done(t)`` (end "fleet_done") or at the time limit.

    ``end`` (also ``summary.extra["end"]``): ``reached``; ``collision`` (the first contact, with
    ``contact_info`` and ``extra["collision_moving"]``); ``time_limit``; ``wrong_arrival`` (the
    runtime reported arrival away from the true goal); ``goal_rejected`` (no plan for a goal) or
    ``failed`` (the core's mode ``failed``: it gave the goal up), with the runtime's reason in
    ``extra["failure_reason"]``.
    """
    from agv_runtime.devtools.sim.baselines import make_core
    from agv_runtime.runtime.core import GoalRequest, TickInputs
    from agv_runtime.types import WheelOdometry

    if not goals and fleet is None:
        raise ValueError("run_core needs at least one goal (or a fleet)")
    x0, y0, th0 = cfg.mission.initial_pose
    if (x0, y0, th0) != (start.x, start.y, start.theta) or cfg.mission.goal is not None:
        import dataclasses

        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(
            cfg.mission, initial_pose=(start.x, start.y, start.theta), goal=None))
    T = float(cfg.control.period)
    drive = DriveGeometry(cfg.drives.wheel_radius, cfg.drives.track_width, cfg.drives.max_wheel_rad_s)
    fs = FastSettings(period=T, robot_radius=cfg.robot.radius, goal_tolerance=cfg.planner.local.goal_tolerance,
                      drive=drive, lidar=settings.lidar, seed=settings.seed, sample_step_m=settings.sample_step_m,
                      max_substeps=settings.max_substeps, stop_on_collision=settings.stop_on_collision)
    plant = _Plant(world, start, fs)
    core = make_core(cfg, grid, settings.planner, global_planner)
    rng = np.random.default_rng(settings.seed)
    corrupt = OdometryCorruptor(settings.odometry)
    f = float(settings.lidar.frequency)
    arrive_tol = cfg.planner.local.goal_tolerance + settings.arrival_slack

    def scan_index(t: float) -> int:
        return int(math.floor(t * f + 1e-9))

    scan = simulate_scan(world, start, 0.0, settings.lidar, rng).scan
    scan_seq = 0
    pending_scan_pose: Optional[Pose2D] = None  # true pose at the newest scan instant, if new
    commands: list = [GoalRequest(float(goals[0][0]), float(goals[0][1]), "sim")] if goals else []
    goal_idx = 0
    awaiting = bool(goals)
    times, poses, ests, cmds, wheels, tick_ms, health, status = [], [], [], [], [], [], [], []
    stamps = []
    plans, events, goal_times = [], [], []
    replans = stop_events = slowed = 0
    had_reason = False
    reason_ticks: dict[str, int] = {}
    stop_reasons: dict[str, int] = {}  # per reason: the stop events it was part of
    plan_ms: list[float] = []
    n_ticks = int(math.floor(time_limit / T + 1e-9))
    end = "time_limit"
    failure = ""
    next_progress = 0.0
    k = 0
    while True:
        t = k * T
        if plant.contact is not None and settings.stop_on_collision:
            end = "collision"
            break
        if k > n_ticks:
            break
        n = scan_index(t)
        if n != scan_seq:
            sp = pending_scan_pose if pending_scan_pose is not None else plant.state.pose
            scan = simulate_scan(world, sp, n / f, settings.lidar, rng).scan
            scan_seq = n
        st = plant.state
        ml, mr = corrupt.update(st.left_pos_rad * drive.wheel_radius, st.right_pos_rad * drive.wheel_radius)
        odom = WheelOdometry(t, ml, mr)
        if fleet is not None:
            commands = list(commands) + list(fleet.commands(t))
        t0 = time.perf_counter()
        out = core.tick(TickInputs(now=t, scan=scan, scan_seq=scan_seq, odometry=odom, odometry_seq=k,
                                   commands=tuple(commands)))
        tick_ms.append((time.perf_counter() - t0) * 1e3)
        commands = []
        for e in out.events:
            events.append((t, e))
        if out.plan_job is not None:
            job = out.plan_job
            outcome = core.compute_plan(job)
            core.deliver_plan(outcome)
            if outcome.plan is not None:
                plan_ms.append(float(outcome.plan.plan_ms))
                plans.append((job.reason, outcome.plan))
            if job.reason != "goal":
                replans += 1
        reasons = out.safety.reasons
        # Ticks the safety fields' warning or approach law drove slower than the planner asked.
        reading = out.safety.fields
        if reading is not None and out.safety.allowed and abs(out.command.v) < abs(out.planner_command.v):
            cap = reading.cap_forward if out.planner_command.v > 0.0 else reading.cap_reverse
            slowed += cap < abs(out.planner_command.v)
        if reasons and not had_reason:
            stop_events += 1
            for r in reasons:
                stop_reasons[r.value] = stop_reasons.get(r.value, 0) + 1
        had_reason = bool(reasons)
        for r in reasons:
            reason_ticks[r.value] = reason_ticks.get(r.value, 0) + 1
        pose = st.pose
        est = out.pose.pose if out.pose is not None else pose
        times.append(t)
        stamps.append(scan.stamp)
        poses.append((pose.x, pose.y, pose.theta))
        ests.append((est.x, est.y, est.theta))
        cmds.append((out.command.v, out.command.omega))
        wheels.append(out.wheels)
        health.append(out.safety.health.value)
        status.append(out.diagnostics.status if out.diagnostics is not None else "")
        if fleet is not None:
            fleet.observe(out, t)
            if fleet.done(t):
                end = "fleet_done"
                break
        gx, gy = goals[goal_idx] if goals else (math.nan, math.nan)
        true_dist = math.hypot(gx - pose.x, gy - pose.y)
        if settings.progress is not None and t >= next_progress:
            settings.progress(Progress(t, goal_idx, true_dist, out.command.v, out.command.omega,
                                       out.safety.health.value, out.mode))
            next_progress = t + settings.progress_every
        mode = _mode_name(out.mode)
        if awaiting and mode == "arrived":
            awaiting = False
            if true_dist >= arrive_tol:
                end = "wrong_arrival"
                events.append((t, f"arrived {true_dist:.2f} m from goal {goal_idx} (true pose)"))
                break
            goal_times.append(t)
            goal_idx += 1
            if goal_idx == len(goals):
                end = "reached"
                break
            commands = [GoalRequest(float(goals[goal_idx][0]), float(goals[goal_idx][1]), "sim")]
            awaiting = True
        elif mode == "idle" and awaiting and k > 0 and core.open_job is None and core.goal is None:
            end = "goal_rejected"
            failure = _failure_reason(out, events, "goal rejected:")
            break
        elif mode == "failed" and awaiting:
            # The runtime gave the goal up (a recovery budget ran out): pass its reason on.
            end = "failed"
            failure = core.failure or _failure_reason(out, events, "")
            events.append((t, f"goal {goal_idx} failed: {failure}"))
            break
        if k >= n_ticks:
            break
        # Drive one period, split at the newest scan instant inside it (if any) so the next
        # tick's scan is cast from the pose the robot truly had then.
        left, right = out.wheels
        s_next = scan_index(t + T) / f
        if t + 1e-12 < s_next < t + T - 1e-9:
            plant.advance(left, right, t, s_next - t, out.command)
            pending_scan_pose = plant.state.pose
            plant.advance(left, right, s_next, t + T - s_next, out.command)
        else:
            plant.advance(left, right, t, T, out.command)
            pending_scan_pose = plant.state.pose if s_next > t + 1e-12 else None
        k += 1

    contact = plant.contact
    reached = end == "reached"
    if end == "time_limit" and not failure and times:
        # Not a silent stall: say what the runtime was doing when the time ran out.
        diag = out.diagnostics
        doing = _mode_name(out.mode)
        if diag is not None and diag.recovery:
            doing += f" ({diag.recovery}: {diag.recovery_reason})" if diag.recovery_reason else f" ({diag.recovery})"
        failure = f"time limit while {doing}"
    end_t = goal_times[-1] if reached else (contact[0] if contact is not None and end == "collision" else times[-1])
    ms = np.asarray(tick_ms) if tick_ms else np.zeros(1)
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    E = np.asarray(ests, dtype=np.float64).reshape(-1, 3)
    extra = {"planner": settings.planner, "end": end, "goals_reached": len(goal_times),
             "failure": core.failure,
             "localization": cfg.localization.method, **pose_error_stats(P, E),
             "stop_reason_ticks": dict(sorted(reason_ticks.items())),
             "stop_reasons": dict(sorted(stop_reasons.items())), "field_slowdown_ticks": slowed,
             "plan_ms_max": max(plan_ms, default=0.0), "slip_events": corrupt.slip_events,
             "failure_reason": failure, **collision_extra(plant.contact_info)}
    summary = SimSummary(
        reached=reached and contact is None,
        collision=contact is not None,
        time_s=float(end_t),
        path_length_m=plant.path_len,
        min_clearance_m=float(plant.min_clear),
        ticks=len(times),
        tick_ms_p50=float(np.percentile(ms, 50)),
        tick_ms_p99=float(np.percentile(ms, 99)),
        replans=replans,
        stop_events=stop_events,
        extra=extra,
    )
    return CoreResult(
        summary=summary, times=np.asarray(times, dtype=np.float64), poses=P,
        commands=np.asarray(cmds, dtype=np.float64).reshape(-1, 2), track=np.vstack(plant.track),
        goal_times=goal_times, contact=contact, contact_info=plant.contact_info, estimates=E,
        wheels=np.asarray(wheels, dtype=np.float64).reshape(-1, 2), health=health, status=status,
        plans=plans, events=events, end=end, scan_stamps=np.asarray(stamps, dtype=np.float64),
    )


def _mode_name(mode) -> str:
    """The core's mode as text (a str, or an enum whose value is the text)."""
    return str(getattr(mode, "value", mode))


def _failure_reason(out, events: list, prefix: str) -> str:
    """Why the core gave a goal up: its own reason field when it has one (``failure_reason`` on
    the tick output or its diagnostics), else the newest event (with ``prefix`` cut off)."""
    for holder in (out, getattr(out, "diagnostics", None)):
        reason = getattr(holder, "failure_reason", None)
        if reason:
            return str(getattr(reason, "value", reason))
    for _, text in reversed(events):
        text = str(text)
        if text.startswith(prefix):
            return text[len(prefix):].strip()
    return ""


def odometry_params(cfg) -> OdometryNoiseParams:
    """The encoder corruption of ``cfg.sim.odometry`` (seeded by ``cfg.sim.seed``)."""
    o = cfg.sim.odometry
    return OdometryNoiseParams(scale_std=o.scale_std, track_bias=o.track_bias, noise_std=o.noise_std,
                               slip_rate=o.slip_rate, slip_length=o.slip_length, slip_gain=o.slip_gain,
                               seed=int(cfg.sim.seed) + 1)


def core_settings_for(scn: Scenario, cfg, planner: str = "hybrid", **kw) -> CoreSettings:
    """CoreSettings for scenario ``scn`` under runtime config ``cfg``: the scenario's LiDAR
    (mount and orientation from ``cfg.lidar``), ``cfg.sim.odometry`` and ``cfg.sim.seed``."""
    li = cfg.lidar
    lidar = scn.lidar.model(mount=Pose2D(li.mount_x, li.mount_y, li.mount_yaw), upside_down=li.upside_down)
    return CoreSettings(lidar=lidar, odometry=odometry_params(cfg), seed=int(cfg.sim.seed), planner=planner, **kw)


def run_scenario_core(scn: Scenario, cfg, grid, planner: str = "hybrid", global_planner=None, **kw) -> CoreResult:
    """:func:`run_core` on a loaded scenario, its config (see scenario.scenario_config) and map."""
    return run_core(scn.world(grid), scn.start, scn.goals, cfg, grid,
                    core_settings_for(scn, cfg, planner, **kw), scn.time_limit, global_planner)
