"""The VDA 5050 order/action machine on its own: acceptance (§6.6.2 steps 1-9, §6.6.4), actions,
traversal, errors. Pure: the vehicle is a VehicleView the test writes, route checks are answered
by the test, time is passed in."""

from __future__ import annotations

import math
from typing import Optional

import orjson
import pytest

from agv_runtime.fleet.vda5050 import builders
from agv_runtime.fleet.vda5050.machine import MachineSettings, Vda5050Machine, VehicleView
from agv_runtime.fleet.vda5050.master import NodeSpec, action, instant_message, order_message
from agv_runtime.fleet.vda5050.states import ActionStatus
from agv_runtime.runtime.core import CancelGoal, CoreEvent, CoreEventKind, GoalRequest, Pause, Resume, SetPose
from agv_runtime.types import Pose2D

IDENT = builders.Identity("uagv", "v2", "agv-runtime", "r1")


class BoxMap:
    """20 m x 20 m, an obstacle block at x, y in [8, 12]."""

    map_id = "hall"

    def inside(self, x: float, y: float) -> bool:
        return 0.0 <= x <= 20.0 and 0.0 <= y <= 20.0

    def check(self, x: float, y: float) -> Optional[str]:
        if not self.inside(x, y):
            return f"position ({x:g}, {y:g}) is outside the map"
        if 8.0 <= x <= 12.0 and 8.0 <= y <= 12.0:
            return f"position ({x:g}, {y:g}) is in C-space (too close to an obstacle)"
        return None


class Rig:
    """The machine with a vehicle the test moves; route checks are answered at once (all routes
    exist unless ``no_route`` names a node)."""

    def __init__(self, x=1.0, y=1.0, theta=0.0):
        self.m = Vda5050Machine(MachineSettings(map_id="hall", state_period=1.0, visualization_period=0.1), BoxMap())
        self.t = 0.0
        self.pose = Pose2D(x, y, theta)
        self.goal: Optional[GoalRequest] = None
        self.mode = "idle"
        self.paused = False
        self.moving = False
        self.no_route: set[str] = set()
        self.headers = {"order": 0, "instantActions": 0}
        self.commands: list = []
        self.tick()

    def answer_route_checks(self) -> None:
        for c in self.m.take_route_checks():
            fails = tuple((nid, "unreachable") for _, _, nid in c.segments if nid in self.no_route)[:1]
            self.m.route_checked(c.check_id, fails)

    def tick(self, events=()) -> None:
        self.answer_route_checks()  # as the bridge does before each tick
        self.t += 0.1
        v = VehicleView(now=self.t, pose=self.pose, localization_score=0.9, v=0.3 if self.moving else 0.0,
                        cmd_v=0.3 if self.moving else 0.0, mode=self.mode, goal_request=self.goal,
                        paused=self.paused, events=tuple(events))
        self.m.tick(v)
        self.take()

    def take(self) -> list:
        cmds = list(self.m.take_commands())
        for c in cmds:
            if isinstance(c, GoalRequest):
                self.goal, self.mode = c, "driving"
            elif isinstance(c, CancelGoal):
                self.goal, self.mode = None, "idle"
            elif isinstance(c, Pause):
                self.paused = True
            elif isinstance(c, Resume):
                self.paused = False
        self.commands += cmds
        return cmds

    def send_order(self, order_id, update, nodes, horizon=0, first=0, **changes):
        msg = order_message(IDENT, self.headers["order"], order_id, update, nodes, "hall", horizon, first)
        msg.update(changes)
        self.headers["order"] += 1
        self.m.receive("order", orjson.dumps(msg))
        self.tick()
        return msg

    def instant(self, *actions):
        self.m.receive("instantActions", orjson.dumps(instant_message(IDENT, self.headers["instantActions"], actions)))
        self.headers["instantActions"] += 1
        self.take()
        self.tick()

    def arrive(self) -> None:
        """Put the vehicle on its goal and report arrival."""
        g = self.goal
        self.pose = Pose2D(g.x, g.y, g.theta if g.theta is not None else self.pose.theta)
        self.mode = "arrived"
        self.tick()

    @property
    def state(self):
        return self.m.snapshot()

    def errors(self, kind=None):
        return [e for e in self.state.errors if kind is None or e.error_type == kind]

    def status(self, action_id):
        return self.m.actions[action_id].status


ROUTE = [NodeSpec("n0", 1.0, 1.0), NodeSpec("n1", 5.0, 1.0, max_speed=0.3), NodeSpec("n2", 5.0, 5.0, theta=1.5),
         NodeSpec("n3", 15.0, 5.0), NodeSpec("n4", 15.0, 15.0)]


