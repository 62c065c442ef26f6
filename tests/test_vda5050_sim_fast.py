"""VDA 5050 end to end in the lockstep simulator: the runtime's own RuntimeCore tick on the
warehouse map, driven by a master through the VDA 5050 bridge (an in-process transport: the
same parsing, machine and message builders as over MQTT, in simulated time, deterministic).

One run, shared by the tests: an order of 4 base nodes (plus a horizon) across the warehouse,
extended by an update on the way, a pause and resume, a rejected update, a cancel, an
initPosition and a new order from where the robot stands. Every message the robot publishes is
checked against the 2.1.0 schemas and the stream rules (tests/vda5050_rules.py) as it is sent.
"""

from __future__ import annotations

import math

import numpy as np
import orjson
import pytest

from agv_runtime.devtools.sim.fast import core_settings_for, run_core
from agv_runtime.devtools.sim.scenario import load_scenario, load_scenario_map, scenario_config
from agv_runtime.fleet.vda5050 import builders
from agv_runtime.fleet.vda5050.bridge import LocalTransport, SyncRouteRunner, Vda5050Bridge, make_machine
from agv_runtime.fleet.vda5050.master import NodeSpec, action, instant_message, order_message
from agv_runtime.planning.global_planner import GlobalPlanner
from agv_runtime.shipped import default_sim_config, scenario_dir
from tests.mqtt_broker import require_schemas
from tests.vda5050_rules import StreamChecker

EPOCH = 1.8e9  # Unix time of simulated t = 0 (header timestamps)
N = {
    "n0": NodeSpec("n0", 2.0, 7.8),
    "n1": NodeSpec("n1", 2.0, 15.6, max_speed=0.3),
    "n2": NodeSpec("n2", 14.5, 15.6),
    "n3": NodeSpec("n3", 14.5, 19.6, theta=math.pi / 2, deviation_theta=0.05),
    "n4": NodeSpec("n4", 26.8, 23.6),
    "n5": NodeSpec("n5", 38.8, 23.6),
}


