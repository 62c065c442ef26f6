"""The recorder bridge: the MCAP log of a live run, as one part of the runtime.

Opens :class:`~agv_runtime.recorder.McapRecorder` (with the effective config and the map, so
`agv replay LOG` needs no --config) and routes the ``agv`` loggers into ``/log``; per tick it
records the tick's immutable facts: an installed plan, the ``/runtime/tick`` replay record
(built on the writer thread), command, pose, a new scan, diagnostics, the adaptive window, the
wheel feedback and health. Raw device traffic (telegrams, CAN frames) is recorded by the devices
through :attr:`RecorderBridge.recorder`. On exit the log handlers go and the recorder finishes
its file on a thread within what is left of the stop budget.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
from collections.abc import Callable
from typing import Any, Optional

from agv_runtime.config import Config, resolve_path
from agv_runtime.control.fields import FieldSet
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.recorder import McapRecorder, RecorderLogHandler
from agv_runtime.runtime import tick_record
from agv_runtime.runtime.core import PlanOutcome, TickInputs, TickOutput
from agv_runtime.runtime.parts import StopBudget, TickFacts

log = logging.getLogger("agv.runtime")

LOGGERS = ("agv", "agv_runtime.drivers", "agv_runtime.telemetry")  # what goes into /log


class RecorderBridge:
    def __init__(self, cfg: Config, grid: GridMap, clock: Callable[[], float], budget: StopBudget,
                 metadata: dict[str, str], *, fields: Optional[FieldSet] = None, tracking: bool = False):
        self._cfg = cfg
        self._fields = fields  # the core's safety fields (None: the fixed stop zone)
        self._tracking = tracking
        self._fields_drawn: Any = None  # what /safety/fields last showed, and when
        self._fields_drawn_at = -math.inf
        self._grid = grid
        self._clock = clock
        self._budget = budget
        self._metadata = metadata
        self.recorder: Optional[McapRecorder] = None
        self._log_handler: Optional[RecorderLogHandler] = None
        self._fb_stamp_recorded: Optional[float] = None

    async def __aenter__(self) -> RecorderBridge:
        cfg = self._cfg
        loop = asyncio.get_running_loop()
        rec = McapRecorder(cfg.recorder, resolve_path(cfg, cfg.recorder.dir), robot_id=cfg.telemetry.robot_id,
                           clock=self._clock, on_alarm=_alarm_on(loop), metadata=self._metadata,
                           wake_per_message=False)
        rec.start()
        self.recorder = rec
        if cfg.recorder.enabled:
            rec.set_map(self._grid, self._clock())
            self._log_handler = RecorderLogHandler(rec, self._clock)
            for name in LOGGERS:
                lg = logging.getLogger(name)
                lg.addHandler(self._log_handler)
                if lg.level == logging.NOTSET:  # /log gets INFO lines even without a CLI log setup
                    lg.setLevel(logging.INFO)
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._log_handler is not None:
            for name in LOGGERS:
                logging.getLogger(name).removeHandler(self._log_handler)
        if self.recorder is not None:
            left = self._budget.left(floor=0.2, reserve=0.1)
            status = await asyncio.to_thread(self.recorder.close, left)
            if status.dropped:
                log.warning("recorder dropped %d message(s): %s", status.dropped, dict(status.dropped_by_topic))

    # ------------------------------------------------------------------ per tick
    def on_tick(self, tick: TickFacts) -> None:
        rec = self.recorder
        assert rec is not None
        inp, out = tick.inputs, tick.output
        if tick.installed_plan is not None:
            rec.record_plan(tick.installed_plan[0], tick.installed_plan[1], tick.now)
        scan_ref = None
        if tick.frame is not None and inp.scan is not None:
            scan_ref = tick_record.ScanRef(tick.inputs.scan_seq, float(inp.scan.stamp), float(tick.frame.received_at))
        # Built and encoded on the writer thread from the tick's immutable inputs and outputs.
        rec.record_tick(functools.partial(_tick_body, tick.index, inp, out, scan_ref, tick.can_rx_seq, tick.delivered),
                        tick.now)
        t = out.now
        rec.record_command(out.command, t, planner_cmd=out.planner_command, wheels=out.wheels, allowed=out.safety.allowed)
        if out.pose is not None:
            rec.record_pose(out.pose.pose, t)
        if tick.new_scan:
            rec.record_scan(inp.scan)
        d = out.diagnostics
        if d is not None:
            rec.record_diagnostics(d, t)
            if out.pose is not None and math.isfinite(d.r_win):
                rec.record_window((out.pose.pose.x, out.pose.pose.y), d.r_win, t, d.subgoal_xy)
        if tick.new_scan and self._tracking and inp.scan is not None:
            # Stamped with the scan the tracks come from; an entity outlives a few missed ticks.
            rec.record_tracks(out.tracks, inp.scan.stamp, 3.0 * self._cfg.control.period)
        fb = tick.wheel_feedback
        if fb is not None and fb.stamp > 0.0 and fb.stamp != self._fb_stamp_recorded:
            self._fb_stamp_recorded = fb.stamp
            rec.record_wheel_feedback(fb)
        rec.record_health(out.safety, t, extra={"loop": tick.loop, "mode": out.mode, "drives": tick.drive_state,
                                                # why drive_fault holds the wheels (bus-off, a rebooted drive...)
                                                "drive_fault": tick.drive_fault,
                                                "wall_clock": tick.wall_clock,
                                                "lidar_connected": inp.lidar_connected,
                                                "recorder_dropped": rec.dropped,
                                                # state, pauses (a full disk, a write error)
                                                "recorder": rec.health})
        self._record_fields(out, tick.now)

    def _record_fields(self, out: TickOutput, now: float) -> None:
        """``/safety/fields`` when the active ranges or violations change, and every second (so
        each file and a viewer that joins late has them); the scene is built on the writer thread."""
        fs = out.safety.fields
        if fs is None or self._fields is None or self.recorder is None:
            return
        key = (fs.range_index, fs.rear_range_index, fs.protective_violated, fs.warning_violated,
               fs.rear_violated, fs.rear_warning_violated)
        if key != self._fields_drawn or now - self._fields_drawn_at >= 1.0:
            self._fields_drawn, self._fields_drawn_at = key, now
            self.recorder.record_fields(self._fields.drawn(fs), out.now)

    def between_ticks(self) -> None:
        # The writer thread encodes what this tick handed it now, between ticks: woken during
        # the tick it would take the GIL from it.
        if self.recorder is not None:
            self.recorder.kick()


def _alarm_on(loop: asyncio.AbstractEventLoop) -> Callable[[str], None]:
    def alarm(reason: str) -> None:  # writer thread
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(log.error, "recorder alarm: %s (driving goes on)", reason)
    return alarm


def _tick_body(index: int, inp: TickInputs, out: TickOutput, scan_ref: Any, can_rx_seq: int,
               delivered: tuple[PlanOutcome, ...]) -> dict:
    """The ``/runtime/tick`` body of one tick (run on the recorder's writer thread)."""
    rec = tick_record.make_record(index, inp, out, scan=scan_ref, odometry_can_rx_seq=can_rx_seq, delivered=delivered)
    return tick_record.encode(rec)
