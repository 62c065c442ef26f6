"""The VDA 5050 order and action state machine: pure, deterministic, time passed in.

:class:`Vda5050Machine` turns received ``order`` and ``instantActions`` payloads into the runtime
core's commands (:class:`~agv_runtime.runtime.core.GoalRequest` per released node, ``Pause``,
``Resume``, ``CancelGoal``, ``SetPose``) and reads each tick's outcome (a :class:`VehicleView`)
to track the order: nodes traversed, edges entered and left, action states, errors. It never
touches MQTT, a clock, a thread or a file; the shell (:mod:`agv_runtime.fleet.vda5050.bridge`)
feeds it and publishes what it returns, so the same inputs give the same commands and states.

Order acceptance follows §6.6.2 (Figure 8) and §6.6.4:

1. a message that is not valid JSON, violates the 2.1.0 schema or the graph rules of §6.6.1 is
   refused with ``validationError``;
2. a new ``orderId`` while the vehicle still executes an order (``nodeStates`` not empty or an
   action neither FINISHED nor FAILED) is refused with ``orderError``; 4. one whose first node is
   not within its deviation range of the vehicle with ``noRouteError``;
5. a lower ``orderUpdateId`` is refused with ``orderUpdateError``; 6. the same one is ignored;
7./8. an update must start at the decision point (the last base node) while the order runs, or at
   ``lastNodeId``/``lastNodeSequenceId`` once it is done, else ``orderUpdateError``;
   an unknown ``mapId`` or a field the vehicle cannot honour (trajectory, corridor, edge
   orientation, rotationAllowed false, maxHeight below the vehicle) gives ``orderError``; a base
   node outside the map or in an obstacle, or a base segment the global planner cannot connect
   (a :class:`RouteCheck` the shell runs off the loop) gives ``noRouteError``;
9. an accepted order replaces the states, an accepted update replaces the horizon and appends.

Refusals leave the running order untouched; their errors stay in ``state.errors`` until an order
is accepted. The vehicle drives the base node by node (one goal per node, the edge's maxSpeed as
the goal's speed cap, the node's theta and deviation as the goal's heading and tolerances) and
never enters the horizon. A node counts as traversed when the core reports arrival at its goal,
or the pose is within the node's deviation range (and heading tolerance when theta is given).

Frames and units: map frame (m, rad), speeds m/s and rad/s, times s on the caller's clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional, Protocol

from agv_runtime.fleet.vda5050.messages import (
    Action,
    Edge,
    InstantActions,
    MessageError,
    Node,
    NodePosition,
    Order,
    parse_instant_actions,
    parse_order,
)
from agv_runtime.fleet.vda5050.states import (
    EDGE,
    INSTANT,
    NODE,
    ActionState,
    ActionStatus,
    EdgeStateValue,
    ErrorRef,
    Info,
    NodeStateValue,
    Position,
    StateSnapshot,
    VehicleError,
    VisualizationSnapshot,
)
from agv_runtime.runtime.core import (
    CancelGoal,
    CoreCommand,
    CoreEvent,
    CoreEventKind,
    GoalRequest,
    Pause,
    Resume,
    SetPose,
)
from agv_runtime.types import Pose2D

INSTANT_ACTIONS = ("cancelOrder", "startPause", "stopPause", "initPosition", "stateRequest", "factsheetRequest")
NODE_ACTIONS = ("initPosition",)
# The vehicle stands still when the wheels are commanded below (STANDSTILL_V, STANDSTILL_W) and
# the measured motion is below the looser (MEASURED_V, MEASURED_W): a localizer's velocity
# estimate jitters by a few cm/s on a standing robot.
STANDSTILL_V = 0.01  # m/s
STANDSTILL_W = 0.02  # rad/s
MEASURED_V = 0.05  # m/s
MEASURED_W = 0.1  # rad/s
ERROR_ONSET = 0.5  # s a safety stop cause must last before it is reported in errors/information
ERROR_RELEASE = 1.0  # s it must be gone before the report is withdrawn

ORDER, INSTANT_TOPIC = "order", "instantActions"


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class MapCheck(Protocol):
    """Cheap map look-ups the machine makes while accepting an order (thread-free, pure)."""

    map_id: str

    def check(self, x: float, y: float) -> Optional[str]:
        """None when (x, y) (m, map frame) is inside the map and in free C-space, else why not."""

    def inside(self, x: float, y: float) -> bool:
        """(x, y) is inside the map bounds."""


@dataclass(frozen=True)
class MachineSettings:
    """From ``vda5050.*`` plus the runtime's own tolerances (see the config reference)."""

    map_id: str
    map_version: str = "1"
    planner_tolerance: float = 0.2
    default_deviation_xy: float = 0.3
    default_deviation_theta: float = 0.1
    min_deviation_xy: float = 0.05
    min_deviation_theta: float = 0.02
    new_base_distance: float = 3.0
    route_retry: float = 5.0
    state_period: float = 1.0
    visualization_period: float = 0.1  # 0 = no visualization messages
    height_max: float = 0.5
    max_nodes: int = 1000
    initial_pose_rough: bool = False
    operating_mode: str = "AUTOMATIC"
    battery_charge: float = 100.0
    battery_voltage: Optional[float] = None