class ScriptedMaster:
    """The fleet of run_core: a master that reacts to the robot's states (simulated time)."""

    def __init__(self, cfg, grid, gp, schemas):
        self.ident = builders.identity_from_config(cfg)
        self.checker = StreamChecker(schemas)
        self.states: list[dict] = []
        self.t = 0.0
        self.tr = LocalTransport(self.ident, builders.facts_from_config(cfg, "test"), wall=lambda: EPOCH + self.t,
                                 on_publish=self._published)
        self.machine = make_machine(cfg, grid, gp.risk_map.cspace)
        self.bridge = Vda5050Bridge(self.machine, self.tr, SyncRouteRunner(gp))
        self.headers = {"order": 0, "instantActions": 0}
        self.step = "wait_position"
        self.marks: dict[str, float] = {}
        self.log: list[tuple[float, str]] = []
        self.pause_pose = None
        self.truth = None  # the plant's true pose, set by the test's probe

    def _published(self, topic: str, body: dict) -> None:
        self.checker.feed(topic, body)
        if topic.endswith("/state"):
            self.states.append(body)

    def send(self, topic: str, msg: dict) -> dict:
        self.tr.deliver(topic, orjson.dumps(msg))
        self.log.append((self.t, f"{topic} {msg.get('orderId', '')}/{msg.get('orderUpdateId', '')} "
                                 f"{[a['actionType'] for a in msg.get('actions', [])]}"))
        return msg

    def order(self, order_id, update, names, horizon=0, first=0, nodes=None):
        msg = order_message(self.ident, self.headers["order"], order_id, update, nodes or [N[n] for n in names],
                            "warehouse", horizon, first, unix_s=EPOCH + self.t)
        self.headers["order"] += 1
        return self.send("order", msg)

    def instant(self, *actions):
        msg = instant_message(self.ident, self.headers["instantActions"], actions, unix_s=EPOCH + self.t)
        self.headers["instantActions"] += 1
        return self.send("instantActions", msg)

    @property
    def last(self) -> dict:
        return self.states[-1]

    def status(self, aid):
        return next((a["actionStatus"] for a in self.last["actionStates"] if a["actionId"] == aid), None)

    # -- run_core's Fleet protocol
    def commands(self, now: float) -> tuple:
        self.t = now
        return self.bridge.commands(now)

    def observe(self, out, now: float) -> None:
        self.bridge.observe(out, now)
        self.out = out
        if not self.states:
            return
        s = self.last
        st = self.step
        if st == "wait_position" and s.get("agvPosition"):
            self.order("o1", 0, ["n0", "n1", "n2", "n3", "n4"], horizon=2)
            self.step = "drive"
        elif st == "drive" and s["lastNodeId"] == "n1":
            self.marks["n1"] = now
            # Extend on the way: n2 (the decision point, sequenceId 4) .. n4 released, n5 horizon.
            self.order("o1", 1, ["n2", "n3", "n4", "n5"], horizon=1, first=4)
            self.step = "extended"
        elif st == "extended" and s["lastNodeId"] == "n2" and s["driving"] and now - self.marks.setdefault("n2", now) > 3.0:
            self.instant(action("startPause", "HARD", "pause-1"))
            self.step = "pausing"
        elif st == "pausing" and self.status("pause-1") == "FINISHED":
            self.marks["paused"] = now
            self.pause_pose = self.truth
            self.step = "paused"
        elif st == "paused" and now - self.marks["paused"] > 3.0:
            self.marks["pause_held"] = float(math.hypot(self.truth[0] - self.pause_pose[0], self.truth[1] - self.pause_pose[1]))
            self.instant(action("stopPause", "HARD", "resume-1"))
            self.step = "resumed"
        elif st == "resumed" and s["lastNodeId"] == "n3":
            self.marks["n3_theta"] = self.truth[2]
            # Rejected: an older update, and one that does not start at the decision point (n4).
            self.order("o1", 0, ["n0", "n1"])
            self.order("o1", 2, ["n3", "n4", "n5"], first=6)
            self.step = "rejected"
        elif st == "rejected" and now - self.marks.setdefault("rejected", now) > 2.0 and s["driving"]:
            self.instant(action("cancelOrder", "HARD", "cancel-1"))
            self.step = "cancelling"
        elif st == "cancelling" and self.status("cancel-1") == "FINISHED":
            x, y, th = self.truth
            self.marks["cancel_pose"] = (x, y, th)
            self.instant(action("initPosition", "HARD", "init-1", x=x, y=y, theta=th, mapId="warehouse",
                                lastNodeId="after-cancel"))
            self.step = "init"
        elif st == "init" and self.status("init-1") == "FINISHED":
            x, y, _ = self.marks["cancel_pose"]
            here = NodeSpec("here", round(x, 2), round(y, 2), deviation_xy=0.5)
            self.order("o2", 0, [], nodes=[here, NodeSpec("home", 26.8, 23.6)])
            self.step = "o2"
        elif st == "o2" and s["orderId"] == "o2" and s["lastNodeId"] == "home" and not s["driving"]:
            self.step = "done"

    def done(self, now: float) -> bool:
        return self.step == "done"


@pytest.fixture(scope="module")
def run():
    schemas = require_schemas()
    scn = load_scenario(scenario_dir() / "demo.yaml")
    cfg = scenario_config(scn, default_sim_config(), ["vda5050.enabled=true", "localization.method=odometry",
                                                      "control.period=0.08"])
    grid = load_scenario_map(scn)
    gp = GlobalPlanner(grid, cfg.robot.radius, cfg.planner.global_)
    master = ScriptedMaster(cfg, grid, gp, schemas)

    # The master reads the true pose through this thin wrapper around the fleet protocol.
    class Probe:
        def commands(self, now):
            return master.commands(now)

        def observe(self, out, now):
            p = res_poses[-1] if res_poses else (scn.start.x, scn.start.y, scn.start.theta)
            master.truth = p
            master.observe(out, now)

        def done(self, now):
            return master.done(now)

    res_poses: list = []
    import agv_runtime.devtools.sim.fast as fast

    orig = fast._Plant.advance

    def advance(self, left, right, t0, dt, command=None):
        orig(self, left, right, t0, dt, command)
        s = self.state.pose
        res_poses.append((s.x, s.y, s.theta))

    fast._Plant.advance = advance
    try:
        res = run_core(scn.world(grid), scn.start, [], cfg, grid, core_settings_for(scn, cfg), 400.0, gp, fleet=Probe())
    finally:
        fast._Plant.advance = orig
    return master, res


