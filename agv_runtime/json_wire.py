"""Compact UTF-8 JSON for everything the runtime writes or sends (MCAP messages, Zenoh payloads).

orjson (a compiled encoder, 5-10x faster than the standard library's) because the recorder and
the telemetry publisher encode ~450 messages/s between control ticks, a scan with 541 ranges
among them, and that encoding is a measurable share of the runtime's CPU budget.

Output: no spaces, floats in their shortest round-trip form, numpy scalars and arrays as
numbers and lists. JSON has no NaN or infinity: they are written as ``null`` (the builders
already turn non-finite values into None where a field has a meaning for them), so every
payload stays valid JSON.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import orjson

_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def to_jsonable(value: Any) -> Any:
    """Plain JSON types from dataclasses, enums, numpy scalars/arrays, tuples; non-finite floats
    become None (JSON has no NaN); bytes become base64 text."""
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, enum.Enum):
        return to_jsonable(value.value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not f.name.startswith("_")}
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            return to_jsonable(value.astype(object).tolist())
        return value.tolist()
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, Iterable):
        return [to_jsonable(v) for v in value]
    return str(value)


def _fallback(value: Any) -> Any:
    # Types orjson does not know (a numpy 0-d array, a set, a custom class...).
    return to_jsonable(value)


def dumps(value: Any) -> bytes:
    """``value`` as compact UTF-8 JSON bytes (orjson.JSONEncodeError, a TypeError, for a dict with
    non-string keys or nesting deeper than 254)."""
    return orjson.dumps(value, default=_fallback, option=_OPTIONS)