@dataclass(slots=True)  # built every tick: a plain slotted class is ~4x cheaper than a frozen one
class VehicleView:
    """What the machine reads from one tick (the shell builds it from the core's TickOutput).

    ``pose``: the estimate (map frame) or None; ``v``/``omega``: measured (m/s, rad/s);
    ``cmd_v``/``cmd_omega``: what went to the wheels; ``goal_request``: the core's active goal
    command (compared by identity); ``stop_reasons``: the safety supervisor's reason names.
    """

    now: float
    pose: Optional[Pose2D] = None
    localization_score: Optional[float] = None
    deviation_range: Optional[float] = None
    v: float = 0.0
    omega: float = 0.0
    cmd_v: float = 0.0
    cmd_omega: float = 0.0
    mode: str = "idle"
    goal_request: Optional[GoalRequest] = None
    paused: bool = False
    estop: bool = False
    field_violation: bool = False
    stop_reasons: tuple[str, ...] = ()
    events: tuple[CoreEvent, ...] = ()  # the core's events of this tick, matched on their kind

    @property
    def standstill(self) -> bool:
        return (abs(self.v) < MEASURED_V and abs(self.omega) < MEASURED_W
                and abs(self.cmd_v) < STANDSTILL_V and abs(self.cmd_omega) < STANDSTILL_W)


@dataclass(frozen=True)
class RouteCheck:
    """Base segments to plan before an order is accepted: ``segments`` = ((x0, y0), (x1, y1),
    node_id) in the map frame (m). The shell answers with :meth:`Vda5050Machine.route_checked`."""

    check_id: int
    segments: tuple[tuple[tuple[float, float], tuple[float, float], str], ...]


@dataclass
class _Goal:
    node: Node
    request: GoalRequest
    accepted: bool = False
    retry_at: Optional[float] = None


@dataclass
class _PendingOrder:
    order: Order
    is_update: bool
    check: RouteCheck


# Safety stop reasons reported as vehicle errors (WARNING: they clear by themselves).
_VEHICLE_ERRORS = {
    "drive_fault": ("driveFault", "a wheel drive reports a fault or does not answer"),
    "lidar_link_lost": ("laserScannerLinkLost", "the LiDAR connection is lost"),
    "stale_scan": ("laserScannerStale", "no recent LiDAR scan"),
    "no_scan": ("laserScannerStale", "no LiDAR scan yet"),
    "stale_odometry": ("odometryStale", "no recent wheel feedback"),
    "no_odometry": ("odometryStale", "no wheel feedback yet"),
    "localization_lost": ("localizationLost", "the localizer lost its position on the map"),
    "overrun_streak": ("controlLoopOverrun", "the control loop missed its deadline repeatedly"),
}