def test_a_new_order_is_driven_node_by_node_and_never_into_the_horizon():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:4], horizon=1)
    s = r.state
    # The first node is where the vehicle stands: traversed at once.
    assert (s.order_id, s.order_update_id, s.last_node_id, s.last_node_sequence_id) == ("o1", 0, "n0", 0)
    assert [n.node_id for n in s.node_states] == ["n1", "n2", "n3"] and [n.released for n in s.node_states] == [True, True, False]
    assert [e.edge_id for e in s.edge_states] == ["n0-n1", "n1-n2", "n2-n3"]
    g = r.goal
    assert (g.x, g.y, g.max_speed, g.theta) == (5.0, 1.0, 0.3, None)
    r.arrive()
    assert r.state.last_node_id == "n1" and [e.edge_id for e in r.state.edge_states] == ["n1-n2", "n2-n3"]
    g = r.goal
    assert (g.x, g.y, g.theta) == (5.0, 5.0, 1.5) and g.theta_tolerance == pytest.approx(0.1)
    r.arrive()
    s = r.state
    assert s.last_node_id == "n2" and s.last_node_sequence_id == 4 and [n.node_id for n in s.node_states] == ["n3"]
    assert s.new_base_request  # standing at the decision point with a horizon left
    before = len([c for c in r.commands if isinstance(c, GoalRequest)])
    for _ in range(20):
        r.tick()
    assert len([c for c in r.commands if isinstance(c, GoalRequest)]) == before  # waits at the decision point


def test_a_node_passed_within_its_deviation_range_counts_as_traversed_before_arrival():
    r = Rig()
    r.send_order("o1", 0, [ROUTE[0], NodeSpec("m", 5.0, 1.0, deviation_xy=0.5), ROUTE[3]])
    r.pose = Pose2D(4.6, 1.1, 0.0)  # 0.41 m short of m, still driving
    r.moving = True
    r.tick()
    assert r.state.last_node_id == "m" and r.goal.x == 15.0


def test_update_extends_the_order_at_the_decision_point_and_replaces_the_horizon():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:4], horizon=1)
    r.arrive()
    # Update: starts at the decision point n2 (sequenceId 4), releases n3, adds n4 as horizon.
    r.send_order("o1", 1, ROUTE[2:], horizon=1, first=4)
    s = r.state
    assert s.order_update_id == 1 and [(n.node_id, n.sequence_id, n.released) for n in s.node_states] == [
        ("n2", 4, True), ("n3", 6, True), ("n4", 8, False)]
    assert not r.errors()
    r.arrive()
    r.arrive()
    assert r.state.last_node_id == "n3" and [n.node_id for n in r.state.node_states] == ["n4"]
    # The same update again is ignored; a lower one is refused with orderUpdateError.
    r.send_order("o1", 1, ROUTE[2:], horizon=1, first=4)
    assert not r.errors() and r.state.order_update_id == 1
    r.send_order("o1", 0, ROUTE[:4], horizon=1)
    (e,) = r.errors("orderUpdateError")
    assert e.level == "WARNING" and {(x.key, x.value) for x in e.references} >= {("orderId", "o1"), ("orderUpdateId", "0")}
    assert [n.node_id for n in r.state.node_states] == ["n4"]  # the running order is untouched


def test_an_update_that_does_not_start_at_the_decision_point_is_refused():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:4], horizon=1)
    r.send_order("o1", 1, ROUTE[3:], first=6)  # starts at n3, but the base ends at n2
    (e,) = r.errors("orderUpdateError")
    assert "not at the decision point" in e.description and "'n2' sequenceId 4" in e.description
    assert r.state.order_update_id == 0 and [n.node_id for n in r.state.node_states] == ["n1", "n2", "n3"]


def test_an_update_after_the_order_is_done_continues_from_the_last_node():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:2])
    r.arrive()
    assert not r.state.node_states and r.state.last_node_id == "n1"
    r.send_order("o1", 1, ROUTE[1:3], first=2)
    assert r.state.order_update_id == 1 and [n.node_id for n in r.state.node_states] == ["n2"]


@pytest.mark.parametrize("nodes, words, kind", [
    ([NodeSpec("far", 4.0, 4.0), ROUTE[1]], "beyond its deviation range", "noRouteError"),
    ([ROUTE[0], NodeSpec("wall", 10.0, 10.0)], "C-space", "noRouteError"),
    ([ROUTE[0], NodeSpec("out", 30.0, 1.0)], "outside the map", "noRouteError"),
])
def test_a_new_order_that_cannot_be_driven_is_refused(nodes, words, kind):
    r = Rig()
    r.send_order("bad", 0, nodes)
    (e,) = r.errors(kind)
    assert words in e.description and ("orderId", "bad") in {(x.key, x.value) for x in e.references}
    assert r.state.order_id == "" and not r.state.node_states and r.goal is None


