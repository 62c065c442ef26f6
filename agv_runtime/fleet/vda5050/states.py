"""Immutable pieces of the VDA 5050 vehicle state: what the machine hands to the message builders.

The order machine (:mod:`agv_runtime.fleet.vda5050.machine`) keeps these frozen values in its
lists; a :class:`StateSnapshot` is a tuple-of-values copy of them taken on the control loop and
turned into the ``state`` JSON on the publisher thread (:mod:`agv_runtime.fleet.vda5050.builders`).
Units: metres, radians, m/s, rad/s; map frame.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Optional

from agv_runtime.fleet.vda5050.messages import Action, NodePosition


class ActionStatus(str, enum.Enum):
    WAITING = "WAITING"
    INITIALIZING = "INITIALIZING"
    RUNNING = "RUNNING"
    FINISHED = "FINISHED"
    FAILED = "FAILED"

    @property
    def final(self) -> bool:
        return self in (ActionStatus.FINISHED, ActionStatus.FAILED)


# Allowed transitions (§6.11, Figure 16, without PAUSED which the 2.1.0 state schema lacks).
TRANSITIONS = {
    ActionStatus.WAITING: {ActionStatus.INITIALIZING, ActionStatus.RUNNING, ActionStatus.FINISHED, ActionStatus.FAILED},
    ActionStatus.INITIALIZING: {ActionStatus.RUNNING, ActionStatus.FINISHED, ActionStatus.FAILED},
    ActionStatus.RUNNING: {ActionStatus.FINISHED, ActionStatus.FAILED},
    ActionStatus.FINISHED: set(),
    ActionStatus.FAILED: set(),
}

INSTANT, NODE, EDGE = "INSTANT", "NODE", "EDGE"


@dataclass(frozen=True)
class ActionState:
    """One entry of ``actionStates``: the action, where it came from and its status."""

    action: Action
    scope: str  # INSTANT, NODE or EDGE
    status: ActionStatus = ActionStatus.WAITING
    result: Optional[str] = None
    owner_sequence_id: Optional[int] = None  # the node/edge it belongs to (None: instant)

    def to(self, status: ActionStatus, result: Optional[str] = None) -> ActionState:
        if status not in TRANSITIONS[self.status] and status != self.status:
            raise ValueError(f"action {self.action.action_id}: {self.status.value} -> {status.value} is not allowed")
        return ActionState(self.action, self.scope, status, result if result is not None else self.result,
                           self.owner_sequence_id)


@dataclass(frozen=True)
class ErrorRef:
    key: str
    value: str


@dataclass(frozen=True)
class VehicleError:
    """An entry of ``errors``; ``kind`` decides when it goes away: "order" (until an order is
    accepted), "route" (until the node's goal is planned), "vehicle" (while the cause lasts)."""

    error_type: str
    level: str  # WARNING or FATAL
    description: str
    references: tuple[ErrorRef, ...] = ()
    hint: Optional[str] = None
    kind: str = "order"


@dataclass(frozen=True)
class Info:
    info_type: str
    level: str  # INFO or DEBUG
    description: str
    references: tuple[ErrorRef, ...] = ()


@dataclass(frozen=True)
class NodeStateValue:
    node_id: str
    sequence_id: int
    released: bool
    position: Optional[NodePosition] = None
    description: Optional[str] = None


@dataclass(frozen=True)
class EdgeStateValue:
    edge_id: str
    sequence_id: int
    released: bool
    description: Optional[str] = None


@dataclass(frozen=True)
class Position:
    """``agvPosition``: map-frame pose, whether it is initialised, the localization score."""

    x: float
    y: float
    theta: float
    map_id: str
    initialized: bool
    score: Optional[float] = None
    deviation_range: Optional[float] = None


@dataclass(frozen=True)
class StateSnapshot:
    """Everything of one ``state`` message except the header."""

    order_id: str
    order_update_id: int
    last_node_id: str
    last_node_sequence_id: int
    node_states: tuple[NodeStateValue, ...]
    edge_states: tuple[EdgeStateValue, ...]
    driving: bool
    paused: bool
    new_base_request: bool
    position: Optional[Position]
    velocity: Optional[tuple[float, float]]  # (vx m/s, omega rad/s) in the vehicle frame
    action_states: tuple[ActionState, ...]
    errors: tuple[VehicleError, ...]
    information: tuple[Info, ...]
    e_stop: str  # AUTOACK, MANUAL, REMOTE, NONE
    field_violation: bool
    operating_mode: str
    battery_charge: float
    battery_voltage: Optional[float]
    charging: bool
    maps: tuple[tuple[str, str, str], ...]  # (mapId, mapVersion, mapStatus)
    distance_since_last_node: Optional[float] = None


@dataclass(frozen=True)
class VisualizationSnapshot:
    position: Optional[Position]
    velocity: Optional[tuple[float, float]]
