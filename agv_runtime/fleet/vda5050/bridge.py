"""The loop-side glue of the VDA 5050 interface: transport in, machine, core commands out.

:class:`Vda5050Bridge` is what a control loop calls, twice per tick and never blocking:

* :meth:`~Vda5050Bridge.commands` before ``RuntimeCore.tick``: drains the messages the transport
  received and the finished route checks into the machine, returns the core commands to give
  this tick (they are recorded in ``/runtime/tick`` like every other command);
* :meth:`~Vda5050Bridge.observe` after it: hands the tick's outcome to the machine, submits its
  route checks and its state/visualization/factsheet snapshots to the transport.

Transports: :class:`~agv_runtime.fleet.vda5050.mqtt.MqttTransport` (the live robot) and
:class:`LocalTransport` (in-process, for the lockstep simulator and tests). Route checks run in
a worker thread live (:class:`ThreadRouteRunner`) and synchronously in lockstep runs
(:class:`SyncRouteRunner`); both call :func:`check_route`.
"""

from __future__ import annotations

import concurrent.futures
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Optional, Protocol

from agv_runtime.fleet.vda5050 import builders
from agv_runtime.fleet.vda5050.machine import MachineSettings, MapCheck, RouteCheck, Vda5050Machine, VehicleView

# Safety stop reasons that are a protective-field violation (the stop zone, and protective
# fields should the supervisor report them under these names).
FIELD_REASONS = frozenset({"obstacle", "protective_field", "field_violation"})


class Transport(Protocol):
    def poll(self) -> list[tuple[str, bytes]]:
        """Received (topic, payload) pairs since the last call; topic is "order" or "instantActions"."""

    def publish(self, kind: str, payload: Any) -> None:
        """Queue a machine outbox entry ("state", "visualization", "factsheet") for sending."""

    def take_reconnected(self) -> bool:
        """True once after each (re)connection to the broker."""

    def kick(self) -> None:
        """Wake the sender (called between ticks)."""


class RouteRunner(Protocol):
    def submit(self, check: RouteCheck) -> None: ...

    def poll(self) -> list[tuple[int, tuple[tuple[str, str], ...]]]: ...


def check_route(global_planner, check: RouteCheck) -> tuple[tuple[str, str], ...]:
    """Plan every segment of ``check`` with the safe A* planner; the (node_id, reason) of the
    first one that fails, or () when all have a route. Thread-safe (reads the risk map only)."""
    from agv_runtime.planning.global_planner import PlanningError

    for start, goal, node_id in check.segments:
        try:
            global_planner.plan(start, goal)
        except PlanningError as exc:
            return ((node_id, str(exc)),)
    return ()


class SyncRouteRunner:
    """Route checks computed at once (lockstep simulation): the answer is there at the next poll."""

    def __init__(self, global_planner):
        self.planner = global_planner
        self._done: list = []

    def submit(self, check: RouteCheck) -> None:
        self._done.append((check.check_id, check_route(self.planner, check)))

    def poll(self) -> list:
        out, self._done = self._done, []
        return out


