"""The live runtime (`agv run`): composes the devices, the core, the recorder and telemetry.

Everything is built here from one :class:`~agv_runtime.config.Config`, in one place:

* :class:`~agv_runtime.drivers.lms111.client.Lms111Client` streams scans; each raw telegram is numbered and
  recorded (``/lidar/telegram``), the newest decoded :class:`ScanFrame` is kept for the tick.
* :class:`~agv_runtime.drivers.cia402.DriveController` brings the drives up (retried every
  ``control.device_retry`` s with a one-line message), supervises them (faults, recovery) and
  reports every CAN frame (numbered ``/can/rx`` and ``/can/tx``); its feedback becomes
  :class:`WheelOdometry` through ``drives.wheel_radius``.
* :class:`RuntimeCore` runs the tick; global planning (``core.compute_plan``) runs in a worker
  thread and the result is delivered with ``core.deliver_plan`` at the *start* of a tick.
* :class:`McapRecorder` records raw inputs, decoded data, outputs and one ``/runtime/tick``
  record per tick (:mod:`agv_runtime.runtime.tick_record`), enough to replay every command.
* :class:`Telemetry` publishes state every tick, decimated scans, the path on change and
  diagnostics at 1 Hz, and turns remote commands into core commands.

Timing: a :class:`TickScheduler` on the monotonic clock at ``control.period`` (no drift),
optionally phase-locked to the scan arrivals. Compute time, jitter, scan age and overruns are
measured per tick and exported (state, ``/health``, diagnostics).

systemd: READY=1 once the drives are enabled and scans stream; WATCHDOG=1 is sent by the tick
itself while it runs on time (overrun streak below ``safety.overrun_streak_limit``) and the
device supervision tasks are alive, so a stalled loop gets the service restarted; a lost device
stops the wheels through the safety supervisor and is reconnected in-process. STATUS= lines
follow the mode and health.

Shutdown (SIGTERM/SIGINT, or :meth:`RuntimeApp.request_stop`): wheels to zero and disabled,
LiDAR stream stopped, MCAP finished, Zenoh closed, within ``control.stop_timeout``.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import gc
import logging
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

from agv_runtime import __version__
from agv_runtime.config import Config, ConfigError, resolve_path
from agv_runtime.localization.initial_pose import InitialPoseError, parse_initial_pose
from agv_runtime.localization.interface import WheelOdometry
from agv_runtime.planning.global_planner import warm_up
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.recorder import McapRecorder, RecorderLogHandler
from agv_runtime.runtime import tick_record
from agv_runtime.runtime.run_metadata import run_metadata as config_metadata
from agv_runtime.runtime.core import (
    CoreCommand,
    EStop,
    GoalRequest,
    PlanJob,
    PlanOutcome,
    Release,
    RuntimeCore,
    SetPose,
    TickInputs,
    TickOutput,
)
from agv_runtime.runtime.loop_timing import TickScheduler, TickTiming, TimingStats, sleep_until
from agv_runtime.runtime.sdnotify import SdNotifier, watchdog_interval
from agv_runtime.types import Pose2D

log = logging.getLogger("agv.runtime")


class StartupError(Exception):
    """The runtime cannot start at all (no map, Zenoh port taken...): one line for the user."""


@dataclass(frozen=True)
class TickReport:
    """What one tick did, for observers (tests, the HIL harness, the loop benchmark)."""

    index: int
    inputs: TickInputs
    output: TickOutput
    timing: TickTiming
    scan_age: Optional[float]


@dataclass
class _Latest:
    frame: Any = None  # ScanFrame
    seq: int = -1  # its /lidar/telegram seq
    arrivals: int = 0


@dataclass
class RuntimeCounters:
    """Lifetime counters of the shell (exported in diagnostics)."""

    telegrams: int = 0
    can_rx: int = 0
    can_tx: int = 0
    plans_started: int = 0
    plans_delivered: int = 0
    drive_start_attempts: int = 0
    commands: int = 0
    watchdog_pings: int = 0
    stop_events: int = 0
    replans: int = 0
    errors: dict = field(default_factory=dict)


def load_runtime_map(cfg: Config) -> GridMap:
    """The map named by ``map.file``; ConfigError when it is missing or unreadable."""
    from agv_runtime.planning.map_io import MapError, load_map

    if cfg.map.file is None:
        raise ConfigError("map.file", "agv run needs a map (map_server YAML), e.g. --set map.file=maps/office.yaml")
    path = resolve_path(cfg, cfg.map.file)
    try:
        return load_map(path)
    except MapError as exc:
        raise ConfigError("map.file", str(exc)) from None
    except OSError as exc:
        raise ConfigError("map.file", f"cannot read {path}: {exc.strerror or exc}") from None


class RuntimeApp:
    """The composed runtime. ``await app.run()`` until :meth:`request_stop` or a signal.

    Injection points (the code path stays the same; only addresses and buses change):
    ``can_bus``: an open python-can bus (the HIL harness and tests use a virtual bus shared
    with the mock drive; None opens ``can.*``); ``clock``: monotonic seconds (must be the
    asyncio loop's clock, time.monotonic); ``env``: environment for ``$NOTIFY_SOCKET`` /
    ``$WATCHDOG_USEC``; ``observer(TickReport)``: called after every tick on the loop thread
    (must be quick); ``install_signals``: handle SIGTERM/SIGINT (main thread only).
    """

    def __init__(
        self,
        cfg: Config,
        *,
        grid: Optional[GridMap] = None,
        can_bus: Any = None,
        clock: Callable[[], float] = time.monotonic,
        env: Mapping[str, str] = os.environ,
        observer: Optional[Callable[[TickReport], None]] = None,
        install_signals: bool = True,
        run_metadata: Optional[dict[str, str]] = None,
    ):
        self.cfg = cfg
        self.clock = clock
        self.grid = grid if grid is not None else load_runtime_map(cfg)
        self._can_bus = can_bus
        self._observer = observer
        self._install_signals = install_signals
        self._env = env
        self.notifier = SdNotifier(env)
        self._watchdog_every = watchdog_interval(env)
        self.counters = RuntimeCounters()
        self.stats = TimingStats()
        self.core: Optional[RuntimeCore] = None
        self.recorder: Optional[McapRecorder] = None
        self.telemetry: Any = None
        self.lidar: Any = None
        self.drives: Any = None
        self._latest = _Latest()
        self._tx_seq = 0
        self._rx_seq = 0
        self._odom_seq = -1
        self._odom_stamp: Optional[float] = None
        self._fb_stamp_recorded: Optional[float] = None
        self._stop: Optional[asyncio.Event] = None  # created on the loop in run()
        self._ready_plans: list[PlanOutcome] = []
        self._executor: Optional[concurrent.futures.ThreadPoolExecutor] = None
        self._tasks: list[asyncio.Task] = []
        self._ready_sent = False
        self._last_ping: Optional[float] = None
        self._last_status: Optional[str] = None
        self._last_status_at = -math.inf
        self._last_diag_at = -math.inf
        self._last_path_job: Optional[int] = None
        self._plan_path: Any = None
        self._was_allowed = False  # a stop event is a stop of a robot that was allowed to drive
        self._log_handler: Optional[RecorderLogHandler] = None
        self._run_metadata = dict(run_metadata or {})
        self.tick_index = 0
        self._drives_started = False
        self._prev_timing: Optional[TickTiming] = None
        self.last_output: Optional[TickOutput] = None
        self.exit_reason = ""
        self.vda5050: Any = None  # the VDA 5050 interface (vda5050.enabled), an async context manager

    # ------------------------------------------------------------------ lifecycle
    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the runtime to shut down (thread-unsafe: call on the loop thread)."""
        if self._stop is not None and not self._stop.is_set():
            self.exit_reason = reason
            self._stop.set()

    async def run(self) -> int:
        """Start everything, run the control loop until stopped, shut down cleanly; returns 0."""
        loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if self._install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(ValueError, RuntimeError, NotImplementedError):
                    loop.add_signal_handler(sig, self.request_stop, f"signal {sig.name}")
        self._status("starting: loading planner, opening recorder and telemetry")
        switch_interval = sys.getswitchinterval()
        if self.cfg.control.gil_switch_interval > 0.0:
            sys.setswitchinterval(self.cfg.control.gil_switch_interval)
        frozen = False
        try:
            self._compose(loop)
            await self._open_vda5050()
            if self.cfg.control.gc_freeze:
                # The start-up heap never becomes garbage; a full collection rescanning it took
                # 30-40 ms with the GIL held (a stalled tick) each time the collector ran one.
                gc.collect()
                gc.freeze()
                frozen = True
            loop_task = loop.create_task(self._control_loop(), name="agv-control-loop")
            self._tasks.append(loop_task)
            stopper = loop.create_task(self._stop.wait())
            done, _ = await asyncio.wait({loop_task, stopper}, return_when=asyncio.FIRST_COMPLETED)
            stopper.cancel()
            if loop_task in done and loop_task.exception() is not None:
                log.error("control loop failed: %s: %s", type(loop_task.exception()).__name__, loop_task.exception())
                self.exit_reason = "control loop failed"
                raise loop_task.exception()
        finally:
            await self._shutdown()
            if frozen:
                gc.unfreeze()
            sys.setswitchinterval(switch_interval)
            if self._install_signals:
                for sig in (signal.SIGTERM, signal.SIGINT):
                    with contextlib.suppress(Exception):
                        loop.remove_signal_handler(sig)
        return 0

    def _compose(self, loop: asyncio.AbstractEventLoop) -> None:
        cfg = self.cfg
        warm_up()  # compile the planner cores before the first tick needs them
        self.core = RuntimeCore(cfg, self.grid)
        # The effective config travels in the log, so `agv replay LOG` needs no --config.
        meta = {"config_period": str(cfg.control.period), "map": self.grid.name,
                **config_metadata(cfg, self.grid), **self._run_metadata}
        self.recorder = McapRecorder(cfg.recorder, resolve_path(cfg, cfg.recorder.dir), robot_id=cfg.telemetry.robot_id,
                                     clock=self.clock, on_alarm=self._recorder_alarm(loop), metadata=meta,
                                     wake_per_message=False)
        self.recorder.start()
        if cfg.recorder.enabled:
            self.recorder.set_map(self.grid, self.clock())
            self._log_handler = RecorderLogHandler(self.recorder, self.clock)
            for name in ("agv", "agv_runtime.drivers"):
                lg = logging.getLogger(name)
                lg.addHandler(self._log_handler)
                if lg.level == logging.NOTSET:  # /log gets INFO lines even without a CLI log setup
                    lg.setLevel(logging.INFO)
        if cfg.telemetry.enabled:
            self._open_telemetry(loop)
        self._executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="agv-plan")
        from agv_runtime.drivers.lms111.client import Lms111Client

        self.lidar = Lms111Client(cfg.lidar, self._on_scan, self._on_lidar_event, clock=self.clock)
        self._tasks.append(loop.create_task(self.lidar.run(), name="agv-lidar"))
        self._tasks.append(loop.create_task(self._drive_supervisor(), name="agv-drives"))

    def _open_telemetry(self, loop) -> None:
        from agv_runtime.telemetry import Telemetry, TelemetryError, map_goal_validator
        from agv_runtime.telemetry.payloads import config_summary

        cfg = self.cfg
        cspace = self.core.global_planner.risk_map.cspace
        grid = self.grid

        def pose_parser(data: bytes):
            try:
                return parse_initial_pose(data, grid)
            except InitialPoseError as exc:
                raise ValueError(str(exc)) from None

        def info() -> dict:
            return {"map_id": grid.name, "config": config_summary(cfg), "mode": self.last_output.mode if self.last_output else "starting",
                    "uptime_ticks": self.tick_index}

        tel = Telemetry(cfg.telemetry, base_dir=cfg.base_dir, goal_validator=map_goal_validator(grid, cspace),
                        info=info, clock=self.clock, initial_pose_parser=pose_parser, background=True,
                        wake_per_message=False)
        try:
            tel.open(loop)
        except TelemetryError as exc:
            raise StartupError(f"telemetry: {exc}") from None
        self.telemetry = tel

    # ------------------------------------------------------------------ VDA 5050 (its own part)
    async def _open_vda5050(self) -> None:
        if not self.cfg.vda5050.enabled:
            return
        from agv_runtime.fleet.vda5050.adapter import Vda5050Adapter
        from agv_runtime.fleet.vda5050.mqtt import Vda5050Error

        try:
            self.vda5050 = await Vda5050Adapter(self.cfg, self.grid, self.core).__aenter__()
        except Vda5050Error as exc:
            raise StartupError(str(exc)) from None

    async def _close_vda5050(self) -> None:
        if self.vda5050 is not None:
            with contextlib.suppress(Exception):
                await self.vda5050.__aexit__(None, None, None)

    def _recorder_alarm(self, loop):
        def alarm(reason: str) -> None:  # writer thread
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(log.error, "recorder alarm: %s (driving goes on)", reason)
        return alarm

    async def _shutdown(self) -> None:
        t0 = self.clock()
        budget = self.cfg.control.stop_timeout
        self.notifier.stopping(f"stopping: {self.exit_reason or 'shutdown'}")
        for task in self._tasks:
            if task.get_name() == "agv-control-loop":
                task.cancel()
        with contextlib.suppress(BaseException):
            await asyncio.gather(*[t for t in self._tasks if t.get_name() == "agv-control-loop"], return_exceptions=True)
        # Wheels first: zero at once, then stop() waits for standstill and disables voltage.
        stops = []
        if self.drives is not None and self._drives_started:
            with contextlib.suppress(Exception):
                self.drives.command_wheels(0.0, 0.0)
            stops.append(asyncio.ensure_future(self._stop_drives()))
        lidar_task = next((t for t in self._tasks if t.get_name() == "agv-lidar"), None)
        if lidar_task is not None:
            lidar_task.cancel()  # the client sends sEN LMDscandata 0 and LMCstopmeas
            stops.append(lidar_task)
        remaining = max(0.1, budget * 0.7 - (self.clock() - t0))
        if stops:
            _, pending = await asyncio.wait(stops, timeout=remaining)
            for p in pending:
                p.cancel()
            if pending:
                log.warning("shutdown: %d device task(s) did not finish within %.2f s", len(pending), remaining)
        for task in self._tasks:
            if not task.done():
                task.cancel()
        with contextlib.suppress(BaseException):
            await asyncio.wait_for(asyncio.gather(*self._tasks, return_exceptions=True), 0.3)
        if self.drives is not None:
            with contextlib.suppress(Exception):
                self.drives.close()
        await self._close_vda5050()
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
        if self._log_handler is not None:
            logging.getLogger("agv").removeHandler(self._log_handler)
            logging.getLogger("agv_runtime.drivers").removeHandler(self._log_handler)
        if self.recorder is not None:
            left = max(0.2, budget - (self.clock() - t0) - 0.1)
            status = await asyncio.to_thread(self.recorder.close, left)
            if status.dropped:
                log.warning("recorder dropped %d message(s): %s", status.dropped, dict(status.dropped_by_topic))
        if self.telemetry is not None:
            self.telemetry.close()
        self.notifier.close()
        log.info("stopped in %.2f s (%s)", self.clock() - t0, self.exit_reason or "shutdown")

    async def _stop_drives(self) -> None:
        try:
            await self.drives.stop()
        except Exception as exc:  # DriveError: a drive did not confirm; it stops itself on comm loss
            log.warning("drives: %s", exc)

    # ------------------------------------------------------------------ devices
    async def _drive_supervisor(self) -> None:
        """Bring the drives up (retrying with a clear message), then supervise them forever."""
        from agv_runtime.drivers.cia402 import DriveController, DriveError

        cfg = self.cfg
        while True:
            self.counters.drive_start_attempts += 1
            ctl = DriveController(cfg.can, cfg.drives, bus=self._can_bus, clock=self.clock,
                                  on_frame=self._on_can_frame, on_event=self._on_drive_event)
            self.drives = ctl
            try:
                await ctl.start()
                self._drives_started = True
                break
            except DriveError as exc:
                log.warning("drives: %s; retrying in %g s", exc, cfg.control.device_retry)
                self._status(f"starting: drives not up ({exc}); retrying")
                ctl.close()
                await asyncio.sleep(cfg.control.device_retry)
        log.info("drives enabled (%s on %s:%s)", cfg.drives.profile, cfg.can.interface, cfg.can.channel)
        await ctl.run()

    def _on_scan(self, frame) -> None:
        seq = self.counters.telegrams
        self.counters.telegrams += 1
        self.recorder.record_lidar_telegram(frame.raw, frame.received_at, self.cfg.lidar.dialect, seq=seq)
        self._latest.frame = frame
        self._latest.seq = seq
        self._latest.arrivals += 1

    def _on_lidar_event(self, event) -> None:
        if event.kind in ("disconnected", "stale"):
            log.warning("LiDAR %s:%d: %s", self.cfg.lidar.host, self.cfg.lidar.port, event.message)
        elif event.kind in ("started", "resumed"):
            log.info("LiDAR: %s", event.message)
        elif event.kind == "callback_error":
            log.error("LiDAR: %s", event.message)

    def _on_can_frame(self, direction: str, msg) -> None:
        now = self.clock()
        if direction == "rx":
            # Stamp with the controller's own receipt time, the one its feedback carries, so
            # replay re-decodes every frame with exactly the stamp the live decoder used.
            rx_stamp = getattr(self.drives, "last_rx_stamp", None)
            if rx_stamp is not None:
                now = rx_stamp
            seq = self._rx_seq
            self._rx_seq += 1
            self.counters.can_rx += 1
        else:
            seq = self._tx_seq
            self._tx_seq += 1
            self.counters.can_tx += 1
        self.recorder.record_can_frame(direction, msg, now, seq=seq)

    def _on_drive_event(self, event) -> None:
        kind = getattr(event.kind, "value", str(event.kind))
        if kind in ("recovered", "enabled"):
            log.info("drives: %s", event.message)
        elif kind not in ("fault", "recovery_failed"):  # those the controller logs itself
            log.debug("drives: %s", event.message)

    # ------------------------------------------------------------------ the loop
    async def _control_loop(self) -> None:
        cfg = self.cfg
        period = cfg.control.period
        sched = TickScheduler(period, start=self.clock() + period)
        while True:
            await sleep_until(sched.deadline, self.clock, cfg.control.precise_wakeup)
            woke = self.clock()
            inp, scan_age, out = self._tick(woke, sched)
            # Recording and publishing are part of the tick's measured compute time.
            self._after_tick(inp, out, scan_age, woke, sched.overrun_streak)
            done = self.clock()
            timing = sched.complete(woke, done)
            # The recorder's and the publisher's threads encode and send what this tick handed
            # them now, between ticks: woken during the tick they would take the GIL from it.
            self.recorder.kick()
            if self.telemetry is not None:
                self.telemetry.kick()
            if self.vda5050 is not None:
                self.vda5050.kick()
            self.stats.add(timing, scan_age)
            self._prev_timing = timing
            self._report(inp, out, timing, scan_age)
            if cfg.control.phase_lock and self._latest.frame is not None:
                sched.phase_lock(self._latest.frame.received_at, 1.0 / cfg.lidar.frequency, cfg.control.phase_lag)

    def _drain_commands(self) -> list[CoreCommand]:
        out: list[CoreCommand] = []
        tel = self.telemetry
        if tel is None or tel.commands is None:
            return out
        from agv_runtime.telemetry import GoalCommand, InitialPoseCommand, ReleaseCommand, StopCommand

        while True:
            try:
                c = tel.commands.get_nowait()
            except asyncio.QueueEmpty:
                break
            if isinstance(c, GoalCommand):
                out.append(GoalRequest(c.x, c.y, "zenoh"))
            elif isinstance(c, StopCommand):
                out.append(EStop(c.reason or "zenoh cmd/stop"))
            elif isinstance(c, ReleaseCommand):
                out.append(Release())
            elif isinstance(c, InitialPoseCommand):
                rough = self.cfg.localization.initial_pose_rough if c.rough is None else bool(c.rough)
                out.append(SetPose(Pose2D(c.x, c.y, c.theta), rough))
        self.counters.commands += len(out)
        return out

    def _odometry(self) -> tuple[Optional[WheelOdometry], int]:
        ctl = self.drives
        if ctl is None:
            return None, -1
        fb = ctl.feedback()
        if not fb.stamp > 0.0:  # no TPDO yet
            return None, -1
        r = self.cfg.drives.wheel_radius
        if fb.stamp != self._odom_stamp:
            self._odom_stamp = fb.stamp
            self._odom_seq += 1
        return WheelOdometry(fb.stamp, fb.left_pos_rad * r, fb.right_pos_rad * r), self._odom_seq

    def _tick(self, now: float, sched: TickScheduler):
        core = self.core
        # Plans finished since the last tick go in first, never mid-tick.
        delivered = self._ready_plans
        self._ready_plans = []
        for outcome in delivered:
            installs = core.open_job is not None and core.open_job.job_id == outcome.job_id and outcome.plan is not None
            core.deliver_plan(outcome)
            self.counters.plans_delivered += 1
            if installs:
                self._plan_path = (outcome.plan.path_xy, outcome.plan.key_points_xy)
                self.recorder.record_plan(outcome.plan.path_xy, outcome.plan.key_points_xy, now)
        latest = self._latest
        frame = latest.frame
        scan = frame.scan if frame is not None else None
        odom, odom_seq = self._odometry()
        ctl = self.drives
        inp = TickInputs(
            now=now,
            scan=scan,
            scan_seq=latest.seq,
            odometry=odom,
            odometry_seq=odom_seq,
            drive_fault=not (ctl is not None and ctl.healthy),
            lidar_connected=bool(self.lidar is not None and self.lidar.connected),
            overrun_streak=sched.overrun_streak,
            commands=tuple(self._drain_commands()) + (() if self.vda5050 is None else self.vda5050.commands(now)),
        )
        out = core.tick(inp)
        if ctl is not None:
            ctl.command_wheels(out.wheels[0], out.wheels[1])
        if out.plan_job is not None:
            self._start_plan(out.plan_job)
        scan_ref = None if frame is None else tick_record.ScanRef(latest.seq, float(scan.stamp), float(frame.received_at))
        # Built and encoded on the writer thread from the tick's immutable inputs and outputs.
        self.recorder.record_tick(functools.partial(_tick_body, self.tick_index, inp, out, scan_ref,
                                                    self._rx_seq - 1, tuple(delivered)), now)
        scan_age = None if scan is None else now - scan.stamp
        return inp, scan_age, out

    def _start_plan(self, job: PlanJob) -> None:
        loop = asyncio.get_running_loop()
        self.counters.plans_started += 1
        if job.reason != "goal":
            self.counters.replans += 1
        fut = loop.run_in_executor(self._executor, self.core.compute_plan, job)

        def done(f: asyncio.Future) -> None:
            if f.cancelled():
                return
            exc = f.exception()
            if exc is not None:  # compute_plan never raises PlanningError; anything else is a bug
                log.error("plan job %d failed: %s: %s", job.job_id, type(exc).__name__, exc)
                self._ready_plans.append(PlanOutcome(job.job_id, None, str(exc), type(exc).__name__))
                return
            self._ready_plans.append(f.result())

        fut.add_done_callback(done)

    def _after_tick(self, inp: TickInputs, out: TickOutput, scan_age: Optional[float], now: float,
                    overrun_streak: int) -> None:
        """Recording, telemetry, sd_notify of one tick. The loop figures exported are this
        tick's scan age and the previous tick's compute time and jitter (this one is not over)."""
        rec = self.recorder
        t = out.now
        new_scan = inp.scan is not None and inp.scan_seq != getattr(self, "_last_scan_seq", -2)
        self._last_scan_seq = inp.scan_seq
        prev = self._prev_timing
        loop_fig = {"compute_ms": None if prev is None else prev.compute * 1e3,
                    "jitter_ms": None if prev is None else prev.jitter * 1e3,
                    "scan_age_ms": None if scan_age is None else scan_age * 1e3,
                    "overruns": self.stats.overruns, "overrun_streak": overrun_streak, "tick": self.tick_index}
        for e in out.events:
            log.info("%s", e)
        if self._was_allowed and not out.safety.allowed:
            self.counters.stop_events += 1
        self._was_allowed = out.safety.allowed
        rec.record_command(out.command, t, planner_cmd=out.planner_command, wheels=out.wheels, allowed=out.safety.allowed)
        if out.pose is not None:
            rec.record_pose(out.pose.pose, t)
        if new_scan:
            rec.record_scan(inp.scan)
        d = out.diagnostics
        if d is not None:
            rec.record_diagnostics(d, t)
            if out.pose is not None and math.isfinite(d.r_win):
                rec.record_window((out.pose.pose.x, out.pose.pose.y), d.r_win, t, d.subgoal_xy)
        if new_scan and self.core.tracker is not None:
            # Stamped with the scan the tracks come from; an entity outlives a few missed ticks.
            rec.record_tracks(out.tracks, inp.scan.stamp, 3.0 * self.cfg.control.period)
        if self.drives is not None:
            fb = self.drives.feedback()
            if fb.stamp > 0.0 and fb.stamp != self._fb_stamp_recorded:
                self._fb_stamp_recorded = fb.stamp
                rec.record_wheel_feedback(fb)
        rec.record_health(out.safety, t, extra={"loop": loop_fig, "mode": out.mode,
                                                "drives": None if self.drives is None else self.drives.state,
                                                "lidar_connected": inp.lidar_connected,
                                                "recorder_dropped": rec.dropped,
                                                # state, pauses (a full disk, a write error)
                                                "recorder": rec.health})
        tel = self.telemetry
        if tel is not None:
            self._publish(tel, inp, out, loop_fig, new_scan, now)
        if self.vda5050 is not None:
            self.vda5050.observe(out, now)
        self._notify(out, overrun_streak, now)
        self.last_output = out

    def _report(self, inp: TickInputs, out: TickOutput, timing: TickTiming, scan_age: Optional[float]) -> None:
        index = self.tick_index
        self.tick_index += 1
        if self._observer is not None:
            try:
                self._observer(TickReport(index, inp, out, timing, scan_age))
            except Exception as exc:
                log.error("tick observer failed: %s", exc)

    def _publish(self, tel, inp: TickInputs, out: TickOutput, loop_fig: dict, new_scan: bool, now: float) -> None:
        goal = None if out.goal is None else (out.goal[0], out.goal[1], None)
        # The payloads are built on the publisher thread; the tick hands over immutable values.
        tel.publish_state(functools.partial(_state_body, tel.robot_id, out, time.time(), loop_fig))
        if new_scan:
            tel.publish_scan(inp.scan)
        if self._plan_path is not None:
            tel.publish_path(self._plan_path[0], self._plan_path[1], out.now, goal)
        if now - self._last_diag_at >= self.cfg.telemetry.diagnostics_period:
            self._last_diag_at = now
            tel.publish_diagnostics(self._diagnostics_snapshot(), out.now)

    def diagnostics(self) -> dict:
        """The runtime's report (loop timing, devices, recorder, counters), JSON-ready."""
        return self._diagnostics_snapshot()()

    def _diagnostics_snapshot(self) -> Callable[[], dict]:
        """The state :meth:`diagnostics` reports, copied now (cheap, on the loop thread); the
        returned callable builds the report (percentiles, JSON-ready dict) on any thread."""
        lidar_stats = None
        if self.lidar is not None:
            s = self.lidar.stats
            lidar_stats = {"connected": self.lidar.connected, "scans": s.scans, "dropped": s.dropped,
                           "stale_events": s.stale_events, "connections": s.connections, "failures": s.failures}
        drives = None
        if self.drives is not None:
            f = self.drives.fault
            drives = {"state": self.drives.state, "healthy": self.drives.healthy,
                      "fault": None if f is None else f.message, "error_frames": self.drives.error_frames}
        c = self.counters
        counters = {"telegrams": c.telegrams, "can_rx": c.can_rx, "can_tx": c.can_tx,
                    "plans_started": c.plans_started, "plans_delivered": c.plans_delivered,
                    "replans": c.replans, "stop_events": c.stop_events, "commands": c.commands,
                    "drive_start_attempts": c.drive_start_attempts, "watchdog_pings": c.watchdog_pings}
        stats = self.stats.snapshot()
        recorder = None if self.recorder is None else self.recorder.status
        mode = None if self.last_output is None else self.last_output.mode

        vda = None if self.vda5050 is None else self.vda5050.status()

        def build() -> dict:
            return {"loop": stats.summary(), "lidar": lidar_stats, "drives": drives,
                    "recorder": None if recorder is None else recorder.as_dict(),
                    "counters": counters, "mode": mode, "vda5050": vda}

        return build

    def _notify(self, out: TickOutput, overrun_streak: int, now: float) -> None:
        n = self.notifier
        drives_up = self.drives is not None and self.drives.healthy
        lidar_up = self.lidar is not None and self.lidar.connected
        if not self._ready_sent and drives_up and lidar_up:
            self._ready_sent = True
            log.info("devices up: LiDAR %s:%d streaming, drives enabled; READY", self.cfg.lidar.host, self.cfg.lidar.port)
            n.ready(self._status_text(out))
        if self._watchdog_every is not None and self._ready_sent:
            healthy = (overrun_streak < self.cfg.safety.overrun_streak_limit
                       and all(not t.done() for t in self._tasks if t.get_name() in ("agv-lidar", "agv-drives")))
            if healthy and (self._last_ping is None or now - self._last_ping >= self._watchdog_every * 0.5):
                self._last_ping = now
                self.counters.watchdog_pings += 1
                n.watchdog()
        if self._ready_sent:
            text = self._status_text(out)
            if text != self._last_status and now - self._last_status_at >= 1.0:
                self._status(text)
                self._last_status_at = now

    def _status_text(self, out: TickOutput) -> str:
        health = out.safety.health.value
        reasons = ",".join(out.safety.reason_names())
        goal = "" if out.goal is None else f" goal=({out.goal[0]:.2f},{out.goal[1]:.2f})"
        return f"running: mode={out.mode} health={health}{' (' + reasons + ')' if reasons else ''}{goal}"

    def _status(self, text: str) -> None:
        self._last_status = text
        self.notifier.status(text)


