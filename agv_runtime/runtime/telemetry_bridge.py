"""The telemetry bridge: Zenoh state out and remote commands in, as one part of the runtime.

Opens :class:`~agv_runtime.telemetry.Telemetry` (background publisher thread; a Zenoh problem
at start is a :class:`StartupError`, one line); before each tick the validated remote commands
become core commands (:meth:`commands`); after it the state is published every tick (built on
the publisher thread from immutable values), a new scan decimated, the path while one is
installed, diagnostics every ``telemetry.diagnostics_period``. Closed on exit.
"""

from __future__ import annotations

import asyncio
import functools
import time
from collections.abc import Callable
from typing import Optional

import numpy as np

from agv_runtime.config import Config
from agv_runtime.localization.initial_pose import InitialPoseError, parse_initial_pose
from agv_runtime.planning.grid_map import GridMap
from agv_runtime.runtime.core import CoreCommand, EStop, GoalRequest, Release, SetPose, TickOutput
from agv_runtime.runtime.parts import RuntimeCounters, StartupError, TickFacts
from agv_runtime.telemetry import (
    GoalCommand,
    InitialPoseCommand,
    ReleaseCommand,
    StopCommand,
    Telemetry,
    TelemetryError,
    map_goal_validator,
)
from agv_runtime.telemetry.payloads import config_summary, fields_fields, health_fields, state_payload, tracks_field
from agv_runtime.types import Pose2D


class TelemetryBridge:
    """``cspace``: the planner's C-space grid (goals inside obstacles are refused);
    ``info()``: the live part of the ``agv/<id>/info`` reply; ``diagnostics()``: a snapshot
    callable of the runtime's diagnostics (see RuntimeApp.diagnostics)."""

    def __init__(self, cfg: Config, grid: GridMap, cspace: Optional[np.ndarray], clock: Callable[[], float],
                 counters: RuntimeCounters, info: Callable[[], dict], diagnostics: Callable[[], Callable[[], dict]]):
        self._cfg = cfg
        self._grid = grid
        self._cspace = cspace
        self._clock = clock
        self._counters = counters
        self._info = info
        self._diagnostics = diagnostics
        self.telemetry: Optional[Telemetry] = None
        self._last_diag_at = -float("inf")

    async def __aenter__(self) -> TelemetryBridge:
        cfg, grid = self._cfg, self._grid

        def pose_parser(data: bytes) -> object:
            try:
                return parse_initial_pose(data, grid)
            except InitialPoseError as exc:
                raise ValueError(str(exc)) from None

        def info() -> dict:
            return {"map_id": grid.name, "config": config_summary(cfg), **self._info()}

        tel = Telemetry(cfg.telemetry, base_dir=cfg.base_dir, goal_validator=map_goal_validator(grid, self._cspace),
                        info=info, clock=self._clock, initial_pose_parser=pose_parser, background=True,
                        wake_per_message=False)
        try:
            tel.open(asyncio.get_running_loop())
        except TelemetryError as exc:
            raise StartupError(f"telemetry: {exc}") from None
        self.telemetry = tel
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self.telemetry is not None:
            self.telemetry.close()

    # ------------------------------------------------------------------ commands in
    def commands(self, now: float) -> list[CoreCommand]:
        out: list[CoreCommand] = []
        tel = self.telemetry
        if tel is None or tel.commands is None:
            return out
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
                rough = self._cfg.localization.initial_pose_rough if c.rough is None else bool(c.rough)
                out.append(SetPose(Pose2D(c.x, c.y, c.theta), rough))
        self._counters.commands += len(out)
        return out

    # ------------------------------------------------------------------ state out
    def on_tick(self, tick: TickFacts) -> None:
        tel = self.telemetry
        assert tel is not None
        out = tick.output
        goal = None if out.goal is None else (out.goal[0], out.goal[1], None)
        # The payloads are built on the publisher thread; the tick hands over immutable values.
        tel.publish_state(functools.partial(_state_body, tel.robot_id, out, time.time(), tick.loop,
                                            tick.drive_state, tick.drive_fault, tick.wall_clock))
        if tick.new_scan:
            tel.publish_scan(tick.inputs.scan)
        if tick.plan_path is not None:
            tel.publish_path(tick.plan_path[0], tick.plan_path[1], out.now, goal)
        if tick.now - self._last_diag_at >= self._cfg.telemetry.diagnostics_period:
            self._last_diag_at = tick.now
            tel.publish_diagnostics(self._diagnostics(), out.now)

    def between_ticks(self) -> None:
        if self.telemetry is not None:
            self.telemetry.kick()


def _state_body(robot_id: str, out: TickOutput, wall_time: float, loop_fig: dict, drive_state: Optional[str] = None,
                drive_fault: Optional[dict] = None, wall_clock: Optional[dict] = None) -> dict:
    """The ``agv/<id>/state`` payload of one tick (run on the telemetry publisher thread)."""
    d = out.diagnostics
    goal = None if out.goal is None else (out.goal[0], out.goal[1], None)
    extra = {"planner_status": None if d is None else d.status,
             "measured": None if out.pose is None else {"v": out.pose.v, "omega": out.pose.omega},
             "loop": loop_fig,
             "localization": out.localization or None,
             "tracks": tracks_field(out.tracks),
             "fields": fields_fields(out.safety.fields),
             # the robust profile's recovery (rotate, backup...) and why, and why a goal failed
             "recovery": None if d is None else (d.recovery or None),
             "recovery_reason": None if d is None else (d.recovery_reason or None),
             "failure": None if d is None else (d.failure or None),
             # the drive controller's state and latched fault (the detail behind drive_fault)
             "drives": {"state": drive_state, "fault": drive_fault},
             "wall_clock": wall_clock}
    if out.pose is None:
        state = state_payload(robot_id, out.now, wall_time, Pose2D(0.0, 0.0, 0.0), out.command, out.mode,
                              health_fields(out.safety), None, goal, None, extra)
        state["pose"] = None
        return state
    return state_payload(robot_id, out.now, wall_time, out.pose.pose, out.command, out.mode,
                         health_fields(out.safety), None if d is None or d.subgoal_index < 0 else d.subgoal_index,
                         goal, out.pose.confidence, extra)
