"""The one JSON encoder of the recorder and telemetry: compact, valid JSON, numpy-aware."""

import dataclasses
import enum
import json
import math

import numpy as np

from agv_runtime.json_wire import dumps
from agv_runtime.recorder import messages as msgs


class Mode(enum.Enum):
    TRACKING = "tracking"


@dataclasses.dataclass(frozen=True)
class Diag:
    status: Mode
    r_win: float
    ranges: np.ndarray


def test_compact_and_round_trips_floats_exactly():
    values = {"a": 0.1 + 0.2, "b": 1e-7, "c": -2.356194490192345, "d": 12345678901234, "e": [True, None, "x"]}
    wire = dumps(values)
    assert b" " not in wire
    assert json.loads(wire) == values


def test_non_finite_floats_become_null_and_stay_valid_json():
    wire = dumps({"nan": math.nan, "inf": np.float64(np.inf), "arr": np.array([1.0, np.nan, -np.inf])})
    assert json.loads(wire, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c))) == {
        "nan": None, "inf": None, "arr": [1.0, None, None]}


def test_numpy_scalars_arrays_enums_and_dataclasses():
    wire = json.loads(dumps({"i": np.int32(3), "b": np.bool_(True), "m": np.arange(4).reshape(2, 2),
                             "z": np.array(2.5), "d": Diag(Mode.TRACKING, 1.25, np.array([0.5, 1.0]))}))
    assert wire == {"i": 3, "b": True, "m": [[0, 1], [2, 3]], "z": 2.5,
                    "d": {"status": "tracking", "r_win": 1.25, "ranges": [0.5, 1.0]}}


def test_recorder_encode_matches_the_standard_library_reading():
    body = msgs.velocity_command(msgs.VelocityCommand(0.4, -0.1), 12.5, 1_700_000_000_123_456_789)
    assert json.loads(msgs.encode(body)) == json.loads(json.dumps(body))