class Vda5050Machine:
    """See the module docstring. Feed it with :meth:`receive` (raw payloads), :meth:`tick` (one
    per control tick) and :meth:`route_checked`; collect :meth:`take_commands`,
    :meth:`take_route_checks` and :meth:`take_outbox`."""

    def __init__(self, settings: MachineSettings, map_check: MapCheck):
        self.s = settings
        self.map = map_check
        self.order_id = ""
        self.order_update_id = 0
        self.last_node_id = ""
        self.last_node_sequence_id = 0
        self._last_node_position: Optional[tuple[float, float]] = None
        self.nodes: list[Node] = []  # still to traverse, base then horizon
        self.edges: list[Edge] = []
        self.canceled = False
        self.actions: dict[str, ActionState] = {}
        self.errors: list[VehicleError] = []
        self.information: list[Info] = []
        self._goal: Optional[_Goal] = None
        self._inbox: deque[tuple[str, bytes]] = deque()
        self._pending: Optional[_PendingOrder] = None
        self._next_check = 0
        self._commands: list[CoreCommand] = []
        self._checks: list[RouteCheck] = []
        self._view = VehicleView(now=0.0)
        self._state_due = True
        self._factsheet_due = False
        self._last_state_at = -math.inf
        self._next_vis = -math.inf
        self._driving = False
        self._paused = False
        self._new_base = False
        self._pose_set_pending: list[str] = []  # initPosition action ids waiting for the core
        self._cancel_running: list[str] = []
        self._cause_since: dict[str, float] = {}
        self._cause_seen: dict[str, float] = {}
        self._pause_running: list[str] = []
        self._resume_running: list[str] = []
        self.stats = {"orders": 0, "accepted": 0, "rejected": 0, "instant_actions": 0, "states": 0}

    # ================================================================== inputs
    def receive(self, topic: str, payload: bytes) -> None:
        """A message from the master: ``topic`` is the last topic level ("order" or
        "instantActions"). Handled in arrival order; while an order waits for its route check,
        later messages wait too."""
        self._inbox.append((topic, bytes(payload)))
        self._drain()

    def route_checked(self, check_id: int, failures: tuple[tuple[str, str], ...]) -> None:
        """The shell's answer to a :class:`RouteCheck`: ``failures`` = ((node_id, reason), ...) of
        segments that could not be planned (empty: every segment has a route)."""
        p = self._pending
        if p is None or p.check.check_id != check_id:
            return
        self._pending = None
        if failures:
            node_id, reason = failures[0]
            self._reject(p.order, "noRouteError", f"no route to node {node_id!r}: {reason}",
                         extra=(ErrorRef("nodeId", node_id),))
        elif p.is_update:
            self._accept_update(p.order)
        else:
            self._accept_new(p.order)
        self._drain()

    def tick(self, view: VehicleView) -> None:
        """The outcome of one control tick; advances the order and the actions."""
        self._view = view
        self._progress_actions(view)
        self._watch_goal(view)
        if self._goal is None:
            self._dispatch(view)
        self._vehicle_errors(view)
        driving = not view.standstill
        if driving != self._driving:
            self._driving = driving
            self._state_due = True
        if view.paused != self._paused:
            self._paused = view.paused
            self._state_due = True
        nbr = self._base_request(view)
        if nbr != self._new_base:
            self._new_base = nbr
            self._state_due = True

    # ================================================================== outputs
    def take_commands(self) -> tuple[CoreCommand, ...]:
        out = tuple(self._commands)
        self._commands.clear()
        return out

    def take_route_checks(self) -> list[RouteCheck]:
        out = self._checks
        self._checks = []
        return out

    def take_outbox(self, now: float) -> list[tuple[str, object]]:
        """What to publish now: ("state", StateSnapshot), ("visualization", VisualizationSnapshot),
        ("factsheet", None). State: on every event and at least every ``state_period``."""
        out: list[tuple[str, object]] = []
        if self._state_due or now - self._last_state_at >= self.s.state_period:
            self._state_due = False
            self._last_state_at = now
            self.stats["states"] += 1
            out.append(("state", self.snapshot()))
        vp = self.s.visualization_period
        if vp > 0 and now >= self._next_vis - 1e-9:
            # On a grid of vp from the first one, so the rate holds when ticks do not divide vp.
            self._next_vis = self._next_vis + vp if now - self._next_vis < vp else now + vp
            out.append(("visualization", VisualizationSnapshot(self._position(), self._velocity())))
        if self._factsheet_due:
            self._factsheet_due = False
            out.append(("factsheet", None))
        return out

    def request_state(self) -> None:
        """Publish a state at the next :meth:`take_outbox` (e.g. after a reconnect)."""
        self._state_due = True

    def snapshot(self) -> StateSnapshot:
        v = self._view
        base_nodes = tuple(NodeStateValue(n.node_id, n.sequence_id, n.released, n.position, n.description)
                           for n in self.nodes)
        edge_states = tuple(EdgeStateValue(e.edge_id, e.sequence_id, e.released, e.description) for e in self.edges)
        return StateSnapshot(
            order_id=self.order_id, order_update_id=self.order_update_id, last_node_id=self.last_node_id,
            last_node_sequence_id=self.last_node_sequence_id, node_states=base_nodes, edge_states=edge_states,
            driving=self._driving, paused=v.paused, new_base_request=self._new_base, position=self._position(),
            velocity=self._velocity(), action_states=tuple(self.actions.values()), errors=tuple(self.errors),
            information=tuple(self.information), e_stop="REMOTE" if v.estop else "NONE",
            field_violation=bool(v.field_violation), operating_mode=self.s.operating_mode,
            battery_charge=self.s.battery_charge, battery_voltage=self.s.battery_voltage, charging=False,
            maps=((self.s.map_id, self.s.map_version, "ENABLED"),))

    @property
    def executing(self) -> bool:
        """§6.6.2 step 3: nodeStates not empty, or an action neither FINISHED nor FAILED."""
        return bool(self.nodes) or any(not a.status.final for a in self.actions.values())

    # ================================================================== messages
    def _drain(self) -> None:
        while self._inbox and self._pending is None:
            topic, payload = self._inbox.popleft()
            if topic == ORDER:
                self._on_order(payload)
            elif topic == INSTANT_TOPIC:
                self._on_instant(payload)

    def _on_order(self, payload: bytes) -> None:
        self.stats["orders"] += 1
        self._state_due = True  # receiving an order is an event, whatever becomes of it
        try:
            order = parse_order(payload)
        except MessageError as exc:
            refs = [ErrorRef("topic", ORDER)]
            if exc.header_id is not None:
                refs.append(ErrorRef("headerId", str(exc.header_id)))
            if exc.order_id is not None:
                refs.append(ErrorRef("orderId", exc.order_id))
            if exc.order_update_id is not None:
                refs.append(ErrorRef("orderUpdateId", str(exc.order_update_id)))
            if exc.field:
                refs.append(ErrorRef("field", exc.field))
            self.stats["rejected"] += 1
            self._add_error(VehicleError("validationError", "WARNING", f"order refused: {exc}", tuple(refs),
                                         "fix the message; the running order goes on"))
            return
        if order.order_id != self.order_id:
            self._on_new_order(order)
        else:
            self._on_update(order)

    def _refs(self, order: Order) -> list[ErrorRef]:
        return [ErrorRef("topic", ORDER), ErrorRef("headerId", str(order.header.header_id)),
                ErrorRef("orderId", order.order_id), ErrorRef("orderUpdateId", str(order.order_update_id))]

    def _reject(self, order: Order, error_type: str, description: str, extra: tuple[ErrorRef, ...] = (),
                hint: Optional[str] = None) -> None:
        self.stats["rejected"] += 1
        self._add_error(VehicleError(error_type, "WARNING", description, tuple(self._refs(order)) + tuple(extra),
                                     hint or "the running order goes on unchanged"))

    def _on_new_order(self, order: Order) -> None:
        if self.executing:
            why = f"{len(self.nodes)} node(s) left" if self.nodes else "actions still running"
            self._reject(order, "orderError",
                         f"new order {order.order_id!r} refused: the vehicle still executes order {self.order_id!r} ({why})",
                         hint="cancel the running order (instant action cancelOrder) or send an update of it")
            return
        if not self._check_content(order, skip_first=False):
            return
        first = order.nodes[0]
        pose = self._view.pose
        if pose is None:
            self._reject(order, "noRouteError", "the vehicle's position is not initialized",
                         extra=(ErrorRef("nodeId", first.node_id),), hint="send initPosition first")
            return
        p = first.position
        assert p is not None  # the first node is released, and _check_content requires its position
        dev = self._dev_xy(p.allowed_deviation_xy)
        dist = math.hypot(p.x - pose.x, p.y - pose.y)
        if dist > dev:
            self._reject(order, "noRouteError",
                         f"the first node {first.node_id!r} ({p.x:g}, {p.y:g}) is {dist:.2f} m from the vehicle "
                         f"({pose.x:.2f}, {pose.y:.2f}), beyond its deviation range {dev:g} m",
                         extra=(ErrorRef("nodeId", first.node_id),),
                         hint="start a new order at the vehicle's position or with a larger allowedDeviationXY")
            return
        self._start_route_check(order, [n for n in order.nodes if n.released], is_update=False)

    def _on_update(self, order: Order) -> None:
        if order.order_update_id < self.order_update_id:
            self._reject(order, "orderUpdateError",
                         f"order update {order.order_update_id} of {order.order_id!r} is older than the current "
                         f"orderUpdateId {self.order_update_id}")
            return
        if order.order_update_id == self.order_update_id:
            return  # §6.6.4.3: the same update twice is ignored
        first = order.nodes[0]
        if self.nodes:  # step 7: still running or waiting at the decision point
            base = [n for n in self.nodes if n.released]
            if base:
                dp_id, dp_seq = base[-1].node_id, base[-1].sequence_id
            else:
                dp_id, dp_seq = self.last_node_id, self.last_node_sequence_id
            what = "the decision point (last base node)"
        else:  # step 8: the previous order is done
            dp_id, dp_seq = self.last_node_id, self.last_node_sequence_id
            what = "lastNodeId/lastNodeSequenceId"
        if (first.node_id, first.sequence_id) != (dp_id, dp_seq):
            self._reject(order, "orderUpdateError",
                         f"order update {order.order_update_id} starts at node {first.node_id!r} sequenceId "
                         f"{first.sequence_id}, not at {what} {dp_id!r} sequenceId {dp_seq}",
                         extra=(ErrorRef("nodeId", first.node_id),))
            return
        if not self._check_content(order, skip_first=True):
            return
        stitch = self._stitch_node(first)
        base = [stitch] + [n for n in order.nodes[1:] if n.released]
        self._start_route_check(order, base, is_update=True)

    def _stitch_node(self, first: Node) -> Node:
        """The stitching node as this vehicle knows it (§6.6.2: its first version counts)."""
        for n in self.nodes:
            if (n.node_id, n.sequence_id) == (first.node_id, first.sequence_id):
                return n
        if self._last_node_position is not None and first.position is not None:
            x, y = self._last_node_position
            return Node(first.node_id, first.sequence_id, True, NodePosition(x, y, first.position.map_id), ())
        return first

    def _check_content(self, order: Order, skip_first: bool) -> bool:
        """orderError / noRouteError for what the vehicle cannot do; True when all is usable.
        ``skip_first``: an update's stitching node (this vehicle keeps its first version)."""
        if len(order.nodes) > self.s.max_nodes:
            self._reject(order, "orderError", f"{len(order.nodes)} nodes exceed this vehicle's limit of {self.s.max_nodes}")
            return False
        for k, e in enumerate(order.edges):
            where = f"edges[{k}]"
            bad = None
            if e.has_trajectory:
                bad = ("trajectory", "this vehicle plans its own path and cannot follow a NURBS trajectory")
            elif e.has_corridor:
                bad = ("corridor", "this vehicle cannot keep to a corridor")
            elif e.orientation is not None and not (e.orientation == 0.0 and e.orientation_type in (None, "TANGENTIAL")):
                # TANGENTIAL 0 (forwards along the edge) is how this vehicle drives anyway.
                bad = ("orientation", "this vehicle drives forwards along its path and cannot hold another "
                       "orientation on an edge (only TANGENTIAL 0.0)")
            elif e.rotation_allowed is False:
                bad = ("rotationAllowed", "this vehicle may rotate on any edge (it turns to follow its path)")
            elif e.max_height is not None and e.max_height < self.s.height_max:
                bad = ("maxHeight", f"the vehicle is {self.s.height_max:g} m high, above the edge's maxHeight {e.max_height:g} m")
            elif e.max_speed is not None and not e.max_speed > 0.0:
                bad = ("maxSpeed", f"maxSpeed must be > 0 m/s, got {e.max_speed:g}")
            if bad is not None:
                self._reject(order, "orderError", f"{where}.{bad[0]} cannot be used: {bad[1]}",
                             extra=(ErrorRef("edgeId", e.edge_id), ErrorRef("field", f"{where}.{bad[0]}")))
                return False
        for k, n in enumerate(order.nodes):
            if skip_first and k == 0:
                continue
            where = f"nodes[{k}]"
            p = n.position
            if p is None:
                if n.released:
                    self._reject(order, "orderError", f"{where}.nodePosition is required by this vehicle (free navigation)",
                                 extra=(ErrorRef("nodeId", n.node_id), ErrorRef("field", f"{where}.nodePosition")))
                    return False
                continue
            if p.map_id != self.s.map_id:
                self._reject(order, "orderError",
                             f"{where}.nodePosition.mapId {p.map_id!r} is not a map on this vehicle (it has {self.s.map_id!r})",
                             extra=(ErrorRef("nodeId", n.node_id), ErrorRef("mapId", p.map_id)),
                             hint="send nodes on the vehicle's map, or enable the map first")
                return False
        for k, n in enumerate(order.nodes):
            p = n.position
            if p is None or not n.released or (skip_first and k == 0):
                continue
            why = self.map.check(p.x, p.y)
            if why is not None:
                self._reject(order, "noRouteError", f"node {n.node_id!r}: {why}", extra=(ErrorRef("nodeId", n.node_id),))
                return False
        return True

    def _start_route_check(self, order: Order, base: list[Node], is_update: bool) -> None:
        segs = []
        for a, b in zip(base, base[1:]):
            if a.position is None or b.position is None:
                continue
            segs.append(((a.position.x, a.position.y), (b.position.x, b.position.y), b.node_id))
        self._next_check += 1
        check = RouteCheck(self._next_check, tuple(segs))
        if not segs:
            self._pending = None
            if is_update:
                self._accept_update(order)
            else:
                self._accept_new(order)
            return
        self._pending = _PendingOrder(order, is_update, check)
        self._checks.append(check)

    # ------------------------------------------------------------------ acceptance
    def _accept_new(self, order: Order) -> None:
        self.stats["accepted"] += 1
        self.order_id = order.order_id
        self.order_update_id = order.order_update_id
        self.canceled = False
        # Action states, except those of instant actions still going on, are removed (§6.10.6).
        self.actions = {k: a for k, a in self.actions.items() if a.scope == INSTANT and not a.status.final}
        self._clear_errors("order")
        self._clear_errors("route")
        self.nodes = list(order.nodes)
        self.edges = list(order.edges)
        self._add_order_actions(order.nodes, order.edges)
        self._goal = None
        self._state_due = True
        first = self.nodes[0]
        if self._node_satisfied(first, self._view.pose):
            self._traverse(first)
        else:
            self._send_goal(first, None)

    def _accept_update(self, order: Order) -> None:
        self.stats["accepted"] += 1
        self.order_update_id = order.order_update_id
        self.canceled = False  # an update after a cancel (step 8) makes it an order again
        self._clear_errors("order")
        # The horizon goes; the stitching node stays as first received; the rest is appended.
        keep_nodes = [n for n in self.nodes if n.released]
        keep_edges = [e for e in self.edges if e.released]
        dropped_seq = {n.sequence_id for n in self.nodes if not n.released} | {e.sequence_id for e in self.edges if not e.released}
        self.actions = {k: a for k, a in self.actions.items()
                        if not (a.scope != INSTANT and a.owner_sequence_id in dropped_seq and a.status == ActionStatus.WAITING)}
        new_nodes = list(order.nodes[1:])
        self.nodes = keep_nodes + new_nodes
        self.edges = keep_edges + list(order.edges)
        self._add_order_actions(new_nodes, order.edges)
        self._state_due = True

    def _add_order_actions(self, nodes, edges) -> None:
        for n in nodes:
            for a in n.actions:
                if a.action_id not in self.actions:
                    self.actions[a.action_id] = ActionState(a, NODE, owner_sequence_id=n.sequence_id)
        for e in edges:
            for a in e.actions:
                if a.action_id not in self.actions:
                    self.actions[a.action_id] = ActionState(a, EDGE, owner_sequence_id=e.sequence_id)

    # ------------------------------------------------------------------ instant actions
    def _on_instant(self, payload: bytes) -> None:
        try:
            msg: InstantActions = parse_instant_actions(payload)
        except MessageError as exc:
            refs = [ErrorRef("topic", INSTANT_TOPIC)]
            if exc.header_id is not None:
                refs.append(ErrorRef("headerId", str(exc.header_id)))
            if exc.field:
                refs.append(ErrorRef("field", exc.field))
            self._add_error(VehicleError("validationError", "WARNING", f"instantActions refused: {exc}", tuple(refs),
                                         "fix the message; no action of it was run"))
            self._state_due = True
            return
        for a in msg.actions:
            if a.action_id in self.actions:
                continue  # a resent action: it already has its state
            self.stats["instant_actions"] += 1
            self.actions[a.action_id] = ActionState(a, INSTANT)
            self._run_instant(a, msg.header.header_id)
        self._state_due = True

    def _set(self, action_id: str, status: ActionStatus, result: Optional[str] = None) -> None:
        a = self.actions.get(action_id)
        if a is None or a.status == status:
            return
        self.actions[action_id] = a.to(status, result)
        self._state_due = True

    def _run_instant(self, a: Action, header_id: int) -> None:
        t = a.action_type
        if t == "cancelOrder":
            self._cancel(a)
        elif t == "startPause":
            if self._view.paused and self._view.standstill:
                self._set(a.action_id, ActionStatus.FINISHED, "the vehicle was already paused")
            else:
                self._commands.append(Pause())
                self._set(a.action_id, ActionStatus.RUNNING)
                self._pause_running.append(a.action_id)
        elif t == "stopPause":
            if self._view.paused or self._pause_running:
                self._commands.append(Resume())
                for aid in self._pause_running:  # a pause overtaken by its counter action
                    self._set(aid, ActionStatus.FAILED, "cancelled by stopPause before the vehicle stood still")
                self._pause_running.clear()
                self._set(a.action_id, ActionStatus.RUNNING)
                self._resume_running.append(a.action_id)
            else:
                self._set(a.action_id, ActionStatus.FINISHED, "the vehicle was not paused")
        elif t == "initPosition":
            if self.nodes:
                self._set(a.action_id, ActionStatus.FAILED,
                          f"initPosition refused while order {self.order_id!r} is executed (cancel it first)")
            else:
                self._init_position(a)
        elif t == "stateRequest":
            self._set(a.action_id, ActionStatus.FINISHED, "state sent")
        elif t == "factsheetRequest":
            self._factsheet_due = True
            self._set(a.action_id, ActionStatus.FINISHED, "factsheet sent")
        else:
            self._set(a.action_id, ActionStatus.FAILED,
                      f"actionType {t!r} is not supported by this vehicle (instant actions: {', '.join(INSTANT_ACTIONS)})")

    def _init_position(self, a: Action) -> None:
        params = {}
        for key in ("x", "y", "theta"):
            v = a.parameter(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                self._set(a.action_id, ActionStatus.FAILED, f"initPosition needs a number parameter {key!r}, got {v!r}")
                return
            params[key] = float(v)
        map_id = a.parameter("mapId")
        if map_id is not None and map_id != self.s.map_id:
            self._set(a.action_id, ActionStatus.FAILED,
                      f"initPosition mapId {map_id!r} is not a map on this vehicle (it has {self.s.map_id!r})")
            return
        if not self.map.inside(params["x"], params["y"]):
            self._set(a.action_id, ActionStatus.FAILED, f"initPosition ({params['x']:g}, {params['y']:g}) is outside the map")
            return
        last = a.parameter("lastNodeId")
        if last is not None and not isinstance(last, str):
            self._set(a.action_id, ActionStatus.FAILED, f"initPosition lastNodeId must be a string, got {last!r}")
            return
        self._commands.append(SetPose(Pose2D(params["x"], params["y"], _wrap(params["theta"])), self.s.initial_pose_rough))
        if last is not None:
            self.last_node_id = last
            self.last_node_sequence_id = 0
            self._last_node_position = (params["x"], params["y"])
        self._set(a.action_id, ActionStatus.RUNNING)
        self._pose_set_pending.append(a.action_id)

    def _cancel(self, a: Action) -> None:
        order_actions_open = any(s.scope != INSTANT and not s.status.final for s in self.actions.values())
        if self.canceled or not (self.nodes or order_actions_open):
            self._set(a.action_id, ActionStatus.FAILED, "there is no order to cancel")
            self._add_error(VehicleError("noOrderToCancel", "WARNING",
                                         "cancelOrder received but the vehicle has no order (or it was cancelled)",
                                         (ErrorRef("topic", INSTANT_TOPIC), ErrorRef("actionId", a.action_id))))
            return
        self._commands.append(CancelGoal())
        self._goal = None
        for aid, s in list(self.actions.items()):
            if s.scope != INSTANT and not s.status.final:
                self._set(aid, ActionStatus.FAILED, "cancelled by cancelOrder")
        for aid in self._pose_set_pending:
            if self.actions.get(aid) and self.actions[aid].scope == NODE:
                self._set(aid, ActionStatus.FAILED, "cancelled by cancelOrder")
        self.nodes.clear()
        self.edges.clear()
        self.canceled = True
        self._clear_errors("route")
        self._set(a.action_id, ActionStatus.RUNNING)
        self._cancel_running.append(a.action_id)

    def _progress_actions(self, v: VehicleView) -> None:
        if self._pause_running and v.paused and v.standstill:
            for aid in self._pause_running:
                self._set(aid, ActionStatus.FINISHED, "paused: the vehicle stands still")
            self._pause_running.clear()
        if self._resume_running and not v.paused:
            for aid in self._resume_running:
                self._set(aid, ActionStatus.FINISHED, "pause ended")
            self._resume_running.clear()
        if self._cancel_running and v.standstill:
            for aid in self._cancel_running:
                self._set(aid, ActionStatus.FINISHED, "order cancelled; the vehicle stands still")
            self._cancel_running.clear()
        if self._pose_set_pending and any(e.kind is CoreEventKind.POSE_SET for e in v.events):
            for aid in self._pose_set_pending:
                self._set(aid, ActionStatus.FINISHED, "pose reset")
            self._pose_set_pending.clear()

    # ------------------------------------------------------------------ driving the base
    def _dev_xy(self, dev: Optional[float]) -> float:
        return dev if dev is not None and dev > 0.0 else self.s.default_deviation_xy

    def _node_satisfied(self, node: Node, pose: Optional[Pose2D]) -> bool:
        p = node.position
        if p is None or pose is None:
            return p is None
        if math.hypot(p.x - pose.x, p.y - pose.y) > self._dev_xy(p.allowed_deviation_xy):
            return False
        if p.theta is not None:
            tol = p.allowed_deviation_theta
            tol = abs(tol) if tol is not None and tol != 0.0 else self.s.default_deviation_theta
            if abs(_wrap(p.theta - pose.theta)) > max(tol, self.s.min_deviation_theta):
                return False
        return True

    def _blocked(self) -> bool:
        """A SOFT or HARD action still going on: the vehicle shall not drive (§6.12)."""
        return any(s.status in (ActionStatus.INITIALIZING, ActionStatus.RUNNING) and s.action.blocking_type != "NONE"
                   and s.action.action_type not in ("startPause", "stopPause", "cancelOrder")
                   for s in self.actions.values())

    def _dispatch(self, view: VehicleView) -> None:
        if not self.nodes or self._blocked():
            return
        nxt = self.nodes[0]
        if not nxt.released:
            return  # the decision point is reached: wait for an update, never enter the horizon
        edge = self.edges[0] if self.edges and self.edges[0].end_node_id == nxt.node_id else None
        self._send_goal(nxt, edge)

    def _send_goal(self, node: Node, edge: Optional[Edge]) -> None:
        p = node.position
        if p is None:  # a node without position (never in a base this vehicle accepts)
            self._traverse(node)
            return
        tol = p.allowed_deviation_xy
        tol = None if tol is None or tol <= 0.0 or tol >= self.s.planner_tolerance else max(tol, self.s.min_deviation_xy)
        theta_tol = None
        if p.theta is not None:
            t = p.allowed_deviation_theta
            theta_tol = max(abs(t) if t is not None and t != 0.0 else self.s.default_deviation_theta,
                            self.s.min_deviation_theta)
        req = GoalRequest(float(p.x), float(p.y), "vda5050", theta=None if p.theta is None else float(p.theta),
                          tolerance=tol, theta_tolerance=theta_tol,
                          max_speed=None if edge is None else edge.max_speed,
                          max_omega=None if edge is None else edge.max_rotation_speed)
        self._goal = _Goal(node, req)
        self._commands.append(req)

    def _watch_goal(self, v: VehicleView) -> None:
        g = self._goal
        if g is None:
            return
        if v.goal_request is g.request:
            if not g.accepted:
                g.accepted = True
                if self._clear_errors("route"):
                    self._state_due = True
        arrived = v.goal_request is g.request and v.mode == "arrived"
        if g.accepted and v.goal_request is not g.request:
            # The core dropped our goal: its plan failed (or someone else gave it another one).
            if g.retry_at is None:
                reason = next((e.partition(": ")[2] for e in v.events if e.kind is CoreEventKind.GOAL_REJECTED),
                              "the planner found no path")
                self._add_error(VehicleError("noRouteError", "WARNING",
                                             f"no route to node {g.node.node_id!r}: {reason}; retrying every "
                                             f"{self.s.route_retry:g} s",
                                             (ErrorRef("nodeId", g.node.node_id), ErrorRef("orderId", self.order_id)),
                                             "clear the way or cancel the order", kind="route"))
                g.retry_at = v.now + self.s.route_retry
            elif v.now >= g.retry_at:
                g.accepted = False
                g.retry_at = None
                self._commands.append(g.request)
            return
        if arrived or (v.goal_request is g.request and self._node_satisfied(g.node, v.pose)):
            self._goal = None
            self._traverse(g.node)

    def _traverse(self, node: Node) -> None:
        """§6.10.2: the node is passed: remove it (and the edge to it), trigger its actions and
        those of the edge entered next."""
        if self.nodes and self.nodes[0] is node:
            self.nodes.pop(0)
        if self.edges and self.edges[0].end_node_id == node.node_id and self.edges[0].sequence_id < node.sequence_id:
            self.edges.pop(0)
        self.last_node_id = node.node_id
        self.last_node_sequence_id = node.sequence_id
        if node.position is not None:
            self._last_node_position = (node.position.x, node.position.y)
        self._state_due = True
        for a in node.actions:
            self._trigger(a, NODE)
        if self.edges and self.edges[0].released and self.edges[0].start_node_id == node.node_id:
            for a in self.edges[0].actions:
                self._trigger(a, EDGE)

    def _trigger(self, a: Action, scope: str) -> None:
        s = self.actions.get(a.action_id)
        if s is None or s.status != ActionStatus.WAITING:
            return
        if scope == NODE and a.action_type == "initPosition":
            self._init_position(a)
            return
        if a.action_type in INSTANT_ACTIONS:
            why = f"actionType {a.action_type!r} is an instant action here, not usable on {'a node' if scope == NODE else 'an edge'}"
        else:
            supported = ", ".join(NODE_ACTIONS) if scope == NODE else "none"
            why = f"actionType {a.action_type!r} is not supported by this vehicle ({scope.lower()} actions: {supported})"
        self._set(a.action_id, ActionStatus.FAILED, why)

    def _base_request(self, v: VehicleView) -> bool:
        """newBaseRequest: heading for (or standing at) the decision point with a horizon left."""
        if not any(not n.released for n in self.nodes):
            return False
        base = [n for n in self.nodes if n.released]
        if not base:
            return True
        if len(base) > 1 or v.pose is None or base[0].position is None:
            return False
        p = base[0].position
        return math.hypot(p.x - v.pose.x, p.y - v.pose.y) <= self.s.new_base_distance

    # ------------------------------------------------------------------ errors, position
    def _add_error(self, err: VehicleError) -> None:
        self.errors.append(err)
        del self.errors[:-32]  # a flood of bad messages must not grow the state without bound
        self._state_due = True

    def _clear_errors(self, kind: str) -> bool:
        before = len(self.errors)
        self.errors = [e for e in self.errors if e.kind != kind]
        return len(self.errors) != before

    def _vehicle_errors(self, v: VehicleView) -> None:
        # A cause is reported once it has lasted ERROR_ONSET s and kept until it has been gone
        # ERROR_RELEASE s: a stale scan on one tick must not flood the master with states.
        for r in v.stop_reasons:
            self._cause_since.setdefault(r, v.now)
            self._cause_seen[r] = v.now
        for r in list(self._cause_since):
            if r not in v.stop_reasons and v.now - self._cause_seen[r] >= ERROR_RELEASE:
                del self._cause_since[r]
                del self._cause_seen[r]
        active = tuple(r for r, since in self._cause_since.items()
                       if v.now - since >= ERROR_ONSET or r in ("estop", "drive_fault"))
        want = []
        seen = set()
        for r in active:
            spec = _VEHICLE_ERRORS.get(r)
            if spec is not None and spec[0] not in seen:
                seen.add(spec[0])
                want.append(VehicleError(spec[0], "WARNING", spec[1], (), "the vehicle stops until it clears", kind="vehicle"))
        have = [e for e in self.errors if e.kind == "vehicle"]
        if have != want:
            self.errors = [e for e in self.errors if e.kind != "vehicle"] + want
            self._state_due = True
        info = [Info("safetyStop", "INFO", f"the safety supervisor holds the wheels: {', '.join(active)}")] \
            if active else []
        if info != self.information:
            self.information = info
            self._state_due = True

    def _position(self) -> Optional[Position]:
        v = self._view
        if v.pose is None:
            return None
        score = v.localization_score
        if score is not None:
            score = min(1.0, max(0.0, float(score)))
        return Position(float(v.pose.x), float(v.pose.y), _wrap(float(v.pose.theta)), self.s.map_id, True, score,
                        v.deviation_range)

    def _velocity(self) -> Optional[tuple[float, float]]:
        v = self._view
        return None if v.pose is None else (float(v.v), float(v.omega))
