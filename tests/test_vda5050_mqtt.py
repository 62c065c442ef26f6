"""The VDA 5050 MQTT transport against a real broker (mosquitto on 127.0.0.1, free port).

A stand-in control loop on a thread calls the bridge as the runtime does (commands before the
tick, observe after it, kick between ticks) with a standing robot's tick outputs; a master on
the same broker watches what arrives. Every message is validated against the 2.1.0 schemas.
"""

from __future__ import annotations

import math
import threading
import time

import orjson
import pytest

from agv_runtime.config import load_config
from agv_runtime.control.safety import Health, SafetyDecision
from agv_runtime.fleet.vda5050 import builders
from agv_runtime.fleet.vda5050.bridge import ThreadRouteRunner, Vda5050Bridge, make_machine
from agv_runtime.fleet.vda5050.master import MasterClient, NodeSpec, action, action_status, errors_of
from agv_runtime.fleet.vda5050.mqtt import MqttTransport, Vda5050Error
from agv_runtime.localization.interface import PoseEstimate
from agv_runtime.planning.global_planner import GlobalPlanner
from agv_runtime.planning.map_io import load_map
from agv_runtime.runtime.core import TickOutput
from agv_runtime.shipped import shipped
from agv_runtime.types import STOP, Pose2D
from tests.mqtt_broker import Broker, require_schemas, wait_until
from tests.vda5050_rules import StreamChecker

HALL = shipped("scenarios/maps/hall.yaml")


@pytest.fixture(scope="module")
def hall():
    grid = load_map(HALL)
    cfg = load_config(None)
    return grid, GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_)


class LoopStandIn:
    """The runtime's three calls on a thread every ``period`` s, for a robot standing at ``pose``."""

    def __init__(self, cfg, grid, gp, tmp_path, period=0.05, pose=Pose2D(2.0, 8.0, 0.0)):
        self.ident = builders.identity_from_config(cfg)
        self.transport = MqttTransport(cfg.vda5050, self.ident, builders.facts_from_config(cfg, "test"), tmp_path)
        self.routes = ThreadRouteRunner(gp)
        self.machine = make_machine(cfg, grid, gp.risk_map.cspace)
        self.bridge = Vda5050Bridge(self.machine, self.transport, self.routes)
        self.period, self.pose = period, pose
        self.ticks = 0
        self.commands: list = []
        self.max_call = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self):
        self.transport.start()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)
        self.transport.close(2.0)
        self.routes.close()

    def _loop(self):
        t0 = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic() - t0
            a = time.perf_counter()
            self.commands += self.bridge.commands(now)
            out = TickOutput(now=now, pose=PoseEstimate(self.pose, now, 0.97), command=STOP, planner_command=STOP,
                             wheels=(0.0, 0.0), safety=SafetyDecision(True, Health.OK), diagnostics=None,
                             nearest_obstacle=math.inf, mode="idle")
            self.bridge.observe(out, now)
            self.max_call = max(self.max_call, time.perf_counter() - a)
            self.bridge.kick()
            self.ticks += 1
            self._stop.wait(self.period)


def config(broker, *sets):
    return load_config(None, ["vda5050.enabled=true", f"vda5050.broker_port={broker.port}", "telemetry.robot_id=r7",
                              "vda5050.state_period=0.5", "vda5050.reconnect_min=0.2", "vda5050.reconnect_max=1.0",
                              *sets])


def test_online_retained_factsheet_state_stream_and_offline_on_a_clean_stop(tmp_path, hall):
    schemas = require_schemas()
    grid, gp = hall
    broker = Broker(tmp_path / "broker").start()
    try:
        cfg = config(broker)
        with LoopStandIn(cfg, grid, gp, tmp_path) as robot:
            assert wait_until(lambda: robot.transport.connected, 10.0)
            checker = StreamChecker(schemas)
            seen = []

            def on_message(name, body):
                seen.append((name, body))

            # Subscribed after the robot connected: connection and factsheet arrive as retained.
            with MasterClient(broker.host, broker.port, robot.ident, on_message=on_message) as m:
                assert m.wait_for(lambda s: s.connection is not None and s.factsheet is not None, 10.0)
                assert m.seen.connection["connectionState"] == "ONLINE"
                assert m.seen.factsheet["typeSpecification"]["agvKinematic"] == "DIFF"
                assert m.wait_for(lambda s: len(s.states) >= 3 and s.visualizations >= 10, 15.0)
                s = m.seen.state
                assert s["agvPosition"]["mapId"] == "hall" and s["agvPosition"]["positionInitialized"] is True
                assert s["agvPosition"]["localizationScore"] == pytest.approx(0.97)
                assert s["serialNumber"] == "r7" and s["manufacturer"] == "agv-runtime"
                # instantActions: stateRequest answered, an unknown action FAILED with a reason.
                m.instant(action("stateRequest", action_id="sr"), action("dance", "NONE", action_id="dx"))
                assert m.wait_for(lambda s: action_status(s.state, "sr") == "FINISHED"
                                  and action_status(s.state, "dx") == "FAILED", 10.0)
                # A broken order: a validationError naming the field, nothing reaches the core.
                m.publish_raw("order", b'{"headerId": 9, "orderId": "x", "orderUpdateId": "one"}')
                assert m.wait_for(lambda s: errors_of(s.state, "validationError"), 10.0)
                e = errors_of(m.seen.state, "validationError")[0]
                assert {"referenceKey": "headerId", "referenceValue": "9"} in e["errorReferences"]
                # A good one: accepted (the robot stands on its first node), the core gets a goal.
                m.send_order("o1", 0, [NodeSpec("a", 2.0, 8.0), NodeSpec("b", 6.0, 8.0)], "hall")
                assert m.wait_for(lambda s: s.state is not None and s.state["orderId"] == "o1"
                                  and s.state["lastNodeId"] == "a", 10.0)
                assert wait_until(lambda: any(getattr(c, "x", None) == 6.0 for c in robot.commands), 10.0)
                for name, body in list(seen):
                    checker.feed(name, body)
            times = [b["timestamp"] for n, b in seen if n == "state"]
            assert times == sorted(times)
        # After a clean stop the retained connection message is OFFLINE.
        with MasterClient(broker.host, broker.port, robot.ident) as m2:
            assert m2.wait_for(lambda s: s.connection is not None, 10.0)
            assert m2.seen.connection["connectionState"] == "OFFLINE"
            schemas.check("connection", m2.seen.connection)
    finally:
        broker.stop()