class ThreadRouteRunner:
    """Route checks on a worker thread (A* releases the GIL); answers collected without waiting."""

    def __init__(self, global_planner, executor: Optional[concurrent.futures.Executor] = None):
        self.planner = global_planner
        self._own = executor is None
        self.executor = executor or concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="vda5050-route")
        self._done: queue.SimpleQueue = queue.SimpleQueue()

    def submit(self, check: RouteCheck) -> None:
        def run() -> None:
            try:
                res = check_route(self.planner, check)
            except Exception as exc:  # a bug, not a planning failure: refuse the order, say why
                res = (("?", f"{type(exc).__name__}: {exc}"),)
            self._done.put((check.check_id, res))

        self.executor.submit(run)

    def poll(self) -> list:
        out = []
        while True:
            try:
                out.append(self._done.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        if self._own:
            self.executor.shutdown(wait=False, cancel_futures=True)


def view_of(out) -> VehicleView:
    """The :class:`VehicleView` of a :class:`~agv_runtime.runtime.core.TickOutput`."""
    est = out.pose
    loc = out.localization or {}
    dev = None
    sx, sy = loc.get("std_x"), loc.get("std_y")
    if isinstance(sx, (int, float)) and isinstance(sy, (int, float)) and math.isfinite(sx) and math.isfinite(sy):
        dev = math.hypot(float(sx), float(sy))
    reasons = tuple(out.safety.reason_names())
    return VehicleView(
        now=float(out.now),
        pose=None if est is None else est.pose,
        localization_score=None if est is None else float(est.confidence),
        deviation_range=dev,
        v=0.0 if est is None else float(est.v),
        omega=0.0 if est is None else float(est.omega),
        cmd_v=float(out.command.v), cmd_omega=float(out.command.omega),
        mode=out.mode, goal_request=getattr(out, "goal_request", None), paused=bool(getattr(out, "paused", False)),
        estop=bool(out.safety.estop_latched), field_violation=any(r in FIELD_REASONS for r in reasons),
        stop_reasons=reasons, events=tuple(out.events))


def machine_settings(cfg, grid) -> MachineSettings:
    """:class:`MachineSettings` from the runtime config and the map (mapId = the map file's stem)."""
    v = cfg.vda5050
    return MachineSettings(
        map_id=grid.name, map_version=map_version(grid), planner_tolerance=cfg.planner.local.goal_tolerance,
        default_deviation_xy=v.default_deviation_xy, default_deviation_theta=v.default_deviation_theta,
        min_deviation_xy=v.min_deviation_xy, min_deviation_theta=v.min_deviation_theta,
        new_base_distance=v.new_base_distance, route_retry=v.route_retry, state_period=v.state_period,
        visualization_period=0.0 if v.visualization_rate <= 0 else 1.0 / v.visualization_rate,
        height_max=v.height_max, max_nodes=v.max_nodes, initial_pose_rough=cfg.localization.initial_pose_rough,
        operating_mode=v.operating_mode, battery_charge=v.battery_charge, battery_voltage=v.battery_voltage)


def map_version(grid) -> str:
    """A short content hash of the map's cells, so a changed map gets another mapVersion."""
    import hashlib

    import numpy as np

    h = hashlib.sha1(np.ascontiguousarray(grid.occupancy).tobytes())
    h.update(f"{grid.resolution}:{grid.origin_x}:{grid.origin_y}".encode())
    return h.hexdigest()[:12]


def grid_map_check(grid, cspace) -> MapCheck:
    """A :class:`MapCheck` on a GridMap and its C-space (bool[ny, nx], True = blocked)."""
    from agv_runtime.telemetry.commands import map_goal_validator

    validate = map_goal_validator(grid, cspace)

    class _Check:
        map_id = grid.name

        def check(self, x: float, y: float) -> Optional[str]:
            why = validate(x, y)
            return None if why is None else why.replace("goal ", "position ", 1)

        def inside(self, x: float, y: float) -> bool:
            i, j = grid.world_to_cell(x, y)
            return bool(grid.in_bounds(i, j))

    return _Check()


def make_machine(cfg, grid, cspace) -> Vda5050Machine:
    return Vda5050Machine(machine_settings(cfg, grid), grid_map_check(grid, cspace))


class Vda5050Bridge:
    """See the module docstring. ``cost_s`` accumulates the loop-side time (s) it took."""

    def __init__(self, machine: Vda5050Machine, transport: Transport, routes: RouteRunner):
        self.machine = machine
        self.transport = transport
        self.routes = routes
        self.cost_s = 0.0
        self.calls = 0

    def commands(self, now: float) -> tuple:
        t0 = time.perf_counter()
        m = self.machine
        for topic, payload in self.transport.poll():
            m.receive(topic, payload)
        for check_id, failures in self.routes.poll():
            m.route_checked(check_id, failures)
        if self.transport.take_reconnected():
            m.request_state()
        out = m.take_commands()
        self.cost_s += time.perf_counter() - t0
        return out

    def observe(self, out, now: float) -> None:
        t0 = time.perf_counter()
        m = self.machine
        m.tick(view_of(out))
        for check in m.take_route_checks():
            self.routes.submit(check)
        for kind, payload in m.take_outbox(now):
            self.transport.publish(kind, payload)
        self.calls += 1
        self.cost_s += time.perf_counter() - t0

    def kick(self) -> None:
        self.transport.kick()


class LocalTransport:
    """An in-process transport: the test or simulator is the master. Messages the vehicle
    publishes are built and kept (``sent``: (topic, body) in order) and passed to ``on_publish``;
    ``deliver(topic, payload)`` hands the vehicle a message. ``wall``: Unix time for headers."""

    def __init__(self, ident: builders.Identity, facts: builders.VehicleFacts,
                 wall: Callable[[], float] = time.time, on_publish: Optional[Callable[[str, dict], None]] = None):
        self.ident = ident
        self.facts = facts
        self.wall = wall
        self.on_publish = on_publish
        self.headers = builders.HeaderCounter()
        self.sent: list[tuple[str, dict]] = []
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._lock = threading.Lock()
        self._reconnected = True
        self._emit("connection", "ONLINE")
        self._emit("factsheet", None)

    def deliver(self, topic: str, payload: bytes) -> None:
        with self._lock:
            self._inbox.append((topic, bytes(payload)))

    def poll(self) -> list[tuple[str, bytes]]:
        with self._lock:
            out = list(self._inbox)
            self._inbox.clear()
        return out

    def take_reconnected(self) -> bool:
        r, self._reconnected = self._reconnected, False
        return r

    def publish(self, kind: str, payload: Any) -> None:
        self._emit(kind, payload)

    def kick(self) -> None:
        pass

    def close(self) -> None:
        self._emit("connection", "OFFLINE")

    def _emit(self, kind: str, payload: Any) -> None:
        body = builders.build(kind, self.ident, self.headers.next(kind), self.wall(), payload, self.facts)
        topic = self.ident.topic(kind)
        self.sent.append((topic, body))
        if self.on_publish is not None:
            self.on_publish(topic, body)