def test_the_order_is_driven_across_the_warehouse_and_extended_on_the_way(run):
    master, res = run
    assert res.end == "fleet_done", (master.step, master.log[-5:])
    assert res.contact is None
    passed = [s["lastNodeId"] for s in master.states if s["orderId"] == "o1"]
    order = [n for k, n in enumerate(passed) if k == 0 or n != passed[k - 1]]
    assert order[:4] == ["n0", "n1", "n2", "n3"]
    ext = next(s for s in master.states if s["orderUpdateId"] == 1)
    assert [(n["nodeId"], n["released"]) for n in ext["nodeStates"]] == [("n2", True), ("n3", True), ("n4", True), ("n5", False)]
    # Never into the horizon: before the update n3 was unreleased and never passed.
    before = [s for s in master.states if s["orderId"] == "o1" and s["orderUpdateId"] == 0 and s["nodeStates"]]
    assert all(s["lastNodeId"] in ("", "n0", "n1") for s in before)
    assert all(s["newBaseRequest"] is False for s in before[:3])


def test_edge_max_speed_and_node_theta_are_honoured(run):
    master, res = run
    t = res.times
    on_edge = (t < master.marks["n1"]) & (res.poses[:, 1] > 8.5) & (res.poses[:, 1] < 15.0)
    assert on_edge.sum() > 50
    assert np.abs(res.commands[on_edge, 0]).max() <= 0.3 + 1e-9  # maxSpeed of edge n0-n1
    assert res.commands[:, 0].max() > 0.4  # faster elsewhere
    err = abs(math.atan2(math.sin(master.marks["n3_theta"] - math.pi / 2), math.cos(master.marks["n3_theta"] - math.pi / 2)))
    assert err <= 0.05 + 0.03  # allowedDeviationTheta 0.05 rad, the estimate against the true heading


def test_pause_holds_the_robot_and_resume_drives_on(run):
    master, _ = run
    assert master.marks["pause_held"] < 0.02  # metres moved during 3 s paused
    paused = [s for s in master.states if s["paused"]]
    assert paused and not paused[-1]["driving"]
    after = master.states.index(paused[-1]) + 1
    assert not master.states[after]["paused"]
    assert any(s["driving"] for s in master.states[after:])
    statuses = [s for s in master.states if any(a["actionId"] == "resume-1" for a in s["actionStates"])]
    assert statuses[-1] and next(a for a in statuses[-1]["actionStates"] if a["actionId"] == "resume-1")["actionStatus"] == "FINISHED"


def test_rejected_updates_leave_the_running_order_untouched(run):
    master, _ = run
    rej = [s for s in master.states if any(e["errorType"] == "orderUpdateError" for e in s["errors"])]
    assert rej
    errs = [e for e in rej[0]["errors"] + rej[-1]["errors"] if e["errorType"] == "orderUpdateError"]
    refs = [{r["referenceKey"]: r["referenceValue"] for r in e["errorReferences"]} for e in errs]
    assert {"orderId": "o1", "orderUpdateId": "0"}.items() <= refs[0].items()
    assert any(r.get("orderUpdateId") == "2" for r in refs)
    assert all(s["orderUpdateId"] == 1 for s in rej if s["orderId"] == "o1")


def test_cancel_init_position_and_a_new_order_from_where_the_robot_stands(run):
    master, res = run
    canc = [s for s in master.states if any(a["actionId"] == "cancel-1" for a in s["actionStates"])]
    running = [s for s in canc if next(a for a in s["actionStates"] if a["actionId"] == "cancel-1")["actionStatus"] == "RUNNING"]
    assert running and not running[0]["nodeStates"] and running[0]["orderId"] == "o1"
    finished = next(s for s in canc if next(a for a in s["actionStates"] if a["actionId"] == "cancel-1")["actionStatus"] == "FINISHED")
    assert not finished["driving"]
    init = next(s for s in master.states if any(a["actionId"] == "init-1" and a["actionStatus"] == "FINISHED" for a in s["actionStates"]))
    assert init["lastNodeId"] == "after-cancel"
    x, y, _ = master.marks["cancel_pose"]
    assert math.hypot(init["agvPosition"]["x"] - x, init["agvPosition"]["y"] - y) < 0.02
    last = master.states[-1]
    assert last["orderId"] == "o2" and last["lastNodeId"] == "home" and not last["nodeStates"]
    assert math.hypot(res.poses[-1, 0] - 26.8, res.poses[-1, 1] - 23.6) < 0.35


def test_every_message_followed_the_schemas_and_the_stream_rules(run):
    master, _ = run
    c = master.checker.count
    assert c["state"] >= 50 and c["visualization"] > 500 and c["connection"] == 1 and c["factsheet"] == 1
    assert not [s for s in master.states if s["errors"] and any(e["errorType"] == "validationError" for e in s["errors"])]
