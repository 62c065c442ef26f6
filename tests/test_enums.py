"""The modes, statuses, states and events that became enums keep their wire text: logs, Zenoh
payloads, VDA 5050 and `agv sim --json` carry exactly the strings they carried as bare strings."""

from __future__ import annotations

import json
import pickle

import orjson
import pytest

from agv_runtime.drivers.cia402 import DriveState
from agv_runtime.planning.hybrid import GOAL_REACHED, TRACKING, PlannerStatus
from agv_runtime.runtime.core import CoreEvent, CoreEventKind, RuntimeMode
from agv_runtime.runtime.goal_motion import Phase

# The values the logs and payloads have always carried (a renamed value is a contract change).
WIRE = {
    RuntimeMode: {"idle", "planning", "driving", "arrived", "recovering", "failed"},
    PlannerStatus: {"idle", "tracking", "goal_reached", "no_region", "turn_to_subgoal", "replanning",
                    "recovering", "failed"},
    DriveState: {"idle", "starting", "enabled", "fault", "recovering", "stopping", "stopped"},
    Phase: {"track", "approach", "align", "done"},
}


@pytest.mark.parametrize("enum", list(WIRE), ids=lambda e: e.__name__)
def test_enum_values_are_the_wire_strings(enum):
    assert {m.value for m in enum} == WIRE[enum]
    for m in enum:
        # str(), format(), %s (as logging formats) and both JSON encoders give the bare value.
        assert str(m) == f"{m}" == "%s" % m == m.value and m == m.value  # noqa: UP031 - logging's %s
        assert json.dumps({"mode": m}) == json.dumps({"mode": m.value})
        assert orjson.dumps({"mode": [m]}) == orjson.dumps({"mode": [m.value]})  # the MCAP/Zenoh encoder
        assert enum(m.value) is m  # a logged value decodes to the member


def test_planner_status_aliases_are_the_members():
    assert GOAL_REACHED is PlannerStatus.GOAL_REACHED and TRACKING is PlannerStatus.TRACKING


def test_core_event_is_its_text_with_a_kind():
    e = CoreEvent(CoreEventKind.GOAL_REJECTED, "goal rejected: start is outside the map")
    assert e == "goal rejected: start is outside the map" and e.kind is CoreEventKind.GOAL_REJECTED
    assert json.dumps([e]) == '["goal rejected: start is outside the map"]'
    assert orjson.dumps([e]) == b'["goal rejected: start is outside the map"]'
    assert f"{e}" == str(e) == "goal rejected: start is outside the map" and type(str(e)) is str
    for protocol in range(2, pickle.HIGHEST_PROTOCOL + 1):  # worker processes get the kind too
        back = pickle.loads(pickle.dumps(e, protocol))
        assert back == e and back.kind is CoreEventKind.GOAL_REJECTED
