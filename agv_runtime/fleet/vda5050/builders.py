"""JSON bodies of what the vehicle publishes: state, visualization, connection, factsheet.

Pure functions of immutable snapshots (:mod:`agv_runtime.fleet.vda5050.states`), the header
fields and a wall-clock time (Unix s) turned into the protocol's ISO 8601 UTC timestamp. Run on
the publisher thread. Every body validates against the VDA 5050 2.1.0 JSON Schemas (tests).
Units as in the protocol: metres, radians, m/s, rad/s, %, V.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Optional

from agv_runtime.fleet.vda5050.states import Position, StateSnapshot, VisualizationSnapshot

PROTOCOL_VERSION = "2.1.0"
TOPICS = ("order", "instantActions", "state", "visualization", "connection", "factsheet")


def timestamp(unix_s: float) -> str:
    """ISO 8601 UTC with milliseconds, e.g. ``2017-04-15T11:40:03.120Z``."""
    dt = datetime.fromtimestamp(unix_s, tz=UTC)
    return dt.strftime("%Y-%m-%dT%H:%M:%S.") + f"{dt.microsecond // 1000:03d}Z"


@dataclass(frozen=True)
class Identity:
    """Who the vehicle is on the wire: topic prefix parts and header fields."""

    interface_name: str
    major_version: str
    manufacturer: str
    serial_number: str

    def topic(self, name: str) -> str:
        return f"{self.interface_name}/{self.major_version}/{self.manufacturer}/{self.serial_number}/{name}"


class HeaderCounter:
    """headerId per topic, incremented by 1 with each message sent (thread-safe)."""

    def __init__(self):
        self._ids: dict[str, int] = {}
        self._lock = threading.Lock()

    def next(self, topic: str) -> int:
        with self._lock:
            n = self._ids.get(topic, -1) + 1
            self._ids[topic] = n
            return n

    def take_back(self, topic: str, header_id: int) -> None:
        """``header_id`` of ``topic`` was not sent after all (the client refused it): the next
        message gets it, if no later one was numbered meanwhile."""
        with self._lock:
            if self._ids.get(topic) == header_id:
                self._ids[topic] = header_id - 1


def header(ident: Identity, header_id: int, unix_s: float) -> dict[str, Any]:
    return {"headerId": int(header_id), "timestamp": timestamp(unix_s), "version": PROTOCOL_VERSION,
            "manufacturer": ident.manufacturer, "serialNumber": ident.serial_number}


def _finite(v: float) -> float:
    v = float(v)
    return v if math.isfinite(v) else 0.0


def _position(p: Position) -> dict[str, Any]:
    out: dict[str, Any] = {"x": _finite(p.x), "y": _finite(p.y), "theta": _finite(p.theta), "mapId": p.map_id,
                           "positionInitialized": bool(p.initialized)}
    if p.score is not None and math.isfinite(p.score):
        out["localizationScore"] = float(p.score)
    if p.deviation_range is not None and math.isfinite(p.deviation_range):
        out["deviationRange"] = float(p.deviation_range)
    return out


def _velocity(v: tuple[float, float]) -> dict[str, float]:
    return {"vx": _finite(v[0]), "vy": 0.0, "omega": _finite(v[1])}


def _refs(refs, key_name: str = "referenceKey", value_name: str = "referenceValue") -> list[dict[str, str]]:
    return [{key_name: r.key, value_name: r.value} for r in refs]


def state_body(ident: Identity, header_id: int, unix_s: float, s: StateSnapshot) -> dict[str, Any]:
    """The ``state`` message (§6.10.6)."""
    body = header(ident, header_id, unix_s)
    body["maps"] = [{"mapId": m, "mapVersion": ver, "mapStatus": st} for m, ver, st in s.maps]
    body["orderId"] = s.order_id
    body["orderUpdateId"] = int(s.order_update_id)
    body["lastNodeId"] = s.last_node_id
    body["lastNodeSequenceId"] = int(s.last_node_sequence_id)
    nodes = []
    for n in s.node_states:
        d: dict[str, Any] = {"nodeId": n.node_id, "sequenceId": n.sequence_id, "released": n.released}
        if n.description is not None:
            d["nodeDescription"] = n.description
        if n.position is not None:
            p = n.position
            pos: dict[str, Any] = {"x": p.x, "y": p.y, "mapId": p.map_id}
            if p.theta is not None:
                pos["theta"] = p.theta
            d["nodePosition"] = pos
        nodes.append(d)
    body["nodeStates"] = nodes
    edges = []
    for e in s.edge_states:
        d = {"edgeId": e.edge_id, "sequenceId": e.sequence_id, "released": e.released}
        if e.description is not None:
            d["edgeDescription"] = e.description
        edges.append(d)
    body["edgeStates"] = edges
    if s.position is not None:
        body["agvPosition"] = _position(s.position)
    if s.velocity is not None:
        body["velocity"] = _velocity(s.velocity)
    body["driving"] = bool(s.driving)
    body["paused"] = bool(s.paused)
    body["newBaseRequest"] = bool(s.new_base_request)
    if s.distance_since_last_node is not None:
        body["distanceSinceLastNode"] = float(s.distance_since_last_node)
    actions = []
    for a in s.action_states:
        d = {"actionId": a.action.action_id, "actionType": a.action.action_type, "actionStatus": a.status.value}
        if a.action.description is not None:
            d["actionDescription"] = a.action.description
        if a.result is not None:
            d["resultDescription"] = a.result
        actions.append(d)
    body["actionStates"] = actions
    battery: dict[str, Any] = {"batteryCharge": float(s.battery_charge), "charging": bool(s.charging)}
    if s.battery_voltage is not None:
        battery["batteryVoltage"] = float(s.battery_voltage)
    body["batteryState"] = battery
    body["operatingMode"] = s.operating_mode
    errors = []
    for err in s.errors:
        d = {"errorType": err.error_type, "errorLevel": err.level, "errorDescription": err.description,
             "errorReferences": _refs(err.references)}
        if err.hint is not None:
            d["errorHint"] = err.hint
        errors.append(d)
    body["errors"] = errors
    body["information"] = [{"infoType": i.info_type, "infoLevel": i.level, "infoDescription": i.description,
                            "infoReferences": _refs(i.references)} for i in s.information]
    body["safetyState"] = {"eStop": s.e_stop, "fieldViolation": bool(s.field_violation)}
    return body


def visualization_body(ident: Identity, header_id: int, unix_s: float, v: VisualizationSnapshot) -> dict[str, Any]:
    """The ``visualization`` message (§6.13): position and velocity."""
    body = header(ident, header_id, unix_s)
    if v.position is not None:
        body["agvPosition"] = _position(v.position)
    if v.velocity is not None:
        body["velocity"] = _velocity(v.velocity)
    return body


def connection_body(ident: Identity, header_id: int, unix_s: float, state: str) -> dict[str, Any]:
    """The ``connection`` message (§6.14): ONLINE, OFFLINE or CONNECTIONBROKEN (the last will)."""
    if state not in ("ONLINE", "OFFLINE", "CONNECTIONBROKEN"):
        raise ValueError(f"unknown connectionState {state!r}")
    body = header(ident, header_id, unix_s)
    body["connectionState"] = state
    return body


@dataclass(frozen=True)
class VehicleFacts:
    """What the factsheet says about the vehicle (from robot.*, drives.*, vda5050.*, control.*)."""

    series_name: str
    agv_class: str
    max_load_mass: float
    speed_max: float
    angular_speed_max: float
    acceleration_max: float
    radius: float
    height_max: float
    wheel_radius: float
    track_width: float
    max_nodes: int
    state_period: float
    visualization_period: float
    control_period: float
    software_version: str


def factsheet_body(ident: Identity, header_id: int, unix_s: float, f: VehicleFacts) -> dict[str, Any]:
    """The ``factsheet`` message (§6.15) of this differential-drive, free-navigation vehicle."""
    body = header(ident, header_id, unix_s)
    body["typeSpecification"] = {
        "seriesName": f.series_name,
        "seriesDescription": "agv-runtime: safe A* + adaptive-window LiDAR navigation on a map",
        "agvKinematic": "DIFF", "agvClass": f.agv_class, "maxLoadMass": float(f.max_load_mass),
        "localizationTypes": ["NATURAL"], "navigationTypes": ["AUTONOMOUS"],
    }
    body["physicalParameters"] = {
        "speedMin": 0.0, "speedMax": float(f.speed_max), "angularSpeedMin": 0.0,
        "angularSpeedMax": float(f.angular_speed_max), "accelerationMax": float(f.acceleration_max),
        "decelerationMax": float(f.acceleration_max), "heightMin": float(f.height_max), "heightMax": float(f.height_max),
        "width": 2.0 * float(f.radius), "length": 2.0 * float(f.radius),
    }
    timing = {"minOrderInterval": float(f.control_period), "minStateInterval": float(f.control_period),
              "defaultStateInterval": float(f.state_period)}
    if f.visualization_period > 0:
        timing["visualizationInterval"] = float(f.visualization_period)
    body["protocolLimits"] = {
        "maxStringLens": {},
        "maxArrayLens": {"order.nodes": int(f.max_nodes), "order.edges": int(f.max_nodes) - 1},
        "timing": timing,
    }
    opt = [("order.nodes.nodePosition", "REQUIRED", "free navigation: every released node needs a position"),
           ("order.nodes.nodePosition.theta", "SUPPORTED", "turned to in place on arrival"),
           ("order.nodes.nodePosition.allowedDeviationXY", "SUPPORTED", "traversal radius and goal tolerance"),
           ("order.nodes.nodePosition.allowedDeviationTheta", "SUPPORTED", "heading tolerance"),
           ("order.edges.maxSpeed", "SUPPORTED", "speed cap on the way to the edge's end node"),
           ("order.edges.maxRotationSpeed", "SUPPORTED", "turn-rate cap on the edge"),
           ("order.edges.maxHeight", "SUPPORTED", "refused when below the vehicle's height")]
    actions = [
        ("cancelOrder", ["INSTANT"], [], "stops and deletes the order"),
        ("startPause", ["INSTANT"], [], "holds the wheels, keeps the order"),
        ("stopPause", ["INSTANT"], [], "resumes the order"),
        ("initPosition", ["INSTANT", "NODE"],
         [("x", "NUMBER", False), ("y", "NUMBER", False), ("theta", "NUMBER", False), ("mapId", "STRING", False),
          ("lastNodeId", "STRING", True)], "resets the localizer's pose"),
        ("stateRequest", ["INSTANT"], [], "publishes a state"),
        ("factsheetRequest", ["INSTANT"], [], "publishes the factsheet"),
    ]
    body["protocolFeatures"] = {
        "optionalParameters": [{"parameter": p, "support": s, "description": d} for p, s, d in opt],
        "agvActions": [{"actionType": t, "actionDescription": d, "actionScopes": scopes,
                        "actionParameters": [{"key": k, "valueDataType": vt, "isOptional": o} for k, vt, o in params]}
                       # No blockingTypes: the 2.1.0 schema puts its enum on the array itself, so
                       # any list fails validation; every blocking type is accepted anyway.
                       for t, scopes, params, d in actions],
    }
    r = float(f.radius)
    n = 16
    body["agvGeometry"] = {
        "wheelDefinitions": [
            {"type": "DRIVE", "isActiveDriven": True, "isActiveSteered": False,
             "position": {"x": 0.0, "y": side * f.track_width / 2.0, "theta": 0.0},
             "diameter": 2.0 * float(f.wheel_radius), "width": 0.05}
            for side in (1.0, -1.0)],
        "envelopes2d": [{"set": "mechanical", "description": "the robot's disk (robot.radius)",
                         "polygonPoints": [{"x": r * math.cos(2 * math.pi * k / n), "y": r * math.sin(2 * math.pi * k / n)}
                                           for k in range(n)]}],
    }
    body["loadSpecification"] = {"loadPositions": [], "loadSets": []}
    body["vehicleConfig"] = {"versions": [{"key": "softwareVersion", "value": f.software_version},
                                          {"key": "protocolVersion", "value": PROTOCOL_VERSION}]}
    return body


def build(kind: str, ident: Identity, header_id: int, unix_s: float, payload: Optional[object],
          facts: Optional[VehicleFacts] = None) -> dict[str, Any]:
    """The body of an outbox entry ``(kind, payload)`` from the machine."""
    if kind == "state":
        return state_body(ident, header_id, unix_s, payload)  # type: ignore[arg-type]
    if kind == "visualization":
        return visualization_body(ident, header_id, unix_s, payload)  # type: ignore[arg-type]
    if kind == "factsheet":
        if facts is None:
            raise ValueError("factsheet needs the vehicle facts")
        return factsheet_body(ident, header_id, unix_s, facts)
    if kind == "connection":
        return connection_body(ident, header_id, unix_s, str(payload))
    raise ValueError(f"unknown message kind {kind!r}")


def facts_from_config(cfg, version: str) -> VehicleFacts:
    """:class:`VehicleFacts` from a runtime :class:`~agv_runtime.config.Config`."""
    v = cfg.vda5050
    return VehicleFacts(
        series_name=v.series_name, agv_class=v.agv_class, max_load_mass=v.max_load_mass, speed_max=cfg.robot.v_max,
        angular_speed_max=cfg.robot.omega_max, acceleration_max=cfg.robot.acc_max, radius=cfg.robot.radius,
        height_max=v.height_max, wheel_radius=cfg.drives.wheel_radius, track_width=cfg.drives.track_width,
        max_nodes=v.max_nodes, state_period=v.state_period,
        visualization_period=0.0 if v.visualization_rate <= 0 else 1.0 / v.visualization_rate,
        control_period=cfg.control.period, software_version=version)


def identity_from_config(cfg) -> Identity:
    v = cfg.vda5050
    return Identity(v.interface_name, v.major_version, v.manufacturer, v.serial_number or cfg.telemetry.robot_id)