def test_the_loop_never_waits_for_a_lost_broker_and_the_client_reconnects(tmp_path, hall):
    grid, gp = hall
    broker = Broker(tmp_path / "b1").start()
    port = broker.port
    try:
        with LoopStandIn(config(broker), grid, gp, tmp_path) as robot:
            assert wait_until(lambda: robot.transport.connected, 10.0)
            broker.stop()
            assert wait_until(lambda: not robot.transport.connected, 10.0)
            ticks = robot.ticks
            assert wait_until(lambda: robot.ticks >= ticks + 20, 20.0)  # the loop goes on meanwhile
            assert robot.max_call < 0.5
            broker = Broker(tmp_path / "b2", port=port).start()
            assert wait_until(lambda: robot.transport.connected and robot.transport.connects >= 2, 20.0)
            with MasterClient(broker.host, broker.port, robot.ident) as m:
                assert m.wait_for(lambda s: s.connection is not None and len(s.states) >= 1, 10.0)
                assert m.seen.connection["connectionState"] == "ONLINE"
    finally:
        broker.stop()


def test_credentials_come_from_the_file_named_in_the_config(tmp_path, hall):
    grid, gp = hall
    broker = Broker(tmp_path / "b", users={"robot": "s3cret"}).start()
    try:
        good = tmp_path / "creds.yaml"
        good.write_text("username: robot\npassword: s3cret\n")
        with LoopStandIn(config(broker, f"vda5050.credentials_file={good}"), grid, gp, tmp_path) as robot:
            assert wait_until(lambda: robot.transport.connected, 10.0)
        bad = tmp_path / "bad.yaml"
        bad.write_text("username: robot\npassword: wrong\n")
        with LoopStandIn(config(broker, f"vda5050.credentials_file={bad}"), grid, gp, tmp_path) as robot:
            time.sleep(0.5)  # the refusal has nothing to wait for; a short grace for the attempt
            assert not robot.transport.connected and robot.transport.connects == 0
        (tmp_path / "broken.yaml").write_text("- just a list\n")
        with pytest.raises(Vda5050Error, match="credentials_file.*username"):
            MqttTransport(config(broker, f"vda5050.credentials_file={tmp_path / 'broken.yaml'}").vda5050,
                          builders.Identity("uagv", "v2", "m", "s"), None, tmp_path).start()
    finally:
        broker.stop()


def test_mqtt_5_works_too(tmp_path, hall):
    grid, gp = hall
    broker = Broker(tmp_path / "b").start()
    try:
        with LoopStandIn(config(broker, "vda5050.protocol='5'"), grid, gp, tmp_path) as robot:
            assert wait_until(lambda: robot.transport.connected, 10.0)
            with MasterClient(broker.host, broker.port, robot.ident) as m:
                assert m.wait_for(lambda s: s.connection is not None and s.state is not None, 10.0)
                assert m.seen.connection["connectionState"] == "ONLINE"
    finally:
        broker.stop()


def test_a_message_the_client_refuses_gives_its_header_id_to_the_next(tmp_path):
    # headerId counts sent messages: paho refusing one (no connection yet, queue full) is no send.
    cfg = load_config(None, ["vda5050.enabled=true", "telemetry.robot_id=r7"])
    t = MqttTransport(cfg.vda5050, builders.identity_from_config(cfg), builders.facts_from_config(cfg, "test"), tmp_path)
    sent: list[int] = []

    class Client:
        rcs = [0, 4, 0]  # sent, refused (MQTT_ERR_NO_CONN), sent

        def publish(self, topic, payload, qos, retain):
            rc = self.rcs.pop(0)
            if rc == 0:
                sent.append(orjson.loads(payload)["headerId"])
            return type("Info", (), {"rc": rc})()

    t._client = Client()
    for _ in range(3):
        t._send("connection", "ONLINE", qos=1, retain=True)
    assert sent == [0, 1] and t.published == 2 and t.publish_errors == 1