def test_unknown_map_unusable_fields_and_no_route_are_refused():
    r = Rig()
    msg = order_message(IDENT, 0, "m", 0, ROUTE[:2], "other-map")
    r.m.receive("order", orjson.dumps(msg))
    r.tick()
    (e,) = r.errors("orderError")
    assert "mapId 'other-map' is not a map on this vehicle" in e.description
    msg = order_message(IDENT, 1, "t", 0, ROUTE[:2], "hall")
    msg["edges"][0]["trajectory"] = {"degree": 1, "knotVector": [0, 0, 1, 1], "controlPoints": [{"x": 1, "y": 1}, {"x": 5, "y": 1}]}
    r.m.receive("order", orjson.dumps(msg))
    r.tick()
    assert any("edges[0].trajectory cannot be used" in x.description for x in r.errors("orderError"))
    msg = order_message(IDENT, 2, "or", 0, ROUTE[:2], "hall")
    msg["edges"][0]["orientation"] = 1.57
    r.m.receive("order", orjson.dumps(msg))
    r.tick()
    assert any("edges[0].orientation cannot be used" in x.description for x in r.errors("orderError"))
    msg = order_message(IDENT, 3, "fw", 0, ROUTE[:2], "hall")
    msg["edges"][0].update(orientation=0.0, orientationType="TANGENTIAL")
    r.m.receive("order", orjson.dumps(msg))
    r.tick()
    assert r.state.order_id == "fw"  # forwards along the edge is how it drives anyway
    r.moving = False
    r.instant(action("cancelOrder", "HARD", "c-fw"))
    r.tick()
    r.no_route = {"n1"}
    r.send_order("nr", 0, ROUTE[:2])
    (e,) = r.errors("noRouteError")
    assert "no route to node 'n1'" in e.description
    assert r.state.order_id == "fw" and r.goal is None
    # An accepted order clears the order errors (§6.6.4: reported until an order is accepted).
    r.no_route = set()
    r.send_order("ok", 0, ROUTE[:2])
    assert r.state.order_id == "ok" and not r.errors()


def test_a_malformed_order_becomes_a_validation_error_and_never_reaches_the_core():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:3])
    goals = len([c for c in r.commands if isinstance(c, GoalRequest)])
    r.m.receive("order", b'{"headerId": 5, "orderId": "o2", "nodes": 3}')
    r.tick()
    (e,) = r.errors("validationError")
    refs = {(x.key, x.value) for x in e.references}
    assert {("topic", "order"), ("headerId", "5"), ("orderId", "o2")} <= refs and "timestamp" in e.description
    r.m.receive("order", b"not json at all")
    r.tick()
    assert len(r.errors("validationError")) == 2 and "invalid JSON" in r.errors("validationError")[1].description
    assert r.state.order_id == "o1" and len([c for c in r.commands if isinstance(c, GoalRequest)]) == goals


def test_a_new_order_while_one_runs_is_refused_until_it_is_cancelled():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:3])
    r.send_order("o2", 0, [NodeSpec("x", 1.0, 1.0)])
    (e,) = r.errors("orderError")
    assert "still executes order 'o1'" in e.description and r.state.order_id == "o1"
    r.moving = True
    r.instant(action("cancelOrder", "HARD", "c1"))
    assert any(isinstance(c, CancelGoal) for c in r.commands)
    assert r.status("c1") == ActionStatus.RUNNING and not r.state.node_states  # until standstill
    assert r.state.order_id == "o1" and r.state.last_node_id == "n0"  # kept (§6.6.3)
    r.moving = False
    r.tick()
    assert r.status("c1") == ActionStatus.FINISHED
    r.send_order("o2", 0, [NodeSpec("x", 1.0, 1.0)])
    assert r.state.order_id == "o2" and not r.errors("orderError")
    assert "c1" not in r.m.actions  # action states go with a new order


def test_cancel_without_an_order_fails_with_no_order_to_cancel():
    r = Rig()
    r.instant(action("cancelOrder", "HARD", "c1"))
    assert r.status("c1") == ActionStatus.FAILED
    (e,) = r.errors("noOrderToCancel")
    assert e.level == "WARNING" and ("actionId", "c1") in {(x.key, x.value) for x in e.references}


def test_pause_finishes_at_standstill_and_resume_when_the_core_drives_again():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:3])
    r.moving = True
    r.instant(action("startPause", "HARD", "p1"))
    assert r.paused and r.status("p1") == ActionStatus.RUNNING and r.state.paused
    r.moving = False
    r.tick()
    assert r.status("p1") == ActionStatus.FINISHED and r.state.paused
    r.instant(action("startPause", "HARD", "p2"))
    assert r.status("p2") == ActionStatus.FINISHED  # idempotent
    r.instant(action("stopPause", "HARD", "s1"))
    assert not r.paused and r.status("s1") == ActionStatus.FINISHED and not r.state.paused
    assert r.state.node_states  # the order goes on


