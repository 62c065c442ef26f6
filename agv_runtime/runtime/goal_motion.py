"""What a goal asks for beyond "get within the planner's tolerance": pure, part of the tick.

:class:`GoalMotion` sits between the hybrid planner's command and the safety supervisor in
:meth:`RuntimeCore.tick <agv_runtime.runtime.core.RuntimeCore.tick>`. It reads no clock (the
control period is fixed) and keeps only the state it is given, so replay reproduces it bit for
bit. With a plain goal (no heading, no tolerance, no speed caps) and no pause it passes the
planner's command through unchanged.

* **Speed caps** (``GoalRequest.max_speed`` m/s, ``max_omega`` rad/s, e.g. a VDA 5050 edge's
  ``maxSpeed`` / ``maxRotationSpeed``): ``|v|`` and ``|omega|`` are clipped; a cap lower than the
  current speed is reached at ``robot.acc_max`` / ``robot.alpha_max``, not in one period.
* **Finish** once the planner reports the goal reached: a ``tolerance`` tighter than
  ``planner.local.goal_tolerance`` is closed by a slow approach (turn to face the point, then
  creep at <= :data:`APPROACH_SPEED`); a ``theta`` is then reached by turning in place until the
  heading is within ``theta_tolerance``. Only then does the goal count as arrived.
* **Pause**: the command is zero while paused (like a safety stop, in the tick that sees it);
  after a resume the command ramps up to the planner's at the acceleration limits instead of
  jumping to it.

Frames and units: map frame pose (m, rad, REP-103), body-frame command (m/s, rad/s).
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import TYPE_CHECKING, Optional

from agv_runtime.types import STOP, Pose2D, VelocityCommand

if TYPE_CHECKING:  # the core imports this module
    from agv_runtime.runtime.core import GoalRequest

APPROACH_SPEED = 0.1  # m/s: top speed of the final approach inside the planner's tolerance
APPROACH_GAIN = 0.8  # 1/s: approach speed per metre left
FACE_ANGLE = 0.35  # rad: beyond this heading error to the point, turn in place before creeping
TURN_GAIN = 1.5  # 1/s: turn rate per radian of heading error
TURN_MIN = 0.08  # rad/s: smallest turn rate commanded while aligning (drive dead band)
ALIGN_MAX = 0.6  # rad/s: top turn rate while aligning or facing the point


class Phase(StrEnum):
    """Where :class:`GoalMotion` is on the way to a goal."""

    TRACK = "track"
    APPROACH = "approach"
    ALIGN = "align"
    DONE = "done"


TRACK, APPROACH, ALIGN, DONE = Phase.TRACK, Phase.APPROACH, Phase.ALIGN, Phase.DONE


def wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    if -math.pi < a <= math.pi:
        return a
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def _toward(target: VelocityCommand, previous: VelocityCommand, dv: float, dw: float) -> VelocityCommand:
    v = min(max(target.v, previous.v - dv), previous.v + dv)
    w = min(max(target.omega, previous.omega - dw), previous.omega + dw)
    return VelocityCommand(float(v), float(w))


class GoalMotion:
    """Per-goal motion shaping (see the module docstring).

    ``planner_tolerance``: ``planner.local.goal_tolerance`` (m); ``omega_max``: ``robot.omega_max``;
    ``acc_max`` / ``alpha_max``: ``robot.*`` (m/s², rad/s²); ``period``: ``control.period`` (s).
    """

    def __init__(self, planner_tolerance: float, omega_max: float, acc_max: float, alpha_max: float, period: float):
        self.planner_tolerance = float(planner_tolerance)
        self.omega_max = float(omega_max)
        self.dv = float(acc_max) * float(period)
        self.dw = float(alpha_max) * float(period)
        self.goal: Optional[GoalRequest] = None  # the active goal
        self.phase = TRACK
        self.paused = False
        self._ramping = False
        self._last = STOP  # the last command that went to the wheels

    # ------------------------------------------------------------------ commands
    def set_goal(self, goal: Optional[GoalRequest]) -> None:
        """A new goal (a :class:`~agv_runtime.runtime.core.GoalRequest`) or None (cancelled)."""
        self.goal = goal
        self.phase = TRACK

    def pause(self) -> None:
        self.paused = True

    def resume(self) -> None:
        if self.paused:
            self.paused = False
            self._ramping = True

    # ------------------------------------------------------------------ per tick
    def step(self, planner_cmd: VelocityCommand, planner_reached: bool, pose: Optional[Pose2D]) -> tuple[VelocityCommand, bool]:
        """(command before safety, finished): ``finished`` is True once the goal is reached in
        every respect it asks for (always True with ``planner_reached`` for a plain goal)."""
        g = self.goal
        cmd = planner_cmd
        finished = planner_reached
        if g is not None and planner_reached and pose is not None:
            cmd, finished = self._finish(g, pose)
        if g is not None:
            cmd = self._cap(cmd, g)
        if self.paused:
            return STOP, finished
        if self._ramping:
            ramped = _toward(cmd, self._last, self.dv, self.dw)
            if ramped == cmd:
                self._ramping = False
            cmd = ramped
        return cmd, finished

    def sent(self, command: VelocityCommand) -> None:
        """The command that went to the wheels this tick (after the safety supervisor)."""
        self._last = command

    # ------------------------------------------------------------------ internals
    def _cap(self, cmd: VelocityCommand, g: GoalRequest) -> VelocityCommand:
        v, w = cmd.v, cmd.omega
        if g.max_speed is not None:
            cap = max(float(g.max_speed), abs(self._last.v) - self.dv)
            v = min(max(v, -cap), cap)
        if g.max_omega is not None:
            cap = max(float(g.max_omega), abs(self._last.omega) - self.dw)
            w = min(max(w, -cap), cap)
        if v == cmd.v and w == cmd.omega:
            return cmd
        return VelocityCommand(float(v), float(w))

    def _finish(self, g: GoalRequest, pose: Pose2D) -> tuple[VelocityCommand, bool]:
        if self.phase == DONE:
            return STOP, True
        if self.phase == TRACK:
            self.phase = APPROACH
        if self.phase == APPROACH:
            tol = g.tolerance
            dx, dy = g.x - pose.x, g.y - pose.y
            dist = math.hypot(dx, dy)
            if tol is None or tol >= self.planner_tolerance or dist <= tol:
                self.phase = ALIGN
            else:
                err = wrap(math.atan2(dy, dx) - pose.theta)
                w = self._turn(err)
                if abs(err) > FACE_ANGLE:
                    target = VelocityCommand(0.0, w)
                else:
                    target = VelocityCommand(min(APPROACH_SPEED, APPROACH_GAIN * dist) * math.cos(err), w)
                return _toward(target, self._last, self.dv, self.dw), False
        if self.phase == ALIGN:
            if g.theta is None:
                self.phase = DONE
            else:
                err = wrap(float(g.theta) - pose.theta)
                tol = g.theta_tolerance if g.theta_tolerance is not None else 0.05
                if abs(err) <= tol:
                    self.phase = DONE
                else:
                    return _toward(VelocityCommand(0.0, self._turn(err)), self._last, self.dv, self.dw), False
        return STOP, True

    def _turn(self, err: float) -> float:
        top = min(ALIGN_MAX, self.omega_max)
        w = min(max(TURN_GAIN * err, -top), top)
        if abs(w) < TURN_MIN:
            w = math.copysign(TURN_MIN, err)
        return float(w)
