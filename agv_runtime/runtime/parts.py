"""The seams between the runtime's parts: what a tick hands them, what they hand the tick.

:class:`~agv_runtime.runtime.app.RuntimeApp` composes parts, each an async context manager with
one lifecycle entered on one :class:`contextlib.AsyncExitStack` (left in reverse order at
shutdown, within one :class:`StopBudget`). Per tick the control loop asks every
:class:`CommandSource` for commands before the core ticks and hands every :class:`TickSink` the
tick's :class:`TickFacts` after it (recording, telemetry, sd_notify...); ``between_ticks`` runs
after the tick's compute time is taken, where a part may wake its own threads.

A new part (the VDA 5050 adapter is one) is a class with these methods and
``__aenter__/__aexit__``; RuntimeApp enters it and lists it as a source and/or sink: a few lines
in ``RuntimeApp._compose``.
Parts run on the event-loop thread and must be quick in ``commands``/``on_tick``; anything slow
goes to a thread of their own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional, Protocol

from agv_runtime.runtime.core import CoreCommand, PlanOutcome, TickInputs, TickOutput


class StartupError(Exception):
    """The runtime cannot start at all (no map, Zenoh port taken...): one line for the user."""


@dataclass(frozen=True)
class TickFacts:
    """Everything one tick saw and did, immutable, for the parts after it.

    ``now``: the tick's wake-up time (s, the runtime's monotonic clock). ``frame``: the newest
    LiDAR ScanFrame the tick used (None before the first) and ``scan_seq`` its /lidar/telegram
    seq; ``new_scan``: it was not used by the previous tick. ``delivered``: plan outcomes handed
    to the core at the start of this tick; ``installed_plan``: (path_xy, key_points_xy) of the
    plan that one of them installed, if any. ``can_rx_seq``: the last /can/rx seq recorded before
    the tick (replay re-decodes odometry up to it). ``wheel_feedback``: the drive feedback the
    tick's odometry came from (None without a controller), ``drive_state`` the controller state.
    ``loop``: the loop figures exported with the tick (the previous tick's compute and jitter in
    ms, this tick's scan age, overruns). ``devices_alive``: the device supervision tasks run.
    """

    index: int
    now: float
    inputs: TickInputs
    output: TickOutput
    scan_age: Optional[float]
    frame: Any
    new_scan: bool
    delivered: tuple[PlanOutcome, ...]
    installed_plan: Optional[tuple[Any, Any]]
    plan_path: Optional[tuple[Any, Any]]
    can_rx_seq: int
    wheel_feedback: Any
    drive_state: Optional[str]
    loop: dict
    overrun_streak: int
    devices_alive: bool
    drive_fault: Optional[dict] = None
    wall_clock: Optional[dict] = None


class CommandSource(Protocol):
    def commands(self, now: float) -> Sequence[CoreCommand]:
        """Commands received since the last tick, in order (drained); ``now`` is the tick's time."""
        ...


class TickSink(Protocol):
    def on_tick(self, tick: TickFacts) -> None:
        """Right after the core ticked (counted in the tick's compute time)."""
        ...

    def between_ticks(self) -> None:
        """After the tick's timing is taken: wake threads that work between ticks."""
        ...


@dataclass
class RuntimeCounters:
    """Lifetime counters of the shell (exported in diagnostics)."""

    telegrams: int = 0
    can_rx: int = 0
    can_tx: int = 0
    plans_started: int = 0
    plans_delivered: int = 0
    plans_superseded: int = 0  # waiting plan jobs replaced by a newer one before they ran
    drive_start_attempts: int = 0
    commands: int = 0
    watchdog_pings: int = 0
    stop_events: int = 0
    # Per safety stop reason (its value, e.g. "stale_scan"): the stop events it was part of.
    stop_reasons: dict = field(default_factory=dict)
    replans: int = 0
    errors: dict = field(default_factory=dict)


class StopBudget:
    """The shutdown's time budget (``control.stop_timeout``), shared by the parts' exits. The
    clock starts at :meth:`start` (the first exit), or at the first question."""

    def __init__(self, total: float, clock: Callable[[], float]):
        self.total = total
        self._clock = clock
        self.started_at: Optional[float] = None

    def start(self) -> None:
        if self.started_at is None:
            self.started_at = self._clock()

    @property
    def elapsed(self) -> float:
        self.start()
        assert self.started_at is not None
        return self._clock() - self.started_at

    def left(self, share: float = 1.0, floor: float = 0.0, reserve: float = 0.0) -> float:
        """Seconds left until ``share`` x the budget, minus ``reserve``, at least ``floor``."""
        left = self.total * share - self.elapsed - reserve
        return max(floor, left) if math.isfinite(left) else floor
