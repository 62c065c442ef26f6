"""A small VDA 5050 master control: builds orders and instant actions, talks MQTT, follows state.

For people (``agv vda5050 send-order``, ``agv vda5050 watch``) and tests. :func:`order_message`
turns a list of :class:`NodeSpec` into an order (sequence ids 0, 1, 2 ... over nodes and edges,
the last ``horizon`` nodes unreleased); :class:`MasterClient` publishes with its own header
counters and keeps the newest ``state``, ``connection`` and ``factsheet`` of one vehicle, with a
condition to wait on. Units: metres, radians, m/s; map frame.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Optional

import orjson

from agv_runtime.fleet.vda5050.builders import PROTOCOL_VERSION, Identity, timestamp


@dataclass(frozen=True)
class NodeSpec:
    """A node to visit: id, position (m), optional theta (rad), deviation (m / rad), actions
    (dicts in the protocol's form) and the maxSpeed (m/s) of the edge *leading to* it."""

    node_id: str
    x: float
    y: float
    theta: Optional[float] = None
    deviation_xy: Optional[float] = None
    deviation_theta: Optional[float] = None
    actions: tuple = ()
    max_speed: Optional[float] = None
    edge_actions: tuple = ()


def node_body(n: NodeSpec, seq: int, released: bool, map_id: str) -> dict:
    pos: dict[str, Any] = {"x": float(n.x), "y": float(n.y), "mapId": map_id}
    if n.theta is not None:
        pos["theta"] = float(n.theta)
    if n.deviation_xy is not None:
        pos["allowedDeviationXY"] = float(n.deviation_xy)
    if n.deviation_theta is not None:
        pos["allowedDeviationTheta"] = float(n.deviation_theta)
    return {"nodeId": n.node_id, "sequenceId": seq, "released": released, "nodePosition": pos,
            "actions": [dict(a) for a in n.actions]}


def order_message(ident: Identity, header_id: int, order_id: str, order_update_id: int, nodes: Sequence[NodeSpec],
                  map_id: str, horizon: int = 0, first_sequence_id: int = 0, unix_s: Optional[float] = None) -> dict:
    """An order: ``nodes`` in turn, edges ``<a>-<b>`` between them, sequence ids from
    ``first_sequence_id`` (nodes even steps, edges between), the last ``horizon`` nodes (and the
    edges to them) unreleased."""
    if not nodes:
        raise ValueError("an order needs at least one node")
    if not 0 <= horizon < len(nodes):
        raise ValueError(f"horizon must be 0 .. {len(nodes) - 1}, got {horizon}")
    n_base = len(nodes) - horizon
    out_nodes, out_edges = [], []
    seq = first_sequence_id
    for k, n in enumerate(nodes):
        if k > 0:
            prev = nodes[k - 1]
            edge: dict[str, Any] = {"edgeId": f"{prev.node_id}-{n.node_id}", "sequenceId": seq, "released": k < n_base,
                                    "startNodeId": prev.node_id, "endNodeId": n.node_id,
                                    "actions": [dict(a) for a in n.edge_actions]}
            if n.max_speed is not None:
                edge["maxSpeed"] = float(n.max_speed)
            out_edges.append(edge)
            seq += 1
        out_nodes.append(node_body(n, seq, k < n_base, map_id))
        seq += 1
    return {"headerId": header_id, "timestamp": timestamp(time.time() if unix_s is None else unix_s),
            "version": PROTOCOL_VERSION, "manufacturer": ident.manufacturer, "serialNumber": ident.serial_number,
            "orderId": order_id, "orderUpdateId": order_update_id, "nodes": out_nodes, "edges": out_edges}


def instant_message(ident: Identity, header_id: int, actions: Sequence[dict], unix_s: Optional[float] = None) -> dict:
    return {"headerId": header_id, "timestamp": timestamp(time.time() if unix_s is None else unix_s),
            "version": PROTOCOL_VERSION, "manufacturer": ident.manufacturer, "serialNumber": ident.serial_number,
            "actions": [dict(a) for a in actions]}


def action(action_type: str, blocking: str = "NONE", action_id: Optional[str] = None, **params: Any) -> dict:
    """An action dict; keyword arguments become actionParameters."""
    a: dict[str, Any] = {"actionType": action_type, "actionId": action_id or f"{action_type}-{uuid.uuid4().hex[:8]}",
                         "blockingType": blocking}
    if params:
        a["actionParameters"] = [{"key": k, "value": v} for k, v in params.items()]
    return a


@dataclass
class VehicleSeen:
    """The newest messages of one vehicle, as received (decoded JSON)."""

    state: Optional[dict] = None
    connection: Optional[dict] = None
    factsheet: Optional[dict] = None
    states: list = field(default_factory=list)
    visualizations: int = 0


class MasterClient:
    """An MQTT master for one vehicle (``ident``): publish orders / instant actions, follow its
    topics. ``on_message(topic_name, body)`` is called on paho's thread for every message
    received. Use ``with MasterClient(...) as m:``. ``keep_states`` bounds the state history."""

    def __init__(self, host: str, port: int, ident: Identity, on_message: Optional[Callable[[str, dict], None]] = None,
                 keep_states: int = 100_000, wildcard: bool = False, username: Optional[str] = None,
                 password: Optional[str] = None):
        self.host, self.port, self.ident = host, port, ident
        self.on_message = on_message
        self.keep_states = keep_states
        self.wildcard = wildcard
        self.seen = VehicleSeen()
        self._cond = threading.Condition()
        self._headers: dict[str, int] = {}
        self._client: Any = None
        self._connected = threading.Event()
        self._auth = (username, password)
        self.errors: list[str] = []

    def __enter__(self) -> MasterClient:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    def connect(self, timeout: float = 5.0) -> MasterClient:
        import paho.mqtt.client as mqtt

        c = mqtt.Client(callback_api_version=mqtt.CallbackAPIVersion.VERSION2,
                        client_id=f"master-{uuid.uuid4().hex[:8]}", protocol=mqtt.MQTTv311, clean_session=True)
        if self._auth[0] is not None:
            c.username_pw_set(*self._auth)
        c.on_connect = self._on_connect
        c.on_message = self._on_msg
        self._client = c
        try:
            c.connect(self.host, self.port, keepalive=15)
        except OSError as exc:
            raise ConnectionError(f"cannot connect to the MQTT broker {self.host}:{self.port}: {exc.strerror or exc}") from None
        c.loop_start()
        if not self._connected.wait(timeout):
            self.close()
            raise ConnectionError(f"the MQTT broker {self.host}:{self.port} did not accept the connection in {timeout:g} s")
        return self

    def close(self) -> None:
        if self._client is not None:
            try:
                self._client.disconnect()
            finally:
                self._client.loop_stop()
            self._client = None

    def _prefix(self) -> str:
        i = self.ident
        if self.wildcard:
            return f"{i.interface_name}/{i.major_version}/+/+"
        return f"{i.interface_name}/{i.major_version}/{i.manufacturer}/{i.serial_number}"

    def _on_connect(self, client, userdata, flags, reason_code, properties) -> None:
        if reason_code.is_failure:
            self.errors.append(f"broker refused the connection: {reason_code}")
            return
        for name in ("state", "connection", "factsheet", "visualization"):
            client.subscribe(f"{self._prefix()}/{name}", qos=1 if name == "connection" else 0)
        self._connected.set()

    def _on_msg(self, client, userdata, msg) -> None:
        name = msg.topic.rsplit("/", 1)[-1]
        try:
            body = orjson.loads(msg.payload)
        except orjson.JSONDecodeError:
            self.errors.append(f"{msg.topic}: not JSON")
            return
        with self._cond:
            if name == "state":
                self.seen.state = body
                self.seen.states.append(body)
                del self.seen.states[:-self.keep_states]
            elif name == "connection":
                self.seen.connection = body
            elif name == "factsheet":
                self.seen.factsheet = body
            elif name == "visualization":
                self.seen.visualizations += 1
            self._cond.notify_all()
        if self.on_message is not None:
            self.on_message(name, body)

    def _next(self, topic: str) -> int:
        n = self._headers.get(topic, -1) + 1
        self._headers[topic] = n
        return n

    def publish_raw(self, topic_name: str, payload: bytes) -> None:
        info = self._client.publish(f"{self.ident.topic(topic_name)}", payload, qos=0)
        info.wait_for_publish(5.0)

    def send_order(self, order_id: str, order_update_id: int, nodes: Sequence[NodeSpec], map_id: str,
                   horizon: int = 0, first_sequence_id: int = 0) -> dict:
        msg = order_message(self.ident, self._next("order"), order_id, order_update_id, nodes, map_id, horizon,
                            first_sequence_id)
        self.publish_raw("order", orjson.dumps(msg))
        return msg

    def send_message(self, topic_name: str, msg: dict) -> None:
        self.publish_raw(topic_name, orjson.dumps(msg))

    def instant(self, *actions: dict) -> dict:
        msg = instant_message(self.ident, self._next("instantActions"), actions)
        self.publish_raw("instantActions", orjson.dumps(msg))
        return msg

    def wait_for(self, pred: Callable[[VehicleSeen], bool], timeout: float) -> bool:
        """Block until ``pred(self.seen)`` holds (checked on every message) or ``timeout`` s."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                if pred(self.seen):
                    return True
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.5))


def action_status(state: Optional[dict], action_id: str) -> Optional[str]:
    if not state:
        return None
    for a in state.get("actionStates", ()):
        if a.get("actionId") == action_id:
            return a.get("actionStatus")
    return None


def errors_of(state: Optional[dict], error_type: Optional[str] = None) -> list[dict]:
    if not state:
        return []
    return [e for e in state.get("errors", ()) if error_type is None or e.get("errorType") == error_type]
