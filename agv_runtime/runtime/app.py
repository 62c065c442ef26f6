"""The live runtime (`agv run`): composes the parts around the deterministic core, in one place.

Everything is built here from one :class:`~agv_runtime.config.Config`. The parts, each an async
context manager with one lifecycle, are entered in this order on one
:class:`contextlib.AsyncExitStack` and left in reverse at shutdown (SIGTERM/SIGINT or
:meth:`RuntimeApp.request_stop`), within ``control.stop_timeout``:

1. :class:`~agv_runtime.runtime.watchdog.Watchdog`: sd_notify STATUS/READY/WATCHDOG; STOPPING=1
   first thing at shutdown, the socket closed last;
2. :class:`~agv_runtime.runtime.recorder_bridge.RecorderBridge`: the MCAP log (finished on exit);
3. :class:`~agv_runtime.runtime.telemetry_bridge.TelemetryBridge` (``telemetry.enabled``): Zenoh
   state out, remote commands in (closed on exit); then the VDA 5050 adapter
   (``vda5050.enabled``, :mod:`agv_runtime.fleet.vda5050.adapter`): orders in, state out over MQTT
   (OFFLINE and disconnect on exit);
4. :class:`~agv_runtime.runtime.devices.Devices`: the LMS111 client and the CAN drives with
   their supervision (wheels zeroed and disabled, LiDAR stream stopped on exit);
5. :class:`~agv_runtime.runtime.control_loop.ControlLoop`: the tick, global planning in a
   worker thread (cancelled first on exit).

The parts meet only through :mod:`agv_runtime.runtime.parts`: the loop asks its command sources
before the tick and hands its sinks the tick's :class:`TickFacts` after it. A new part (say a
fleet interface composed when its config section is enabled) is entered in :meth:`_compose` and
listed as a source and/or sink.

:class:`RuntimeCore` runs the tick; global planning (``core.compute_plan``) runs in a worker
thread and the result is delivered with ``core.deliver_plan`` at the *start* of a tick. A lost
device stops the wheels through the safety supervisor and is reconnected in-process.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os
import signal
import sys
import time
from collections.abc import AsyncIterator, Callable, Iterator, Mapping
from typing import Any, Optional

from agv_runtime.config import Config, ConfigError, resolve_path
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.recorder import McapRecorder
from agv_runtime.runtime.control_loop import ControlLoop, TickReport
from agv_runtime.runtime.core import RuntimeCore, TickOutput
from agv_runtime.runtime.devices import Devices
from agv_runtime.runtime.loop_timing import TimingStats
from agv_runtime.runtime.parts import CommandSource, RuntimeCounters, StartupError, StopBudget, TickSink
from agv_runtime.runtime.recorder_bridge import RecorderBridge
from agv_runtime.runtime.run_metadata import run_metadata as config_metadata
from agv_runtime.runtime.telemetry_bridge import TelemetryBridge
from agv_runtime.runtime.warm import warm_up
from agv_runtime.runtime.watchdog import Watchdog
from agv_runtime.telemetry.payloads import fields_fields

log = logging.getLogger("agv.runtime")

__all__ = ["RuntimeApp", "RuntimeCounters", "StartupError", "TickReport", "load_runtime_map", "run_app"]


def load_runtime_map(cfg: Config) -> GridMap:
    """The map named by ``map.file``; ConfigError when it is missing or unreadable."""
    from agv_runtime.planning.map_io import MapError, load_map

    if cfg.map.file is None:
        from agv_runtime.shipped import shipped

        # An absolute path that exists wherever the package is installed (`agv config path`).
        raise ConfigError("map.file", "agv run needs a map (map_server YAML), e.g. "
                                      f"--set map.file={shipped('maps/warehouse.yaml')}")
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
        self._run_metadata = dict(run_metadata or {})
        self.counters = RuntimeCounters()
        self.stats = TimingStats()
        self.core: Optional[RuntimeCore] = None
        self._watchdog: Optional[Watchdog] = None
        self._recorder: Optional[RecorderBridge] = None
        self._telemetry: Optional[TelemetryBridge] = None
        self._devices: Optional[Devices] = None
        self._loop: Optional[ControlLoop] = None
        self._stop: Optional[asyncio.Event] = None  # created on the loop in run()
        self.vda5050: Any = None  # the VDA 5050 adapter (vda5050.enabled)
        self.exit_reason = ""

    # ------------------------------------------------------------------ what observers read
    @property
    def recorder(self) -> Optional[McapRecorder]:
        return None if self._recorder is None else self._recorder.recorder

    @property
    def telemetry(self) -> Any:
        """The open :class:`~agv_runtime.telemetry.Telemetry` session (None until open / disabled)."""
        return None if self._telemetry is None else self._telemetry.telemetry

    @property
    def lidar(self) -> Any:
        """The :class:`~agv_runtime.drivers.lms111.client.Lms111Client` (None before start)."""
        return None if self._devices is None else self._devices.lidar.client

    @property
    def drives(self) -> Any:
        """The current :class:`~agv_runtime.drivers.cia402.DriveController` (None before the first
        bring-up attempt)."""
        return None if self._devices is None else self._devices.drives.controller

    @property
    def tick_index(self) -> int:
        return 0 if self._loop is None else self._loop.tick_index

    @property
    def last_output(self) -> Optional[TickOutput]:
        return None if self._loop is None else self._loop.last_output

    @property
    def plan_path(self) -> Optional[tuple[Any, Any]]:
        """(path_xy, key_points_xy) of the installed global plan, if any."""
        return None if self._loop is None else self._loop.plan_path

    # ------------------------------------------------------------------ lifecycle
    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the runtime to shut down (thread-unsafe: call on the loop thread)."""
        if self._stop is not None and not self._stop.is_set():
            self.exit_reason = reason
            self._stop.set()

    async def run(self) -> int:
        """Start everything, run the control loop until stopped, shut down cleanly; returns 0."""
        self._stop = asyncio.Event()
        budget = StopBudget(self.cfg.control.stop_timeout, self.clock)
        try:
            async with contextlib.AsyncExitStack() as stack:
                if self._install_signals:
                    stack.enter_context(self._signals())
                stack.enter_context(_switch_interval(self.cfg.control.gil_switch_interval))
                frozen = stack.enter_context(_GcFreeze())
                loop = await self._compose(stack, budget)
                if self.cfg.control.gc_freeze:
                    # The start-up heap never becomes garbage; a full collection rescanning it
                    # took 30-40 ms with the GIL held (a stalled tick) each time it ran one.
                    frozen.freeze()
                # Runs first on exit: the shutdown's clock starts, the service manager hears.
                stack.callback(self._begin_shutdown, budget)
                await self._until_stopped(loop)
        finally:
            if budget.started_at is not None:
                log.info("stopped in %.2f s (%s)", budget.elapsed, self.exit_reason or "shutdown")
        return 0

    async def _compose(self, stack: contextlib.AsyncExitStack, budget: StopBudget) -> ControlLoop:
        cfg = self.cfg
        watchdog = self._watchdog = await stack.enter_async_context(Watchdog(cfg, self._env, self.counters))
        warm_up(cfg)  # load or compile every kernel a period needs, before the devices are up
        core = self.core = RuntimeCore(cfg, self.grid)
        # The effective config travels in the log, so `agv replay LOG` needs no --config.
        meta = {"config_period": str(cfg.control.period), "map": self.grid.name,
                **config_metadata(cfg, self.grid), **self._run_metadata}
        recorder = self._recorder = await stack.enter_async_context(
            RecorderBridge(cfg, self.grid, self.clock, budget, meta, fields=core.fields,
                           tracking=core.tracker is not None))
        sources: list[CommandSource] = []
        sinks: list[TickSink] = [recorder]
        if cfg.telemetry.enabled:
            telemetry = self._telemetry = await stack.enter_async_context(TelemetryBridge(
                cfg, self.grid, core.global_planner.risk_map.cspace, self.clock, self.counters,
                info=self._info, diagnostics=self._diagnostics_snapshot))
            sources.append(telemetry)
            sinks.append(telemetry)
        if cfg.vda5050.enabled:
            self.vda5050 = await stack.enter_async_context(_vda5050(cfg, self.grid, core))
            sources.append(self.vda5050)
            sinks.append(self.vda5050)
        sinks.append(watchdog)
        assert recorder.recorder is not None
        self._devices = await stack.enter_async_context(
            Devices(cfg, recorder.recorder, self.counters, self.clock, budget, watchdog.status, self._can_bus))
        self._loop = await stack.enter_async_context(
            ControlLoop(cfg, core, self._devices, sources, sinks, self.clock, self.counters, self.stats, self._observer))
        return self._loop

    async def _until_stopped(self, loop: ControlLoop) -> None:
        assert self._stop is not None and loop.task is not None
        stopper = asyncio.ensure_future(self._stop.wait())
        try:
            done, _ = await asyncio.wait({loop.task, stopper}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stopper.cancel()
        if loop.task in done and loop.task.exception() is not None:
            exc = loop.task.exception()
            log.error("control loop failed: %s: %s", type(exc).__name__, exc)
            self.exit_reason = "control loop failed"
            raise exc  # type: ignore[misc]

    def _begin_shutdown(self, budget: StopBudget) -> None:
        budget.start()
        if self._watchdog is not None:
            self._watchdog.stopping(self.exit_reason or "shutdown")

    @contextlib.contextmanager
    def _signals(self) -> Iterator[None]:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(ValueError, RuntimeError, NotImplementedError):
                loop.add_signal_handler(sig, self.request_stop, f"signal {sig.name}")
        try:
            yield
        finally:
            for sig in (signal.SIGTERM, signal.SIGINT):
                with contextlib.suppress(Exception):
                    loop.remove_signal_handler(sig)

    # ------------------------------------------------------------------ reports
    def _info(self) -> dict:
        out = self.last_output
        return {"mode": out.mode if out else "starting", "uptime_ticks": self.tick_index}

    def diagnostics(self) -> dict:
        """The runtime's report (loop timing, devices, recorder, counters), JSON-ready."""
        return self._diagnostics_snapshot()()

    def _diagnostics_snapshot(self) -> Callable[[], dict]:
        """The state :meth:`diagnostics` reports, copied now (cheap, on the loop thread); the
        returned callable builds the report (percentiles, JSON-ready dict) on any thread."""
        lidar_stats = None
        client = self.lidar
        if client is not None:
            s = client.stats
            lidar_stats = {"connected": client.connected, "scans": s.scans, "dropped": s.dropped,
                           "stale_events": s.stale_events, "connections": s.connections, "failures": s.failures}
        drives = None
        ctl = self.drives
        if ctl is not None:
            f = ctl.fault
            drives = {"state": ctl.state, "healthy": ctl.healthy,
                      "fault": None if f is None else f.message, "error_frames": ctl.error_frames}
        c = self.counters
        counters = {"telegrams": c.telegrams, "can_rx": c.can_rx, "can_tx": c.can_tx,
                    "plans_started": c.plans_started, "plans_delivered": c.plans_delivered,
                    "plans_superseded": c.plans_superseded,
                    "replans": c.replans, "stop_events": c.stop_events, "stop_reasons": dict(c.stop_reasons),
                    "commands": c.commands,
                    "drive_start_attempts": c.drive_start_attempts, "watchdog_pings": c.watchdog_pings}
        stats = self.stats.snapshot()
        recorder = None if self.recorder is None else self.recorder.status
        mode = None if self.last_output is None else self.last_output.mode
        fields = None if self.last_output is None else self.last_output.safety.fields
        vda = None if self.vda5050 is None else self.vda5050.status()
        tel = self.telemetry
        telemetry = None if tel is None else {
            "accepted": tel.accepted, "rejected": tel.rejected, "refusals_held_back": tel.refusals.suppressed_total,
            "answers_held_back": tel.answers_held_back,
            "commands_queued": 0 if tel.commands is None else tel.commands.qsize(),
            "commands_in_flight": tel.commands_in_flight, "outbox_dropped": tel.outbox_dropped,
            "publish_errors": tel.publish_errors,
            "links": None if tel.links is None else {"routers": tel.links[0], "peers": tel.links[1]}}

        def build() -> dict:
            return {"loop": stats.summary(), "lidar": lidar_stats, "drives": drives,
                    "recorder": None if recorder is None else recorder.as_dict(),
                    "counters": counters, "mode": mode, "vda5050": vda, "fields": fields_fields(fields),
                    "telemetry": telemetry}

        return build


@contextlib.asynccontextmanager
async def _vda5050(cfg: Config, grid: GridMap, core: RuntimeCore) -> AsyncIterator[Any]:
    """The VDA 5050 adapter (MQTT), its broker problems at start one line (StartupError)."""
    from agv_runtime.fleet.vda5050.adapter import Vda5050Adapter
    from agv_runtime.fleet.vda5050.mqtt import Vda5050Error

    try:
        adapter = Vda5050Adapter(cfg, grid, core)
        await adapter.__aenter__()
    except Vda5050Error as exc:
        raise StartupError(str(exc)) from None
    try:
        yield adapter
    finally:
        with contextlib.suppress(Exception):
            await adapter.__aexit__(None, None, None)


class _GcFreeze:
    """``gc.freeze()`` on request, undone on exit (the objects go back to the collector)."""

    def __init__(self) -> None:
        self.frozen = False

    def __enter__(self) -> _GcFreeze:
        return self

    def freeze(self) -> None:
        gc.collect()
        gc.freeze()
        self.frozen = True

    def __exit__(self, *exc: object) -> None:
        if self.frozen:
            gc.unfreeze()
            self.frozen = False


@contextlib.contextmanager
def _switch_interval(interval: float) -> Iterator[None]:
    """``sys.setswitchinterval`` for the run when ``interval`` > 0 (``control.gil_switch_interval``)."""
    before = sys.getswitchinterval()
    if interval > 0.0:
        sys.setswitchinterval(interval)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


async def run_app(cfg: Config, **kw: Any) -> int:
    """Build and run a :class:`RuntimeApp` (what `agv run` does inside its event loop)."""
    return await RuntimeApp(cfg, **kw).run()
