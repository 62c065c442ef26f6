"""The hybrid planner core (paper §5): safe A* once per goal, then every period key-point
switching (§4) and the adaptive-window local planner (§3).

:class:`HybridPlanner` is pure in the sense the runtime needs: ``step(scan, pose, t)`` reads no
clock, does no I/O and touches no global state, so the same sequence of inputs gives the same
commands bit for bit (offline replay). The only cross-thread entry is :meth:`install_plan` (and
:meth:`set_goal`, which plans and then installs): the plan is parked under a lock and taken over
at the start of the next ``step``.

Beyond the paper: acceleration limits (``robot.acc_max``, ``robot.alpha_max``), goal braking,
and replanning. When progress toward the subgoal stalls for ``planner.local.replan.stall_time``
or the robot faces a blocked aisle (no travelable region with the window at its minimum for
``replan.blocked_time``), ``step`` returns a :class:`ReplanRequest` in its diagnostics: the
obstacle points seen in recent scans (remembered for ``replan.obstacle_memory`` s, then they
expire) to be stamped into a copy of the map by ``GlobalPlanner.plan(..., extra_obstacles_xy)``.
The shell runs it off the control loop (:meth:`replan`) and hands the result to
:meth:`install_plan`; the simulator and replay do that synchronously at a fixed tick.

With ``planner.profile: robust`` (the default) the paper's command goes to the layers of
:mod:`agv_runtime.planning.robust` (obstacle memory, candidate motions against predicted people,
replanning on the memory, recoveries with a budget), which decide the command; ``paper`` is the
paper's reading alone, as above.

Plans are handed over with :meth:`install_plan` between periods, from the thread that calls
:meth:`step` (the runtime core's ``deliver_plan``); there is no second, cross-thread hand-over.

Frames: the pose, plan and goal are in the map frame (metres, radians, REP-103); the scan is in
the robot frame at that pose.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Optional

import numpy as np

from agv_runtime.config.loader import ConfigError
from agv_runtime.planning.adaptive_window import AdaptiveWindowPlanner, LocalDecision, check_scan, subgoal_polar
from agv_runtime.planning.direction import DIRECT, NO_REGION, OUTSIDE_FOV, REGIONS
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.planning.motion import people_rows
from agv_runtime.planning.obstacle_memory import ObstacleMemory
from agv_runtime.planning.robust import NO_PERCEPTION, Perception, RobustLayer
from agv_runtime.planning.switching import switch_subgoal
from agv_runtime.planning.velocity import limit_acceleration
from agv_runtime.types import STOP, Pose2D, Scan, VelocityCommand


class PlannerStatus(StrEnum):
    """LocalDiagnostics.status. A StrEnum: diagnostics, logs and telemetry carry its value, and it
    compares equal to that string."""

    IDLE = "idle"
    TRACKING = "tracking"
    GOAL_REACHED = "goal_reached"
    NO_REGION = NO_REGION  # no opening toward the subgoal: stop and turn
    TURN_TO_SUBGOAL = OUTSIDE_FOV  # the subgoal is outside the scan: turn in place
    REPLANNING = "replanning"
    RECOVERING = "recovering"
    FAILED = "failed"


# The status words by their module-level names (imported elsewhere).
IDLE = PlannerStatus.IDLE
TRACKING = PlannerStatus.TRACKING
GOAL_REACHED = PlannerStatus.GOAL_REACHED
STATUS_NO_REGION = PlannerStatus.NO_REGION
STATUS_TURN_TO_SUBGOAL = PlannerStatus.TURN_TO_SUBGOAL
REPLANNING = PlannerStatus.REPLANNING
RECOVERING = PlannerStatus.RECOVERING
FAILED = PlannerStatus.FAILED

# Replan reasons.
STALL = "stall"
BLOCKED = "blocked"

# Memory cells within a moving person's radius plus this (m) are forgotten each scan.
PERSON_CLEAR = 0.1

_EMPTY_REGIONS = np.zeros((0, 2), dtype=np.float64)
_EMPTY_POINTS = np.zeros((0, 2), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class ReplanRequest:
    """Ask the shell for a new global plan (map frame, metres).

    Run ``GlobalPlanner.plan(start_xy, goal_xy, extra_obstacles_xy=obstacles_xy)`` (or
    :meth:`HybridPlanner.replan`) off the control loop and hand the plan to
    :meth:`HybridPlanner.install_plan`. ``obstacles_xy`` (M, 2): centres of the map cells hit
    by recent scan points, already free in the map. ``reason``: "stall" or "blocked"; ``t``:
    the step time that raised it.
    """

    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    obstacles_xy: np.ndarray
    reason: str = ""
    t: float = 0.0


@dataclass(frozen=True, eq=False)
class LocalDiagnostics:
    """What one period decided and why (angles rad robot frame, distances m, time s).

    ``status``: "idle" (no plan), "tracking", "goal_reached", "no_region", "turn_to_subgoal",
    "replanning" (a replan is pending; the robot keeps tracking the old plan meanwhile),
    "recovering" (robust profile: a recovery behaviour runs, ``recovery`` says which and
    ``recovery_reason`` why) or "failed" (the recovery budget is spent: ``failure`` says why).
    Robust profile: ``motion`` is the candidate the motion layer chose ("nominal" = the paper's
    command), ``admissible`` how many candidates passed its checks, ``people`` the moving tracks it
    saw, ``people_ttc`` (s) the first predicted contact with one on the chosen motion,
    ``remaining`` (m) the path still to drive.
    ``mode`` is the local planner's case whatever the status: "regions" (eq. 12-15), "direct"
    (subgoal in plain sight), "no_region", "turn_to_subgoal", or "" when it did not run.
    ``r_win`` is the window used this period and ``r_win_next`` the one for the next (eq. 19);
    ``psi`` = |Psi|_t (eq. 18), ``dr`` = Delta r_win (eq. 21-23). ``regions`` (R, 2): the
    travelable runs as [right (lower), left (upper)] beam angles; ``region`` is the index of
    Psi(Phi*) in them (-1 if none). ``phi_gt``, ``phi_saf``, ``phi_smo``, ``phi_star``: eq.
    12-15 (NaN where the case does not define them). ``raw_command``: eq. 16-17 with the
    paper's limits, before the acceleration limit. ``replan_request`` is set on the one period
    that raised it.
    """

    t: float
    status: PlannerStatus
    mode: str = ""
    plan_id: int = 0
    subgoal_index: int = -1
    key_point_count: int = 0
    subgoal_xy: Optional[tuple[float, float]] = None
    switch_reason: str = ""
    dist_to_subgoal: float = math.nan
    dist_to_goal: float = math.nan
    theta_gr: float = math.nan
    r_win: float = math.nan
    r_win_next: float = math.nan
    psi: float = math.nan
    dr: float = math.nan
    regions: np.ndarray = field(default_factory=lambda: _EMPTY_REGIONS)
    region: int = -1
    phi_t: float = math.nan
    phi_gt: float = math.nan
    phi_saf: float = math.nan
    phi_smo: float = math.nan
    phi_star: float = math.nan
    dw_rob: float = math.nan
    raw_command: VelocityCommand = STOP
    replan_request: Optional[ReplanRequest] = None
    replan_pending: bool = False
    replan_reason: str = ""
    replan_count: int = 0
    motion: str = ""
    admissible: int = 0
    people: int = 0
    people_ttc: float = math.inf
    recovery: str = ""
    recovery_reason: str = ""
    failure: str = ""
    remaining: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (lists for arrays)."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, VelocityCommand):
                value = {"v": value.v, "omega": value.omega}
            elif isinstance(value, ReplanRequest):
                value = {"start_xy": list(value.start_xy), "goal_xy": list(value.goal_xy),
                         "obstacles": int(value.obstacles_xy.shape[0]), "reason": value.reason, "t": value.t}
            elif isinstance(value, tuple):
                value = list(value)
            out[name] = value
        return out


@dataclass(frozen=True, eq=False)
class StepResult:
    command: VelocityCommand
    diagnostics: LocalDiagnostics


@dataclass
class _Tracking:
    """Mutable per-plan state, owned by ``step``."""

    plan: Any
    plan_id: int
    path_xy: np.ndarray
    key_points_xy: np.ndarray
    key_point_indices: np.ndarray
    index: int
    r_win: float
    started: bool = False
    reached: bool = False
    best_dist: float = math.inf
    best_index: int = -1
    progress_t: float = 0.0
    blocked_since: Optional[float] = None
    turning: int = -1  # the key point the last period turned in place toward (outside the view); -1 none


class HybridPlanner:
    """Safe A* + key points + adaptive window, as a deterministic core (see module docstring).

    ``grid``: the map; ``cfg``: the whole :class:`~agv_runtime.config.Config` (``robot``,
    ``control.period``, ``planner.global``, ``planner.local``). ``global_planner``: an already
    built ``GlobalPlanner`` for this grid (optional; built lazily on the first plan otherwise).
    Raises :class:`ConfigError` when ``planner.local.r_win_min`` is not above ``robot.radius``, or
    when ``planner.local.near_field_range`` does not reach beyond the clearance disk and stand-off
    (derived from the safety stop zone, see :func:`~agv_runtime.planning.clearance.clearance_margins`).
    """

    def __init__(self, grid: GridMap, cfg: Any, global_planner: Any = None, memory: Any = None):
        local = cfg.planner.local
        if not local.r_win_min > cfg.robot.radius:
            raise ConfigError("planner.local.r_win_min",
                              f"expected > robot.radius ({cfg.robot.radius}), got {local.r_win_min} (eq. 20)")
        self.grid = grid
        self.cfg = cfg
        self.local_cfg = local
        self.replan_cfg = local.replan
        self.period = float(cfg.control.period)
        self.local = AdaptiveWindowPlanner(local, cfg.robot, self.period, cfg.safety)
        m = self.local.margins
        if local.near_field and not local.near_field_range > m.radius + m.standoff:
            # The near-field check must see beyond the zone it keeps the robot out of.
            raise ConfigError("planner.local.near_field_range",
                              f"expected > the clearance disk plus stand-off ({m.radius + m.standoff:.3g} m: "
                              "robot.radius, safety.lateral_margin, safety.stop_distance, planner.local.safety_margin), "
                              f"got {local.near_field_range}")
        self._global = global_planner
        self.robust = cfg.planner.profile == "robust"
        if self.robust and memory is None:
            memory = ObstacleMemory(grid, cfg.planner.memory, cfg.planner.global_.unknown_is_obstacle)
        # The obstacle memory (robust profile), updated here with every new scan.
        self.memory = memory if self.robust else None
        self._memory_stamp = math.nan
        self._robust = RobustLayer(grid, cfg, self.memory, self.global_planner().risk_map) if self.robust else None
        self._pending_plan: Any = None
        self._pending_id = 0
        self._pending_is_replan: Optional[bool] = None
        self._next_id = 0
        self._track: Optional[_Tracking] = None
        self._previous = STOP
        self._memory: deque[tuple[float, np.ndarray]] = deque()
        self._last_sample_t = -math.inf
        self._replan_pending = False
        self._last_request_t = -math.inf
        self._replan_count = 0
        self._replan_reason = ""
        self._cancel = False
        self._obstacle_mask = grid.obstacle_mask(cfg.planner.global_.unknown_is_obstacle)

    # ----------------------------------------------------------------- planning (any thread)
    def global_planner(self) -> Any:
        """The safe A* planner for this grid (built on first use)."""
        if self._global is None:
            from agv_runtime.planning.global_planner import GlobalPlanner

            self._global = GlobalPlanner(self.grid, self.cfg.robot.radius, self.cfg.planner.global_,
                                         thin_keys=self.robust)
        return self._global

    def plan_to(self, start_xy: Iterable[float], goal_xy: Iterable[float], extra_obstacles_xy: Optional[np.ndarray] = None) -> Any:
        """Run safe A* + key points (§1-2); does not install. Raises PlanningError subclasses."""
        return self.global_planner().plan(tuple(map(float, start_xy)), tuple(map(float, goal_xy)),
                                          extra_obstacles_xy=extra_obstacles_xy)

    def replan(self, request: ReplanRequest) -> Any:
        """Run a :class:`ReplanRequest` (off the control loop); install the result yourself."""
        return self.plan_to(request.start_xy, request.goal_xy, request.obstacles_xy)

    def set_goal(self, pose: Pose2D, goal_xy: Iterable[float]) -> Any:
        """§5 "on a new goal": plan from ``pose`` to ``goal_xy`` and install; returns the GlobalPlan.

        The plan takes effect at the next :meth:`step`.
        """
        plan = self.plan_to((pose.x, pose.y), goal_xy)
        self.install_plan(plan)
        return plan

    def install_plan(self, plan: Any, is_replan: Optional[bool] = None) -> int:
        """Hand over a plan (any object with ``path_xy``, ``key_point_indices``, ``key_points_xy``).

        Call it between periods from the thread that calls :meth:`step`; the plan is taken over
        at the start of the next one. Returns the plan id that diagnostics will report.
        """
        kp = np.asarray(plan.key_points_xy, dtype=np.float64)
        if kp.ndim != 2 or kp.shape[0] < 1 or kp.shape[1] != 2:
            raise ValueError("plan.key_points_xy must be (K >= 1, 2)")
        self._next_id += 1
        self._pending_plan = plan
        self._pending_id = self._next_id
        self._pending_is_replan = is_replan
        return self._next_id

    def cancel(self) -> None:
        """Drop the current (and any parked) plan: the planner goes idle and commands stop."""
        self._pending_plan = None
        self._cancel = True

    def replan_failed(self, t: float) -> None:
        """The shell found no plan for the last request: keep the current plan and ask again later."""
        self._replan_pending = False
        if self._robust is not None:
            self._robust.replan_failed(t)

    # ----------------------------------------------------------------- control period
    def step(self, scan: Scan, pose: Pose2D, t: float, perception: Optional[Perception] = None) -> StepResult:
        """One control period at time ``t`` (s): switching, local planner, command (§5).

        ``perception``: the moving people and their beams (robust profile; None = nobody)."""
        check_scan(scan)
        self._take_pending(t, pose)
        if not self.robust:
            self._remember(scan, pose, t)
        elif self.memory is not None and scan.stamp != self._memory_stamp:
            self._memory_stamp = scan.stamp
            perc = perception or NO_PERCEPTION
            # Where a moving person is, nothing static is: forget what was marked there before the
            # tracker knew them (their beams clear but do not mark from now on).
            rows = people_rows(perc.people)[:, :5]
            if perc.moving is not None:
                rows = rows[np.asarray(perc.moving, dtype=bool)]
            for x, y, _, _, r in rows:
                self.memory.clear_disk(float(x), float(y), float(r) + PERSON_CLEAR)
            self.memory.update(scan, pose, perc.moving_beams)
        tr = self._track
        if tr is None:
            return self._finish(STOP, LocalDiagnostics(t=t, status=IDLE, replan_count=self._replan_count))
        if not tr.started:
            tr.started = True
            tr.progress_t = t
        last = tr.key_points_xy.shape[0] - 1
        gx, gy = float(tr.key_points_xy[last, 0]), float(tr.key_points_xy[last, 1])
        dist_goal = math.hypot(gx - pose.x, gy - pose.y)
        base: dict[str, Any] = dict(t=t, plan_id=tr.plan_id, key_point_count=last + 1, dist_to_goal=dist_goal,
                                    replan_count=self._replan_count)
        if tr.reached:
            return self._finish(STOP, LocalDiagnostics(status=GOAL_REACHED, subgoal_index=last,
                                                       subgoal_xy=(gx, gy), **base))

        view = self.local.window(scan, tr.r_win)
        reachable = self._line_of_sight(tr, pose) if self.local_cfg.switch_line_of_sight else None
        sw = switch_subgoal(tr.index, tr.key_points_xy, tr.key_point_indices, tr.path_xy, pose.x, pose.y,
                            pose.theta, view.dw, scan.angle_min, scan.angle_increment, self.local_cfg.rg_min,
                            reachable)
        tr.index = sw.index
        sx, sy = float(tr.key_points_xy[tr.index, 0]), float(tr.key_points_xy[tr.index, 1])
        dist, theta_gr = subgoal_polar(pose.x, pose.y, pose.theta, sx, sy)
        regions = np.stack([scan.angles[view.starts], scan.angles[view.ends]], axis=1)
        base.update(subgoal_index=tr.index, subgoal_xy=(sx, sy), switch_reason=sw.reason,
                    dist_to_subgoal=dist, theta_gr=theta_gr, r_win=view.r_win, regions=regions)

        if tr.index == last and dist < self.local_cfg.goal_tolerance:
            tr.reached = True
            self._replan_pending = False
            return self._finish(STOP, LocalDiagnostics(status=GOAL_REACHED, r_win_next=view.r_win, **base))

        dec = self.local.decide(view, scan, dist, theta_gr, final_goal=tr.index == last,
                                turning=tr.turning == tr.index)
        tr.r_win = dec.r_win_next
        tr.turning = tr.index if dec.choice.kind == OUTSIDE_FOV else -1
        if self._robust is not None:
            return self._robust_step(tr, scan, pose, t, view, dec, dist_goal, (gx, gy), base,
                                     perception or NO_PERCEPTION)
        request, reason = self._watch(tr, dec, dist, t, pose, (gx, gy))
        cmd = limit_acceleration(dec.command, self._previous, self.cfg.robot.acc_max, self.cfg.robot.alpha_max,
                                 self.period)
        ch = dec.choice
        if self._replan_pending:
            status = REPLANNING
        elif ch.kind in (REGIONS, DIRECT):
            status = TRACKING
        else:
            status = PlannerStatus(ch.kind)  # no_region or turn_to_subgoal
        diag = LocalDiagnostics(
            status=status, mode=ch.kind, r_win_next=dec.r_win_next, psi=dec.psi, dr=dec.dr, region=ch.region,
            phi_t=ch.phi_t, phi_gt=ch.phi_gt, phi_saf=ch.phi_saf, phi_smo=ch.phi_smo, phi_star=ch.phi_star,
            dw_rob=dec.dw_rob, raw_command=dec.command, replan_request=request,
            replan_pending=self._replan_pending, replan_reason=reason, **base)
        return self._finish(cmd, diag)

    # ----------------------------------------------------------------- robust profile
    def _robust_step(self, tr: _Tracking, scan: Scan, pose: Pose2D, t: float, view: Any, dec: LocalDecision,
                     dist_goal: float, goal_xy: tuple[float, float], base: dict[str, Any],
                     perception: Perception) -> StepResult:
        """The robust layers decide the command (see :mod:`agv_runtime.planning.robust`)."""
        robust = self._robust
        assert robust is not None  # called only with the robust profile
        mc = self.cfg.planner.motion
        # The carrot is never nearer than a rollout at v_max reaches: the carrot term scores the
        # rollout's end against it, so a nearer carrot would make v = carrot / horizon the best
        # speed on an open, straight path (0.27 m/s with the 0.8 m minimum).
        # Not while people are tracked: the motion layer's yielding and escapes were tuned on the
        # nearer carrot, and driving at them faster leaves less room to yield.
        calm = people_rows(perception.people).shape[0] == 0
        reach = self.cfg.robot.v_max * mc.horizon if mc.carrot_reach and calm else 0.0
        carrot = min(max(view.r_win, mc.carrot_min, reach), mc.carrot_max)
        out = robust.step(scan, pose, t, dec.command, self._previous, carrot, dist_goal, perception)
        ch = dec.choice
        extra: dict[str, Any] = dict(
            mode=ch.kind, r_win_next=dec.r_win_next, psi=dec.psi, dr=dec.dr, region=ch.region,
            phi_t=ch.phi_t, phi_gt=ch.phi_gt, phi_saf=ch.phi_saf, phi_smo=ch.phi_smo,
            phi_star=ch.phi_star, dw_rob=dec.dw_rob, raw_command=dec.command, motion=out.motion,
            admissible=out.admissible, people=int(people_rows(perception.people).shape[0]),
            people_ttc=out.people_ttc, recovery=out.recovery, recovery_reason=out.recovery_reason,
            remaining=out.remaining,
        )
        if out.failed:
            self._track = None
            self._replan_pending = False
            return self._finish(STOP, LocalDiagnostics(status=FAILED, failure=out.failed, **extra, **base))
        rc = self.replan_cfg
        if self._replan_pending and t - self._last_request_t >= rc.min_interval:
            self._replan_pending = False  # the shell never answered: may ask again
        request = None
        if out.replan and not self._replan_pending:
            self._replan_pending = True
            self._replan_reason = out.replan
            self._last_request_t = t
            self._replan_count += 1
            request = ReplanRequest((float(pose.x), float(pose.y)), goal_xy,
                                    robust.replan_obstacles(pose, t), out.replan, t)
        cmd = limit_acceleration(out.command, self._previous, self.cfg.robot.acc_max, self.cfg.robot.alpha_max,
                                 self.period)
        if out.recovery:
            status = RECOVERING
        elif self._replan_pending:
            status = REPLANNING
        else:
            status = TRACKING
        diag = LocalDiagnostics(status=status, replan_request=request, replan_pending=self._replan_pending,
                                replan_reason=self._replan_reason if self._replan_pending else "", **extra, **base)
        return self._finish(cmd, diag)

    # ----------------------------------------------------------------- internals
    def _line_of_sight(self, tr: _Tracking, pose: Pose2D) -> Callable[[int], bool]:
        """``reachable(k)`` for switching step 3: the eq. 5-7 cells between the robot's cell
        and key point k's cell are all outside the map's C-space (beyond the paper, see
        :func:`switch_subgoal`). A robot off the map sees nothing as reachable."""
        from agv_runtime.planning.keypoints import segment_is_safe

        risk = self.global_planner().risk_map.risk
        g = self.grid
        cell_i, cell_j = g.world_to_cell(np.array([pose.x]), np.array([pose.y]))
        ri, rj = int(cell_i[0]), int(cell_j[0])
        cells = tr.plan.key_point_cells if hasattr(tr.plan, "key_point_cells") else None

        def reachable(k: int) -> bool:
            if cells is not None:
                ki, kj = int(cells[k, 0]), int(cells[k, 1])
            else:
                a, b = g.world_to_cell(tr.key_points_xy[k:k + 1, 0], tr.key_points_xy[k:k + 1, 1])
                ki, kj = int(a[0]), int(b[0])
            if not (0 <= ri < g.width and 0 <= rj < g.height):
                return False
            return bool(segment_is_safe(risk, ri, rj, ki, kj, math.inf))

        return reachable

    def _finish(self, cmd: VelocityCommand, diag: LocalDiagnostics) -> StepResult:
        self._previous = cmd
        return StepResult(cmd, diag)

    def _take_pending(self, t: float, pose: Optional[Pose2D] = None) -> None:
        plan, plan_id = self._pending_plan, self._pending_id
        self._pending_plan = None
        cancel = self._cancel
        self._cancel = False
        if cancel and plan is None:
            self._track = None
            self._replan_pending = False
            return
        if plan is None:
            return
        kp = np.asarray(plan.key_points_xy, dtype=np.float64)
        kpi = np.asarray(plan.key_point_indices, dtype=np.int64)
        path = np.asarray(plan.path_xy, dtype=np.float64)
        old = self._track
        # A replan keeps the window it had; a new goal starts from r_win_init. Without the
        # caller's word (install_plan(plan) alone), a plan that answers a pending request is a replan.
        replan = self._replan_pending if self._pending_is_replan is None else self._pending_is_replan
        keep = old is not None and replan and not old.reached
        if keep and self._robust is not None and self._robust.keeps_route(path, self._replan_reason, pose, t):
            self._replan_pending = False  # the current route stays (see RobustLayer.keeps_route)
            return
        r_win = old.r_win if old is not None and keep else self.local_cfg.r_win_init
        self._track = _Tracking(plan=plan, plan_id=plan_id, path_xy=path, key_points_xy=kp,
                                key_point_indices=kpi, index=1 if kp.shape[0] > 1 else 0, r_win=r_win)
        if self._robust is not None:
            self._robust.new_plan(path, new_goal=not keep, t=t)
        self._replan_pending = False

    def _remember(self, scan: Scan, pose: Pose2D, t: float) -> None:
        """Keep one scan's obstacle points (map frame) every ``replan.sample_period`` s."""
        rc = self.replan_cfg
        if not rc.enabled:
            return
        while self._memory and t - self._memory[0][0] > rc.obstacle_memory:
            self._memory.popleft()
        if t - self._last_sample_t < rc.sample_period:
            return
        self._last_sample_t = t
        keep = scan.valid & (scan.ranges >= scan.range_min) & (scan.ranges < rc.obstacle_range)
        r = scan.ranges[keep]
        a = scan.angles[keep] + pose.theta
        pts = np.stack([pose.x + r * np.cos(a), pose.y + r * np.sin(a)], axis=1)
        self._memory.append((t, pts))

    def remembered_obstacles(self, pose: Pose2D) -> np.ndarray:
        """(M, 2) centres of map cells hit by remembered scan points, free in the map, in bounds,
        and farther than ``robot.radius + replan.keep_clear`` from ``pose`` (so the start of a
        replan is not stamped over). Sorted by cell index: deterministic."""
        if not self._memory:
            return _EMPTY_POINTS
        pts = np.concatenate([p for _, p in self._memory], axis=0)
        clear = self.cfg.robot.radius + self.replan_cfg.keep_clear
        pts = pts[np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y) > clear]
        g = self.grid
        i, j = g.world_to_cell(pts[:, 0], pts[:, 1])
        ok = g.in_bounds(i, j)
        i, j = i[ok], j[ok]
        free = ~self._obstacle_mask[j, i]
        cells = np.unique(j[free] * g.width + i[free])
        x, y = g.cell_to_world(cells % g.width, cells // g.width)
        return np.stack([x, y], axis=1).astype(np.float64)

    def _watch(self, tr: _Tracking, dec: LocalDecision, dist: float, t: float, pose: Pose2D,
               goal_xy: tuple[float, float]) -> tuple[Optional[ReplanRequest], str]:
        """Stall and blocked-aisle detection (beyond the paper)."""
        rc = self.replan_cfg
        if tr.index != tr.best_index or dist < tr.best_dist - rc.stall_distance:
            tr.best_index, tr.best_dist, tr.progress_t = tr.index, dist, t
        if dec.choice.kind == NO_REGION and dec.at_min_window:
            if tr.blocked_since is None:
                tr.blocked_since = t
        else:
            tr.blocked_since = None
        if not rc.enabled:
            return None, ""
        if self._replan_pending and t - self._last_request_t >= rc.min_interval:
            self._replan_pending = False  # the shell never answered (e.g. no path): may ask again
        if self._replan_pending or t - self._last_request_t < rc.min_interval:
            return None, self._replan_reason if self._replan_pending else ""
        reason = ""
        if tr.blocked_since is not None and t - tr.blocked_since >= rc.blocked_time:
            reason = BLOCKED
        elif t - tr.progress_t >= rc.stall_time:
            reason = STALL
        if not reason:
            return None, ""
        self._replan_pending = True
        self._replan_reason = reason
        self._last_request_t = t
        self._replan_count += 1
        tr.progress_t = t  # give the new plan (or the old one) a fresh stall budget
        tr.blocked_since = None
        req = ReplanRequest((float(pose.x), float(pose.y)), goal_xy, self.remembered_obstacles(pose), reason, t)
        return req, reason