def test_instant_actions_state_factsheet_init_position_and_unknown():
    r = Rig()
    r.m.take_outbox(r.t)
    r.instant(action("stateRequest", action_id="s"), action("factsheetRequest", action_id="f"),
              action("liftFork", "SOFT", "lf", height=1.0))
    assert r.status("s") == ActionStatus.FINISHED and r.status("f") == ActionStatus.FINISHED
    assert r.status("lf") == ActionStatus.FAILED and "not supported" in r.m.actions["lf"].result
    kinds = [k for k, _ in r.m.take_outbox(r.t)]
    assert "state" in kinds and "factsheet" in kinds
    r.instant(action("initPosition", "HARD", "i1", x=3.0, y=4.0, theta=4.0, mapId="hall", lastNodeId="dock"))
    (sp,) = [c for c in r.commands if isinstance(c, SetPose)]
    assert (sp.pose.x, sp.pose.y) == (3.0, 4.0) and sp.pose.theta == pytest.approx(4.0 - 2 * math.pi)
    assert r.status("i1") == ActionStatus.RUNNING and r.state.last_node_id == "dock"
    r.pose = sp.pose
    r.tick(events=(CoreEvent(CoreEventKind.POSE_SET, "pose set to (3.00, 4.00, -2.283)"),))
    assert r.status("i1") == ActionStatus.FINISHED
    r.instant(action("initPosition", "HARD", "i2", x=3.0, y=4.0, theta=0.0, mapId="elsewhere"))
    assert r.status("i2") == ActionStatus.FAILED and "not a map on this vehicle" in r.m.actions["i2"].result
    r.instant(action("initPosition", "HARD", "i3", x=3.0, theta=0.0, mapId="hall"))
    assert r.status("i3") == ActionStatus.FAILED and "'y'" in r.m.actions["i3"].result
    r.m.receive("instantActions", b'{"actions": "x"}')
    r.tick()
    assert any(e.error_type == "validationError" and ("topic", "instantActions") in {(x.key, x.value) for x in e.references}
               for e in r.state.errors)


def test_node_actions_wait_then_run_or_fail_when_the_node_is_reached():
    r = Rig()
    nodes = [ROUTE[0], NodeSpec("n1", 5.0, 1.0, actions=(action("pick", "HARD", "pk", stationType="floor"),)),
             NodeSpec("n2", 5.0, 5.0, actions=(action("initPosition", "NONE", "ip", x=5.0, y=5.0, theta=0.0, mapId="hall"),))]
    r.send_order("o1", 0, nodes)
    assert r.status("pk") == ActionStatus.WAITING and r.status("ip") == ActionStatus.WAITING
    r.arrive()
    assert r.status("pk") == ActionStatus.FAILED and "'pick' is not supported" in r.m.actions["pk"].result
    r.arrive()
    assert r.status("ip") == ActionStatus.RUNNING  # node-scope initPosition (elevator) runs
    r.tick(events=(CoreEvent(CoreEventKind.POSE_SET, "pose set to (5.00, 5.00, 0.000)"),))
    assert r.status("ip") == ActionStatus.FINISHED


def test_a_goal_the_core_could_not_plan_is_reported_and_retried():
    r = Rig()
    r.send_order("o1", 0, ROUTE[:3])
    g = r.goal
    r.tick()  # the core took it
    r.goal, r.mode = None, "idle"  # ... and dropped it: no plan
    r.tick(events=(CoreEvent(CoreEventKind.GOAL_REJECTED, "goal rejected: goal unreachable"),))
    (e,) = r.errors("noRouteError")
    assert "goal unreachable" in e.description
    n = len([c for c in r.commands if c is g])
    for _ in range(60):
        r.tick()
    assert len([c for c in r.commands if c is g]) == n + 1  # retried after vda5050.route_retry
    assert not r.errors("noRouteError")  # the core took it again


def test_state_is_published_on_events_and_at_least_every_state_period():
    r = Rig()
    r.m.take_outbox(r.t)
    out = []
    for _ in range(25):
        r.tick()
        out += [k for k, _ in r.m.take_outbox(r.t)]
    assert 2 <= out.count("state") <= 4 and 20 <= out.count("visualization") <= 26
    r.send_order("o1", 0, ROUTE[:2])
    assert [k for k, _ in r.m.take_outbox(r.t)].count("state") == 1  # receiving an order is an event
