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

from typing import Any

import orjson

_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def _fallback(value: Any) -> Any:
    # Types orjson does not know (a numpy 0-d array, a set, a custom class...) get the builders'
    # conversion to plain JSON types (imported here: the recorder's builders import this module).
    from agv_runtime.recorder.messages import to_jsonable

    return to_jsonable(value)


def dumps(value: Any) -> bytes:
    """``value`` as compact UTF-8 JSON bytes (orjson.JSONEncodeError, a TypeError, for a dict with
    non-string keys or nesting deeper than 254)."""
    return orjson.dumps(value, default=_fallback, option=_OPTIONS)
