"""VDA 5050 messages: parsing names the bad field; everything built validates against the 2.1.0 schemas."""

from __future__ import annotations

import math

import orjson
import pytest

from agv_runtime.config import load_config
from agv_runtime.fleet.vda5050 import builders
from agv_runtime.fleet.vda5050.master import NodeSpec, action, instant_message, order_message
from agv_runtime.fleet.vda5050.messages import MessageError, parse_instant_actions, parse_order
from agv_runtime.fleet.vda5050.states import (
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
from tests.mqtt_broker import require_schemas

IDENT = builders.Identity("uagv", "v2", "agv-runtime", "r1")
NODES = [NodeSpec("a", 1.0, 1.0), NodeSpec("b", 3.0, 1.0, theta=0.5, deviation_xy=0.2, deviation_theta=0.1, max_speed=0.4),
         NodeSpec("c", 3.0, 4.0)]


def order_bytes(**changes) -> bytes:
    msg = order_message(IDENT, 7, "o1", 0, NODES, "hall", horizon=1)
    msg.update(changes)
    return orjson.dumps(msg)


def error_of(payload: bytes, parser=parse_order) -> MessageError:
    with pytest.raises(MessageError) as exc:
        parser(payload)
    return exc.value


def test_a_valid_order_parses_into_typed_values():
    o = parse_order(order_bytes())
    assert (o.order_id, o.order_update_id, o.header.header_id) == ("o1", 0, 7)
    assert [n.node_id for n in o.nodes] == ["a", "b", "c"] and [n.sequence_id for n in o.nodes] == [0, 2, 4]
    assert [n.released for n in o.nodes] == [True, True, False] and [e.released for e in o.edges] == [True, False]
    b = o.nodes[1].position
    assert (b.x, b.y, b.theta, b.allowed_deviation_xy, b.allowed_deviation_theta, b.map_id) == (3.0, 1.0, 0.5, 0.2, 0.1, "hall")
    assert o.edges[0].max_speed == 0.4 and o.edges[0].start_node_id == "a" and o.edges[0].end_node_id == "b"


@pytest.mark.parametrize("mutate, field, words", [
    (lambda m: m.pop("orderId"), "orderId", "required field is missing"),
    (lambda m: m.update(orderUpdateId=-1), "orderUpdateId", "[0, 4294967295]"),
    (lambda m: m["nodes"][1]["nodePosition"].update(x="3"), "nodes[1].nodePosition.x", "expected a number"),
    (lambda m: m["nodes"][1]["nodePosition"].update(theta=4.0), "nodes[1].nodePosition.theta", "[-3.14159"),
    (lambda m: m["nodes"][0].pop("actions"), "nodes[0].actions", "required field is missing"),
    (lambda m: m["edges"][0].update(endNodeId="c"), "edges[0].endNodeId", "expected 'b'"),
    (lambda m: m["edges"][0].update(sequenceId=3), "edges[0].sequenceId", "between"),
    (lambda m: m["edges"].pop(), "edges", "expected 2 edge(s) for 3 node(s)"),
    (lambda m: m["nodes"][2].update(released=True), "nodes[2].released", "no released node may follow"),
    (lambda m: m["nodes"][0].update(released=False), "nodes[0].released", "first node must be released"),
    (lambda m: m["nodes"][0]["actions"].append({"actionType": "x", "actionId": "1", "blockingType": "SOMETIMES"}),
     "nodes[0].actions[0].blockingType", "NONE, SOFT, HARD"),
    (lambda m: m.update(nodes=[]), "nodes", "at least one node"),
])
def test_a_broken_order_is_refused_naming_the_field(mutate, field, words):
    msg = order_message(IDENT, 3, "o1", 2, NODES, "hall", horizon=1)
    mutate(msg)
    err = error_of(orjson.dumps(msg))
    assert err.field == field and words in str(err), str(err)
    assert err.header_id == 3  # the references of the state error come from what could be read


def test_invalid_json_is_refused_with_the_byte_offset():
    err = error_of(b'{"headerId": 1, "nodes": [')
    assert err.field == "" and "invalid JSON" in str(err) and "byte" in str(err)
    assert error_of(b"[1, 2]").field == "" and "expected an object" in str(error_of(b"[1, 2]"))
    # NaN is not JSON (the protocol forbids it too).
    assert "invalid JSON" in str(error_of(order_bytes().replace(b'"x":1.0', b'"x":NaN')))


def test_instant_actions_parse_and_duplicates_are_named():
    actions = [action("startPause", "HARD", "p1"),
               action("initPosition", "NONE", "i1", x=1, y=2.0, theta=0.0, mapId="hall")]
    ok = parse_instant_actions(orjson.dumps(instant_message(IDENT, 1, actions)))
    assert [a.action_type for a in ok.actions] == ["startPause", "initPosition"]
    assert ok.actions[1].parameter("y") == 2.0 and ok.actions[1].parameter("mapId") == "hall"
    dup = instant_message(IDENT, 2, [action("stateRequest", action_id="s"), action("stateRequest", action_id="s")])
    err = error_of(orjson.dumps(dup), parse_instant_actions)
    assert err.field == "actions[1].actionId" and "duplicate" in str(err) and err.header_id == 2


def test_timestamps_are_iso8601_utc_with_milliseconds():
    assert builders.timestamp(0.0) == "1970-01-01T00:00:00.000Z"
    assert builders.timestamp(1492256403.12) == "2017-04-15T11:40:03.120Z"


def _snapshot() -> StateSnapshot:
    pos = parse_order(order_bytes()).nodes[1].position
    act = parse_instant_actions(orjson.dumps(instant_message(IDENT, 1, [action("stateRequest", action_id="s1")]))).actions[0]
    return StateSnapshot(
        order_id="o1", order_update_id=1, last_node_id="a", last_node_sequence_id=0,
        node_states=(NodeStateValue("b", 2, True, pos), NodeStateValue("c", 4, False)),
        edge_states=(EdgeStateValue("a-b", 1, True), EdgeStateValue("b-c", 3, False)),
        driving=True, paused=False, new_base_request=True,
        position=Position(1.0, 2.0, -math.pi, "hall", True, 0.93, 0.04), velocity=(0.4, -0.1),
        action_states=(ActionState(act, "INSTANT", ActionStatus.FINISHED, "state sent"),),
        errors=(VehicleError("orderUpdateError", "WARNING", "old", (ErrorRef("orderId", "o1"),), "hint"),),
        information=(Info("safetyStop", "INFO", "obstacle"),), e_stop="NONE", field_violation=True,
        operating_mode="AUTOMATIC", battery_charge=80.0, battery_voltage=24.1, charging=False,
        maps=(("hall", "abc", "ENABLED"),))


def test_every_message_the_vehicle_builds_validates_against_the_schemas():
    schemas = require_schemas()
    cfg = load_config(None, ["vda5050.enabled=true"])
    facts = builders.facts_from_config(cfg, "0.1.0")
    ident = builders.identity_from_config(cfg)
    assert ident.topic("state") == "uagv/v2/agv-runtime/robot1/state"
    schemas.check("state", builders.state_body(ident, 0, 1.7e9, _snapshot()))
    empty = StateSnapshot("", 0, "", 0, (), (), False, False, False, None, None, (), (), (), "REMOTE", False,
                          "AUTOMATIC", 100.0, None, False, ())
    body = builders.state_body(ident, 1, 1.7e9, empty)
    schemas.check("state", body)
    assert "agvPosition" not in body and body["safetyState"] == {"eStop": "REMOTE", "fieldViolation": False}
    schemas.check("visualization", builders.visualization_body(ident, 0, 1.7e9, VisualizationSnapshot(
        Position(1.0, 2.0, 0.5, "hall", True, 1.0), (0.1, 0.0))))
    for st in ("ONLINE", "OFFLINE", "CONNECTIONBROKEN"):
        schemas.check("connection", builders.connection_body(ident, 0, 1.7e9, st))
    fs = builders.factsheet_body(ident, 0, 1.7e9, facts)
    schemas.check("factsheet", fs)
    assert fs["physicalParameters"]["speedMax"] == cfg.robot.v_max
    assert {a["actionType"] for a in fs["protocolFeatures"]["agvActions"]} == {
        "cancelOrder", "startPause", "stopPause", "initPosition", "stateRequest", "factsheetRequest"}
    # What the small master sends is valid too (tests and `agv vda5050 send-order` use it).
    schemas.check("order", orjson.loads(order_bytes()))
    schemas.check("instantActions", instant_message(IDENT, 0, [action("initPosition", x=1.0, y=2.0, theta=0.0, mapId="hall")]))


def test_header_ids_count_per_topic():
    h = builders.HeaderCounter()
    assert [h.next("state"), h.next("state"), h.next("visualization"), h.next("state")] == [0, 1, 0, 2]
    h.take_back("state", 2)  # not sent: the next state message carries 2 again
    assert h.next("state") == 2
    n = h.next("state")
    h.take_back("state", 2)  # a later id was numbered meanwhile: nothing is given back
    assert h.next("state") == n + 1