def _tick_body(index: int, inp: TickInputs, out: TickOutput, scan_ref, can_rx_seq: int,
               delivered: tuple) -> dict:
    """The ``/runtime/tick`` body of one tick (run on the recorder's writer thread)."""
    rec = tick_record.make_record(index, inp, out, scan=scan_ref, odometry_can_rx_seq=can_rx_seq, delivered=delivered)
    return tick_record.encode(rec)


def _state_body(robot_id: str, out: TickOutput, wall_time: float, loop_fig: dict) -> dict:
    """The ``agv/<id>/state`` payload of one tick (run on the telemetry publisher thread)."""
    from agv_runtime.telemetry.payloads import health_fields, state_payload, tracks_field

    d = out.diagnostics
    goal = None if out.goal is None else (out.goal[0], out.goal[1], None)
    extra = {"planner_status": None if d is None else d.status,
             "measured": None if out.pose is None else {"v": out.pose.v, "omega": out.pose.omega},
             "loop": loop_fig,
             "localization": out.localization or None,
             "tracks": tracks_field(out.tracks)}
    if out.pose is None:
        state = state_payload(robot_id, out.now, wall_time, Pose2D(0.0, 0.0, 0.0), out.command, out.mode,
                              health_fields(out.safety), None, goal, None, extra)
        state["pose"] = None
        return state
    return state_payload(robot_id, out.now, wall_time, out.pose.pose, out.command, out.mode,
                         health_fields(out.safety), None if d is None or d.subgoal_index < 0 else d.subgoal_index,
                         goal, out.pose.confidence, extra)


async def run_app(cfg: Config, **kw) -> int:
    """Build and run a :class:`RuntimeApp` (what `agv run` does inside its event loop)."""
    return await RuntimeApp(cfg, **kw).run()
