"""Recoveries with a budget (robust profile): what to do when progress along the path stalls.

Progress is the path still to drive shrinking by ``stall_distance``; a new plan does not count as
progress (a robot that keeps replanning in front of the same gap still stalls). Waiting for moving
people is not a stall for up to ``yield_time`` in a row. On a stall the recoveries run in order,
each ending in a replan on the obstacle memory:

1. ``replan_blocked``: replan with the passage ahead marked blocked for a while, so the search
   takes another gap, or a detour through another aisle;
2. ``rotate``: rotate in place (``rotate_angle``) so the LiDAR sees around the robot;
3. ``backup``: back up along the driven track (``backup_distance``);
4. ``wait``: stand still for ``wait_time``.

After ``max_attempts`` recoveries without real progress between them, or ``max_time`` without
progress, the goal fails with a reason: never an endless loop. Pure and deterministic: time is a
parameter; the planner turns the active behaviour into commands.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Optional

from agv_runtime.config.sections.planner_robust import RecoveryConfig


class Recovery(str, enum.Enum):
    """The behaviour in progress; the value is what diagnostics and telemetry show."""

    NONE = ""
    REPLAN_BLOCKED = "replan_blocked"
    ROTATE = "rotate"
    BACKUP = "backup"
    WAIT = "wait"


ORDER = (Recovery.REPLAN_BLOCKED, Recovery.ROTATE, Recovery.BACKUP, Recovery.WAIT)
# Progress (m) since the last recovery after which the next stall starts the order afresh.
RESET_PROGRESS = 1.0


@dataclass(frozen=True)
class RecoveryStep:
    """One period's verdict. ``active``: the behaviour to run now (NONE = normal driving);
    ``started``: it began this period; ``replan``: ask for a replan now (its reason), e.g. at the
    end of a behaviour; ``block``: with replan_blocked, mark the passage ahead; ``failed``: the goal
    fails with this reason; ``reason``: why the recovery runs (for telemetry)."""

    active: Recovery = Recovery.NONE
    started: bool = False
    replan: str = ""
    block: bool = False
    failed: str = ""
    reason: str = ""
    attempt: int = 0


class RecoveryManager:
    """Stall detection and the recovery sequence for one goal (see module docstring)."""

    def __init__(self, cfg: RecoveryConfig):
        self.cfg = cfg
        self.reset(0.0, math.inf)

    def reset(self, t: float, remaining: float) -> None:
        """A new goal at time ``t`` (s) with ``remaining`` (m) of path to drive."""
        self.best = remaining
        self.progress_t = t  # last progress (stall clock, frozen while yielding)
        self.real_progress_t = t  # last progress, never frozen (max_time)
        self.yield_since: Optional[float] = None
        self.active = Recovery.NONE
        self.started_t = t
        self.attempts = 0  # since the last real progress
        self.total = 0
        self.index = 0  # next recovery in ORDER
        self.progress_since_recovery = 0.0
        self.reason = ""
        self.turned = 0.0
        self.backed = 0.0
        self.last_t = t  # the previous step's time (held periods move the clocks on)

    def new_plan(self, remaining: float) -> None:
        """A plan was installed: measure progress along it from here (the clocks keep running)."""
        self.best = remaining

    def finish(self, t: float) -> None:
        """End the running behaviour at ``t`` (the planner saw it through); a fresh stall budget."""
        self.active = Recovery.NONE
        self.progress_t = t

    def step(self, t: float, remaining: float, yielding: bool, held: bool = False) -> RecoveryStep:
        """Stall bookkeeping and the behaviour for period ``t``; ``remaining`` (m): path still to
        drive along the current plan; ``yielding``: the motion layer waits for moving people;
        ``held``: the wheels were held for a cause outside the planner (drives not up, a stale
        sensor, the e-stop), so the stall clocks, and a running behaviour's own clock, stand still
        for that period."""
        cfg = self.cfg
        if held and t > self.last_t:
            shift = t - self.last_t
            self.progress_t += shift
            self.real_progress_t += shift
            # A rotate or back-up that could not move is not over; a wait that could not see
            # (stale sensor) has not waited.
            self.started_t += shift
            if self.yield_since is not None:
                self.yield_since += shift
        self.last_t = t
        gained = self.best - remaining
        if gained >= cfg.stall_distance:
            self.best = remaining
            self.progress_t = t
            self.real_progress_t = t
            self.yield_since = None
            self.progress_since_recovery += gained
            if self.progress_since_recovery >= RESET_PROGRESS:
                self.attempts = 0
                self.index = 0
        if self.active is not Recovery.NONE:
            return RecoveryStep(self.active, reason=self.reason, attempt=self.total)
        if t - self.real_progress_t >= cfg.max_time:
            return RecoveryStep(failed=f"no progress toward the goal for {cfg.max_time:g} s "
                                       f"({self.total} recoveries)")
        if yielding:
            if self.yield_since is None:
                self.yield_since = t
            if t - self.yield_since <= cfg.yield_time:
                self.progress_t = max(self.progress_t, t - cfg.stall_time * 0.5)
        else:
            self.yield_since = None
        if t - self.progress_t < cfg.stall_time:
            return RecoveryStep()
        if self.attempts >= cfg.max_attempts:
            return RecoveryStep(failed=f"stalled {cfg.max_attempts} times without progress "
                                       f"(recoveries: {', '.join(r.value for r in ORDER)})")
        kind = ORDER[self.index % len(ORDER)]
        self.index += 1
        self.attempts += 1
        self.total += 1
        self.progress_since_recovery = 0.0
        self.reason = f"no progress for {t - self.progress_t:.0f} s"
        self.progress_t = t
        self.started_t = t
        self.turned = 0.0
        self.backed = 0.0
        if kind is Recovery.REPLAN_BLOCKED:
            return RecoveryStep(Recovery.REPLAN_BLOCKED, started=True, replan="recovery", block=True,
                                reason=self.reason, attempt=self.total)
        self.active = kind
        return RecoveryStep(kind, started=True, reason=self.reason, attempt=self.total)

    def behaviour_done(self, t: float) -> bool:
        """Whether the running timed behaviour (wait) is over, or any behaviour timed out."""
        cfg = self.cfg
        elapsed = t - self.started_t
        if self.active is Recovery.WAIT:
            return elapsed >= cfg.wait_time
        if self.active is Recovery.ROTATE:
            return self.turned >= cfg.rotate_angle or elapsed >= 30.0
        if self.active is Recovery.BACKUP:
            return self.backed >= cfg.backup_distance or elapsed >= 4.0 * cfg.backup_distance / cfg.backup_speed
        return True
