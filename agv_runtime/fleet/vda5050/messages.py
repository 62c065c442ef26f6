"""VDA 5050 2.1 messages the vehicle receives (order, instantActions): typed values and parsing.

:func:`parse_order` and :func:`parse_instant_actions` take the raw MQTT payload (bytes) and
return frozen dataclasses, or raise :class:`MessageError` whose ``field`` is the JSON path of the
first problem (``nodes[2].nodePosition.x``) and whose message says what was expected. They check
everything the 2.1.0 JSON Schemas check (types, required fields, enums, ranges) plus the order
rules of §6.6.1 (one edge between consecutive nodes, sequence ids in order, the base before the
horizon). Pure: no I/O, no clock.

Units as in the protocol: metres, radians, m/s; map frame of ``nodePosition.mapId``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Optional, overload

import orjson

UINT32_MAX = 2**32 - 1
# The 2.1.0 schemas bound angles by pi written with 11 decimals.
PI_BOUND = 3.14159265359
BLOCKING_TYPES = ("NONE", "SOFT", "HARD")


class MessageError(ValueError):
    """A received message that is not valid; ``field`` is the JSON path (may be "")."""

    def __init__(self, field: str, message: str, *, header_id: Optional[int] = None, order_id: Optional[str] = None,
                 order_update_id: Optional[int] = None):
        self.field = field
        self.detail = message
        self.header_id = header_id
        self.order_id = order_id
        self.order_update_id = order_update_id
        super().__init__(f"{field}: {message}" if field else message)


# ----------------------------------------------------------------------------- values
@dataclass(frozen=True)
class Header:
    header_id: int
    timestamp: str
    version: str
    manufacturer: str
    serial_number: str


@dataclass(frozen=True)
class ActionParameter:
    key: str
    value: Any


@dataclass(frozen=True)
class Action:
    action_type: str
    action_id: str
    blocking_type: str
    description: Optional[str] = None
    parameters: tuple[ActionParameter, ...] = ()

    def parameter(self, key: str, default: Any = None) -> Any:
        for p in self.parameters:
            if p.key == key:
                return p.value
        return default


@dataclass(frozen=True)
class NodePosition:
    """x, y (m) and optional theta (rad) on map ``map_id``; deviations (m, rad) when given."""

    x: float
    y: float
    map_id: str
    theta: Optional[float] = None
    allowed_deviation_xy: Optional[float] = None
    allowed_deviation_theta: Optional[float] = None
    map_description: Optional[str] = None


@dataclass(frozen=True)
class Node:
    node_id: str
    sequence_id: int
    released: bool
    position: Optional[NodePosition]
    actions: tuple[Action, ...] = ()
    description: Optional[str] = None


@dataclass(frozen=True)
class Edge:
    """An edge; ``unsupported`` lists the optional fields present that need a capability the
    caller decides on (trajectory, corridor, orientation, rotationAllowed=false, ...)."""

    edge_id: str
    sequence_id: int
    released: bool
    start_node_id: str
    end_node_id: str
    actions: tuple[Action, ...] = ()
    max_speed: Optional[float] = None
    max_rotation_speed: Optional[float] = None
    max_height: Optional[float] = None
    min_height: Optional[float] = None
    orientation: Optional[float] = None
    orientation_type: Optional[str] = None
    rotation_allowed: Optional[bool] = None
    has_trajectory: bool = False
    has_corridor: bool = False
    description: Optional[str] = None


@dataclass(frozen=True)
class Order:
    header: Header
    order_id: str
    order_update_id: int
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    zone_set_id: Optional[str] = None

    @property
    def base_nodes(self) -> tuple[Node, ...]:
        return tuple(n for n in self.nodes if n.released)

    @property
    def base_edges(self) -> tuple[Edge, ...]:
        return tuple(e for e in self.edges if e.released)


@dataclass(frozen=True)
class InstantActions:
    header: Header
    actions: tuple[Action, ...]


# ----------------------------------------------------------------------------- field readers
class _Reader:
    """Typed access to one JSON object with the path for messages."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, dict):
            raise MessageError(path, f"expected an object, got {_kind(data)}")
        self.d = data
        self.path = path

    def _p(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.d and self.d[key] is not None

    def _get(self, key: str, required: bool) -> Any:
        if key not in self.d:
            if required:
                raise MessageError(self._p(key), "required field is missing")
            return None
        return self.d[key]

    @overload
    def string(self, key: str, required: Literal[True] = True) -> str: ...
    @overload
    def string(self, key: str, required: bool) -> Optional[str]: ...
    def string(self, key: str, required: bool = True) -> Optional[str]:
        v = self._get(key, required)
        if v is None and not required:
            return None
        if not isinstance(v, str):
            raise MessageError(self._p(key), f"expected a string, got {_kind(v)}")
        return v

    @overload
    def boolean(self, key: str, required: Literal[True] = True) -> bool: ...
    @overload
    def boolean(self, key: str, required: bool) -> Optional[bool]: ...
    def boolean(self, key: str, required: bool = True) -> Optional[bool]:
        v = self._get(key, required)
        if v is None and not required:
            return None
        if not isinstance(v, bool):
            raise MessageError(self._p(key), f"expected true or false, got {_kind(v)}")
        return v

    @overload
    def integer(self, key: str, required: Literal[True] = True, lo: int = 0, hi: int = UINT32_MAX) -> int: ...
    @overload
    def integer(self, key: str, required: bool, lo: int = 0, hi: int = UINT32_MAX) -> Optional[int]: ...
    def integer(self, key: str, required: bool = True, lo: int = 0, hi: int = UINT32_MAX) -> Optional[int]:
        v = self._get(key, required)
        if v is None and not required:
            return None
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise MessageError(self._p(key), f"expected an integer, got {_kind(v)}")
        if not lo <= v <= hi:
            raise MessageError(self._p(key), f"expected an integer in [{lo}, {hi}], got {v}")
        return v

    @overload
    def number(self, key: str, required: Literal[True] = True, lo: float = -math.inf, hi: float = math.inf) -> float: ...
    @overload
    def number(self, key: str, required: bool, lo: float = -math.inf, hi: float = math.inf) -> Optional[float]: ...
    def number(self, key: str, required: bool = True, lo: float = -math.inf, hi: float = math.inf) -> Optional[float]:
        v = self._get(key, required)
        if v is None and not required:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MessageError(self._p(key), f"expected a number, got {_kind(v)}")
        v = float(v)
        if not math.isfinite(v):
            raise MessageError(self._p(key), "expected a finite number")
        if not lo <= v <= hi:
            raise MessageError(self._p(key), f"expected a number in [{lo:g}, {hi:g}], got {v:g}")
        return v

    @overload
    def array(self, key: str, required: Literal[True] = True) -> list[Any]: ...
    @overload
    def array(self, key: str, required: bool) -> Optional[list[Any]]: ...
    def array(self, key: str, required: bool = True) -> Optional[list[Any]]:
        v = self._get(key, required)
        if v is None and not required:
            return None
        if not isinstance(v, list):
            raise MessageError(self._p(key), f"expected an array, got {_kind(v)}")
        return v

    @overload
    def obj(self, key: str, required: Literal[True] = True) -> _Reader: ...
    @overload
    def obj(self, key: str, required: bool) -> Optional[_Reader]: ...
    def obj(self, key: str, required: bool = True) -> Optional[_Reader]:
        v = self._get(key, required)
        if v is None and not required:
            return None
        return _Reader(v, self._p(key))


def _kind(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, str):
        return f"the string {v[:40]!r}"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__


def decode_json(payload: bytes, topic: str) -> Any:
    """The JSON value of an MQTT payload; :class:`MessageError` (field "") when it is not JSON."""
    try:
        return orjson.loads(payload)
    except orjson.JSONDecodeError as exc:
        pos = getattr(exc, "pos", None)
        where = f" at byte {pos}" if pos is not None else ""
        raise MessageError("", f"{topic}: invalid JSON{where}: {exc.msg if hasattr(exc, 'msg') else exc}") from None


def _header(r: _Reader) -> Header:
    return Header(header_id=r.integer("headerId"), timestamp=r.string("timestamp"), version=r.string("version"),
                  manufacturer=r.string("manufacturer"), serial_number=r.string("serialNumber"))


def _action(r: _Reader) -> Action:
    blocking = r.string("blockingType")
    if blocking not in BLOCKING_TYPES:
        raise MessageError(r._p("blockingType"), f"expected one of NONE, SOFT, HARD, got {blocking!r}")
    params = []
    for k, raw in enumerate(r.array("actionParameters", required=False) or ()):
        pr = _Reader(raw, f"{r._p('actionParameters')}[{k}]")
        key = pr.string("key")
        if "value" not in pr.d:
            raise MessageError(pr._p("value"), "required field is missing")
        value = pr.d["value"]
        if value is None:
            raise MessageError(pr._p("value"), "expected an array, boolean, number, string or object, got null")
        params.append(ActionParameter(key, value))
    return Action(action_type=r.string("actionType"), action_id=r.string("actionId"), blocking_type=blocking,
                  description=r.string("actionDescription", required=False), parameters=tuple(params))


def _actions(r: _Reader, key: str = "actions", required: bool = True) -> tuple[Action, ...]:
    raw = r.array(key, required=required) or []
    return tuple(_action(_Reader(a, f"{r._p(key)}[{k}]")) for k, a in enumerate(raw))


def _position(r: _Reader) -> NodePosition:
    return NodePosition(
        x=r.number("x"), y=r.number("y"), map_id=r.string("mapId"),
        theta=r.number("theta", required=False, lo=-PI_BOUND, hi=PI_BOUND),
        allowed_deviation_xy=r.number("allowedDeviationXY", required=False, lo=0.0),
        allowed_deviation_theta=r.number("allowedDeviationTheta", required=False, lo=-PI_BOUND, hi=PI_BOUND),
        map_description=r.string("mapDescription", required=False))


def _node(r: _Reader) -> Node:
    pos = r.obj("nodePosition", required=False)
    return Node(node_id=r.string("nodeId"), sequence_id=r.integer("sequenceId"), released=r.boolean("released"),
                position=None if pos is None else _position(pos), actions=_actions(r),
                description=r.string("nodeDescription", required=False))


def _edge(r: _Reader) -> Edge:
    traj = r.obj("trajectory", required=False)
    if traj is not None:
        traj.integer("degree", lo=1)
        traj.array("knotVector")
        traj.array("controlPoints")
    cor = r.obj("corridor", required=False)
    if cor is not None:
        cor.number("leftWidth", lo=0.0)
        cor.number("rightWidth", lo=0.0)
        ref = cor.string("corridorRefPoint", required=False)
        if ref is not None and ref not in ("KINEMATICCENTER", "CONTOUR"):
            raise MessageError(cor._p("corridorRefPoint"), f"expected KINEMATICCENTER or CONTOUR, got {ref!r}")
    for key in ("direction", "orientationType", "edgeDescription"):
        r.string(key, required=False)
    r.number("length", required=False)
    return Edge(
        edge_id=r.string("edgeId"), sequence_id=r.integer("sequenceId"), released=r.boolean("released"),
        start_node_id=r.string("startNodeId"), end_node_id=r.string("endNodeId"), actions=_actions(r),
        max_speed=r.number("maxSpeed", required=False), max_rotation_speed=r.number("maxRotationSpeed", required=False),
        max_height=r.number("maxHeight", required=False), min_height=r.number("minHeight", required=False),
        orientation=r.number("orientation", required=False, lo=-PI_BOUND, hi=PI_BOUND),
        orientation_type=r.string("orientationType", required=False),
        rotation_allowed=r.boolean("rotationAllowed", required=False),
        has_trajectory=traj is not None, has_corridor=cor is not None,
        description=r.string("edgeDescription", required=False))


# ----------------------------------------------------------------------------- messages
def parse_order(payload: bytes) -> Order:
    """An :class:`Order` from an MQTT payload; :class:`MessageError` names the first bad field."""
    r = _Reader(decode_json(payload, "order"), "")
    # Keep what identifies the message for the error's references even when it is broken.
    ids = {"header_id": r.d.get("headerId") if isinstance(r.d.get("headerId"), int) else None,
           "order_id": r.d.get("orderId") if isinstance(r.d.get("orderId"), str) else None,
           "order_update_id": r.d.get("orderUpdateId") if isinstance(r.d.get("orderUpdateId"), int) else None}
    try:
        header = _header(r)
        order_id = r.string("orderId")
        update_id = r.integer("orderUpdateId")
        zone = r.string("zoneSetId", required=False)
        nodes = tuple(_node(_Reader(n, f"nodes[{k}]")) for k, n in enumerate(r.array("nodes")))
        edges = tuple(_edge(_Reader(e, f"edges[{k}]")) for k, e in enumerate(r.array("edges")))
        order = Order(header, order_id, update_id, nodes, edges, zone)
        check_graph(order)
    except MessageError as exc:
        raise MessageError(exc.field, exc.detail, **ids) from None
    return order


def check_graph(order: Order) -> None:
    """§6.6.1: at least one node, one edge between each pair of consecutive nodes, sequence ids
    increasing along node-edge-node, the base (released) before the horizon, unique action ids."""
    nodes, edges = order.nodes, order.edges
    if not nodes:
        raise MessageError("nodes", "an order needs at least one node")
    if len(edges) != len(nodes) - 1:
        raise MessageError("edges", f"expected {len(nodes) - 1} edge(s) for {len(nodes)} node(s), got {len(edges)}")
    if not nodes[0].released:
        raise MessageError("nodes[0].released", "the first node must be released (part of the base)")
    horizon = False
    for k, node in enumerate(nodes):
        if k > 0:
            e = edges[k - 1]
            prev = nodes[k - 1]
            where = f"edges[{k - 1}]"
            if e.start_node_id != prev.node_id:
                raise MessageError(f"{where}.startNodeId", f"expected {prev.node_id!r} (nodes[{k - 1}]), got {e.start_node_id!r}")
            if e.end_node_id != node.node_id:
                raise MessageError(f"{where}.endNodeId", f"expected {node.node_id!r} (nodes[{k}]), got {e.end_node_id!r}")
            if not prev.sequence_id < e.sequence_id < node.sequence_id:
                raise MessageError(f"{where}.sequenceId", f"expected between nodes[{k - 1}].sequenceId {prev.sequence_id} "
                                   f"and nodes[{k}].sequenceId {node.sequence_id}, got {e.sequence_id}")
            if e.released and not (prev.released and node.released):
                raise MessageError(f"{where}.released", "an edge can be released only if both its nodes are")
            if horizon and e.released:
                raise MessageError(f"{where}.released", "no released edge may follow an unreleased node or edge")
            horizon = horizon or not e.released
        if horizon and node.released:
            raise MessageError(f"nodes[{k}].released", "no released node may follow an unreleased node or edge")
        horizon = horizon or not node.released
    seen: dict[str, str] = {}
    groups: tuple[tuple[str, Sequence[Node | Edge]], ...] = (("nodes", nodes), ("edges", edges))
    for kind, items in groups:
        for k, item in enumerate(items):
            for a, act in enumerate(item.actions):
                where = f"{kind}[{k}].actions[{a}].actionId"
                if act.action_id in seen:
                    raise MessageError(where, f"duplicate actionId {act.action_id!r} (also {seen[act.action_id]})")
                seen[act.action_id] = where


def parse_instant_actions(payload: bytes) -> InstantActions:
    """An :class:`InstantActions` from an MQTT payload; :class:`MessageError` names the field."""
    r = _Reader(decode_json(payload, "instantActions"), "")
    hid = r.d.get("headerId") if isinstance(r.d.get("headerId"), int) else None
    try:
        msg = InstantActions(_header(r), _actions(r))
        ids: dict[str, int] = {}
        for k, a in enumerate(msg.actions):
            if a.action_id in ids:
                raise MessageError(f"actions[{k}].actionId", f"duplicate actionId {a.action_id!r} (also actions[{ids[a.action_id]}])")
            ids[a.action_id] = k
    except MessageError as exc:
        raise MessageError(exc.field, exc.detail, header_id=hid) from None
    return msg


def header_of(data: Mapping[str, Any]) -> Optional[int]:
    """The headerId of a decoded message, if it has a usable one."""
    v = data.get("headerId") if isinstance(data, Mapping) else None
    return v if isinstance(v, int) and not isinstance(v, bool) else None
