"""VDA 5050 end to end in real time: `agv sim --vda5050 HOST:PORT` (the unmodified runtime
against the mock LMS111 and the mock drive, HIL) driven by a master over a real mosquitto.

The robot starts at the demo scenario's start on the warehouse map and waits for orders. The
master sends an order of 4 base nodes and a horizon node, extends it on the way, pauses and
resumes, sends a refused update, cancels, sets the pose with initPosition, and finally kills the
robot process with SIGKILL: the broker then holds the last will, CONNECTIONBROKEN. Every message
the robot published is checked against the 2.1.0 schemas and the stream rules.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from agv_runtime.fleet.vda5050.builders import Identity
from agv_runtime.fleet.vda5050.master import MasterClient, NodeSpec, action, action_status, errors_of
from tests.mqtt_broker import Broker, require_schemas
from tests.vda5050_rules import StreamChecker

OUTAGE = "--broker outage--"  # a marker in the received stream

pytestmark = pytest.mark.slow

IDENT = Identity("uagv", "v2", "agv-runtime", "sim1")
NODES = [NodeSpec("n0", 2.0, 7.8), NodeSpec("n1", 2.0, 10.0), NodeSpec("n2", 2.0, 11.6),
         NodeSpec("n3", 5.0, 11.6, max_speed=0.6), NodeSpec("n4", 8.0, 11.6), NodeSpec("n5", 10.0, 11.6, theta=math.pi)]
PHASE = 150.0  # s: generous deadline per phase (the machine is shared and noisy)


# A real-time HIL drive of ~100 s on a quiet machine: the per-phase deadlines (PHASE) govern, not
# the suite's 120 s default, which a loaded machine overruns.
@pytest.mark.timeout(900)
def test_a_master_drives_the_hil_robot_and_a_killed_robot_leaves_connectionbroken(tmp_path):
    schemas = require_schemas()
    broker = Broker(tmp_path / "broker").start()
    out, err = open(tmp_path / "sim.out", "w"), open(tmp_path / "sim.err", "w")
    proc = subprocess.Popen([sys.executable, "-m", "agv_runtime", "sim", "--vda5050", broker.address, "--duration", "600",
                             "--quiet", "--out-dir", str(tmp_path / "out"), "--set", "robot.v_max=0.8"], stdout=out, stderr=err,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    got: list[tuple[str, dict]] = []

    def log() -> str:
        err.flush()
        return (tmp_path / "sim.err").read_text()[-3000:]

    try:
        with MasterClient(broker.host, broker.port, IDENT, on_message=lambda n, b: got.append((n, b))) as m:
            t_start = time.monotonic()

            def wait(pred, what: str, timeout: float = PHASE) -> None:
                if not m.wait_for(pred, timeout):
                    raise AssertionError(f"timed out after {time.monotonic() - t_start:.1f} s waiting for {what}; "
                                         f"last state {m.seen.state}\n--- robot log:\n{log()}")

            def last(key):
                return None if m.seen.state is None else m.seen.state.get(key)

            wait(lambda s: s.connection is not None and s.connection["connectionState"] == "ONLINE"
                 and s.state is not None and s.state.get("agvPosition") is not None
                 and not any(e["errorType"] == "driveFault" for e in s.state["errors"]), "the robot online", 120.0)
            assert m.seen.factsheet is not None
            pos = m.seen.state["agvPosition"]
            assert pos["mapId"] == "warehouse" and math.hypot(pos["x"] - 2.0, pos["y"] - 7.8) < 0.1

            m.send_order("h1", 0, NODES[:5], "warehouse", horizon=1)
            wait(lambda s: last("lastNodeId") == "n1", "node n1")
            assert [n["nodeId"] for n in m.seen.state["nodeStates"]] == ["n2", "n3", "n4"]
            m.send_order("h1", 1, NODES[3:], "warehouse", first_sequence_id=6)
            wait(lambda s: last("orderUpdateId") == 1, "the update accepted")
            assert [(n["nodeId"], n["released"]) for n in m.seen.state["nodeStates"]] == [
                ("n2", True), ("n3", True), ("n4", True), ("n5", True)]

            wait(lambda s: last("lastNodeId") == "n3" and last("driving"), "driving on after n3")
            m.instant(action("startPause", "HARD", "p1"))
            wait(lambda s: action_status(s.state, "p1") == "FINISHED" and last("paused") and not last("driving"), "paused")
            x0, y0 = m.seen.state["agvPosition"]["x"], m.seen.state["agvPosition"]["y"]
            n_states = len(m.seen.states)
            wait(lambda s: len(s.states) >= n_states + 2, "two more states while paused", 10.0)  # >= 1 s
            p = m.seen.state["agvPosition"]
            assert math.hypot(p["x"] - x0, p["y"] - y0) < 0.05 and m.seen.state["paused"]
            m.instant(action("stopPause", "HARD", "r1"))
            wait(lambda s: action_status(s.state, "r1") == "FINISHED" and not last("paused") and last("driving"), "resumed")

            m.send_order("h1", 0, NODES[:2], "warehouse")  # older than the running update: refused
            wait(lambda s: errors_of(s.state, "orderUpdateError"), "orderUpdateError")
            assert last("orderUpdateId") == 1 and len(m.seen.state["nodeStates"]) >= 1

            wait(lambda s: last("lastNodeId") == "n4", "node n4")
            m.instant(action("cancelOrder", "HARD", "c1"))
            wait(lambda s: action_status(s.state, "c1") == "FINISHED", "cancelOrder finished")
            s = m.seen.state
            assert not s["nodeStates"] and not s["edgeStates"] and s["orderId"] == "h1" and not s["driving"]

            p = s["agvPosition"]
            m.instant(action("initPosition", "HARD", "i1", x=p["x"], y=p["y"], theta=p["theta"], mapId="warehouse",
                             lastNodeId="parked"))
            wait(lambda s: action_status(s.state, "i1") == "FINISHED" and last("lastNodeId") == "parked", "initPosition")

            # The broker goes away right after a new order is accepted: the robot drives its base
            # to the end anyway, reconnects when the broker is back and reports where it is.
            here = NodeSpec("here", round(p["x"], 2), round(p["y"], 2), deviation_xy=0.5)
            m.send_order("h2", 0, [here, NodeSpec("end", 10.0, 11.6)], "warehouse")
            wait(lambda s: last("orderId") == "h2" and last("driving"), "order h2 under way")
            port = broker.port
            got.append((OUTAGE, {}))  # what was sent into the dying connection may not arrive
            broker.stop()
            time.sleep(2.0)  # the broker stays away a while (nothing is asserted on this)
            broker = Broker(tmp_path / "broker2", port=port).start()
            wait(lambda s: last("orderId") == "h2" and last("lastNodeId") == "end" and not last("driving")
                 and s.connection["connectionState"] == "ONLINE", "h2 done, reported after the reconnect")

            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            wait(lambda s: s.connection["connectionState"] == "CONNECTIONBROKEN", "the last will", 30.0)
        # Retained: a master that connects now still learns the robot is gone.
        with MasterClient(broker.host, broker.port, IDENT) as late:
            assert late.wait_for(lambda s: s.connection is not None, 10.0)
            assert late.seen.connection["connectionState"] == "CONNECTIONBROKEN"
        # The killed robot's log replays bit for bit: the VDA 5050 commands are in /runtime/tick.
        logs = sorted((tmp_path / "out").glob("*.mcap"))
        assert logs
        rep = subprocess.run([sys.executable, "-m", "agv_runtime", "replay", *map(str, logs), "--json", "--no-progress"],
                             capture_output=True, text=True, timeout=300)
        summary = json.loads(rep.stdout)
        assert rep.returncode == 0 and summary["match"] is True, (rep.stdout[-2000:], rep.stderr[-2000:])
        assert summary["replayed"] > 300
        checker = StreamChecker(schemas)
        for name, body in got:
            if name == OUTAGE:
                checker.outage()
            elif name in ("state", "visualization", "factsheet", "connection"):
                checker.feed(name, body)
        assert checker.count["state"] > 20 and checker.count["visualization"] > 100
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        out.close()
        err.close()
        broker.stop()
