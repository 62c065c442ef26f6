"""The control loop: one deterministic core tick per period, and what the shell does around it.

A :class:`TickScheduler` on the monotonic clock at ``control.period`` (no drift), optionally
phase-locked to the scan arrivals. Per tick: plans finished since the last tick are delivered
(``core.deliver_plan``, never mid-tick); the core ticks on the newest scan, the newest wheel
odometry and the commands of every :class:`CommandSource`; the wheel speeds go to the drives; a
new plan job goes to the planning worker thread (``run_in_executor``); every
:class:`TickSink` gets the tick's :class:`TickFacts` (recording, telemetry, sd_notify: part of
the measured compute time). Then the timing is taken, sinks run ``between_ticks`` and the
observer sees a :class:`TickReport`. Compute time, jitter, scan age and overruns are measured
per tick (:class:`TimingStats`).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Optional

from agv_runtime.config import Config
from agv_runtime.runtime.core import CoreCommand, PlanJob, PlanOutcome, RuntimeCore, TickInputs, TickOutput
from agv_runtime.runtime.devices import Devices
from agv_runtime.runtime.loop_timing import TickScheduler, TickTiming, TimingStats, sleep_until
from agv_runtime.runtime.parts import CommandSource, RuntimeCounters, TickFacts, TickSink
from agv_runtime.runtime.wall_clock import WallClockWatch

log = logging.getLogger("agv.runtime")


class EventLog:
    """The core's event lines into the log (INFO), with repeats held back: a line identical to
    one logged less than ``window`` s ago is counted, and the next time it is logged it says
    how many were held back. A command flood (a thousand e-stops a second, goals each
    superseding the last) then costs a few lines, not one per command. At most ``kept``
    distinct lines are remembered (the oldest forgotten first)."""

    def __init__(self, logger: logging.Logger, clock: Callable[[], float], window: float = 5.0, kept: int = 64):
        self._log = logger
        self._clock = clock
        self.window = window
        self.kept = kept
        self._seen: dict[str, list] = {}  # text -> [logged at, held back since]
        self.held_back = 0

    def info(self, text: str) -> None:
        now = self._clock()
        entry = self._seen.get(text)
        if entry is not None and now - entry[0] < self.window:
            entry[1] += 1
            self.held_back += 1
            return
        held = 0 if entry is None else entry[1]
        self._seen.pop(text, None)
        self._seen[text] = [now, 0]
        if len(self._seen) > self.kept:
            del self._seen[next(iter(self._seen))]
        if held and entry is not None:
            self._log.info("%s (and %d more like it in the last %.0f s)", text, held, now - entry[0])
        else:
            self._log.info("%s", text)


@dataclass(frozen=True)
class TickReport:
    """What one tick did, for observers (tests, the HIL harness, the loop benchmark)."""

    index: int
    inputs: TickInputs
    output: TickOutput
    timing: TickTiming
    scan_age: Optional[float]


class ControlLoop:
    """``observer(TickReport)`` is called after every tick on the loop thread (must be quick)."""

    def __init__(self, cfg: Config, core: RuntimeCore, devices: Devices, sources: Sequence[CommandSource],
                 sinks: Sequence[TickSink], clock: Callable[[], float], counters: RuntimeCounters, stats: TimingStats,
                 observer: Optional[Callable[[TickReport], None]] = None):
        self._cfg = cfg
        self._core = core
        self._devices = devices
        self._sources = tuple(sources)
        self._sinks = tuple(sinks)
        self._clock = clock
        self._counters = counters
        self.stats = stats
        self._observer = observer
        self._executor: Optional[concurrent.futures.ThreadPoolExecutor] = None
        self.task: Optional[asyncio.Task] = None
        self._ready_plans: list[PlanOutcome] = []
        self.tick_index = 0
        self.last_output: Optional[TickOutput] = None
        self.plan_path: Optional[tuple[Any, Any]] = None  # (path_xy, key_points_xy) installed
        self._prev_timing: Optional[TickTiming] = None
        self._last_scan_seq = -2
        self._was_allowed = False  # a stop event is a stop of a robot that was allowed to drive
        # Ticks, timeouts and replay run on the monotonic clock; a wall-clock step (NTP) is only
        # noticed and recorded (/log line, /health, telemetry), never acted on.
        self._wall = WallClockWatch(clock, threshold=cfg.control.wall_clock_step_threshold)
        self._plan_running = False
        self._plan_waiting: Optional[PlanJob] = None
        self._events = EventLog(log, clock)

    async def __aenter__(self) -> ControlLoop:
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="agv-plan")
        self.task = asyncio.get_running_loop().create_task(self._run(), name="agv-control-loop")
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(BaseException):
                await asyncio.gather(self.task, return_exceptions=True)
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)

    # ------------------------------------------------------------------ the loop
    async def _run(self) -> None:
        cfg = self._cfg
        clock = self._clock
        period = cfg.control.period
        lidar = self._devices.lidar
        sched = TickScheduler(period, start=clock() + period)
        while True:
            await sleep_until(sched.deadline, clock, cfg.control.precise_wakeup)
            woke = clock()
            facts = self._tick(woke, sched)
            for sink in self._sinks:
                sink.on_tick(facts)
            self.last_output = facts.output
            timing = sched.complete(woke, clock())
            for sink in self._sinks:
                sink.between_ticks()
            self.stats.add(timing, facts.scan_age)
            self._prev_timing = timing
            self._report(facts, timing)
            if cfg.control.phase_lock and lidar.frame is not None:
                sched.phase_lock(lidar.frame.received_at, 1.0 / cfg.lidar.frequency, cfg.control.phase_lag)

    def _tick(self, now: float, sched: TickScheduler) -> TickFacts:
        core, devices = self._core, self._devices
        # Plans finished since the last tick go in first, never mid-tick.
        delivered = tuple(self._ready_plans)
        self._ready_plans = []
        installed = None
        for outcome in delivered:
            installs = core.open_job is not None and core.open_job.job_id == outcome.job_id and outcome.plan is not None
            core.deliver_plan(outcome)
            self._counters.plans_delivered += 1
            if installs:
                assert outcome.plan is not None
                installed = (outcome.plan.path_xy, outcome.plan.key_points_xy)
                self.plan_path = installed
        lidar, drives = devices.lidar, devices.drives
        frame = lidar.frame
        scan = frame.scan if frame is not None else None
        fb = drives.feedback()
        odom, odom_seq = drives.odometry(fb)
        commands: list[CoreCommand] = []
        for source in self._sources:
            commands.extend(source.commands(now))
        inp = TickInputs(
            now=now,
            scan=scan,
            scan_seq=lidar.seq,
            odometry=odom,
            odometry_seq=odom_seq,
            drive_fault=not drives.healthy,
            lidar_connected=lidar.connected,
            overrun_streak=sched.overrun_streak,
            commands=tuple(commands),
        )
        out = core.tick(inp)
        drives.command_wheels(out.wheels[0], out.wheels[1])
        if out.plan_job is not None:
            self._start_plan(out.plan_job)
        scan_age = None if scan is None else now - scan.stamp
        new_scan = scan is not None and inp.scan_seq != self._last_scan_seq
        self._last_scan_seq = inp.scan_seq
        # Exported with this tick: its scan age, and the previous tick's compute time and
        # jitter (this one is not over).
        prev = self._prev_timing
        loop_fig = {"compute_ms": None if prev is None else prev.compute * 1e3,
                    "jitter_ms": None if prev is None else prev.jitter * 1e3,
                    "scan_age_ms": None if scan_age is None else scan_age * 1e3,
                    "overruns": self.stats.overruns, "overrun_streak": sched.overrun_streak, "tick": self.tick_index}
        for e in out.events:
            self._events.info(e)
        if self._was_allowed and not out.safety.allowed:
            self._counters.stop_events += 1
            reasons = self._counters.stop_reasons
            for r in out.safety.reasons:
                name = str(getattr(r, "value", r))
                reasons[name] = reasons.get(name, 0) + 1
        self._was_allowed = out.safety.allowed
        return TickFacts(
            index=self.tick_index, now=now, inputs=inp, output=out, scan_age=scan_age, frame=frame, new_scan=new_scan,
            delivered=delivered, installed_plan=installed, plan_path=self.plan_path, can_rx_seq=drives.rx_seq,
            wheel_feedback=fb, drive_state=None if drives.controller is None else drives.controller.state,
            loop=loop_fig, overrun_streak=sched.overrun_streak, devices_alive=devices.alive,
            drive_fault=drives.fault_summary(), wall_clock=self._wall.check(),
        )

    def _start_plan(self, job: PlanJob) -> None:
        """Run ``job`` on the planning thread; while one runs, ``job`` waits, replacing a job
        that was waiting: the core only installs its newest job (older ones are superseded), so
        a burst of goals (a command flood) costs one plan in flight and one waiting, never a
        growing backlog on the worker."""
        if job.reason != "goal":
            self._counters.replans += 1
        if self._plan_running:
            if self._plan_waiting is not None:
                self._counters.plans_superseded += 1
            self._plan_waiting = job
            return
        self._submit_plan(job)

    def _submit_plan(self, job: PlanJob) -> None:
        loop = asyncio.get_running_loop()
        self._counters.plans_started += 1
        self._plan_running = True
        fut = loop.run_in_executor(self._executor, self._core.compute_plan, job)

        def done(f: asyncio.Future) -> None:
            self._plan_running = False
            if f.cancelled():
                return
            exc = f.exception()
            if exc is not None:  # compute_plan never raises PlanningError; anything else is a bug
                log.error("plan job %d failed: %s: %s", job.job_id, type(exc).__name__, exc)
                self._ready_plans.append(PlanOutcome(job.job_id, None, str(exc), type(exc).__name__))
            else:
                self._ready_plans.append(f.result())
            waiting, self._plan_waiting = self._plan_waiting, None
            if waiting is not None:
                self._submit_plan(waiting)

        fut.add_done_callback(done)

    def _report(self, facts: TickFacts, timing: TickTiming) -> None:
        index = self.tick_index
        self.tick_index += 1
        if self._observer is not None:
            try:
                self._observer(TickReport(index, facts.inputs, facts.output, timing, facts.scan_age))
            except Exception as exc:
                log.error("tick observer failed: %s", exc)
