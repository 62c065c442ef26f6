"""SOPAS command telegrams: build and parse ``<type> <name> <params>`` in both dialects (§1.4, §2).

Command types: sRN/sRA read, sWN/sWA write, sMN/sAN method (sMA acknowledge), sEN/sEA event
(un)subscribe, sSN pushed event, sFA error. ``sFA`` carries no name: CoLa A ``sFA <hex code>``,
CoLa B ``sFA`` followed directly by a uint16 code.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

from agv_runtime.drivers.lms111.errors import DecodeError
from agv_runtime.drivers.lms111.framing import unwrap_frame, wrap_frame
from agv_runtime.drivers.lms111.values import Dialect, Param, check_dialect, encode_params, make_reader

COMMAND_TYPES = ("sRN", "sRA", "sWN", "sWA", "sMN", "sAN", "sMA", "sEN", "sEA", "sSN", "sFA", "sRI", "sWI")
REQUEST_TYPES = ("sRN", "sWN", "sMN", "sEN")
# request type -> the answer types that can close it
ANSWER_TYPES = {"sRN": ("sRA",), "sWN": ("sWA",), "sMN": ("sAN",), "sEN": ("sEA",)}


@dataclass(frozen=True)
class Telegram:
    """One parsed telegram. ``params`` are the raw parameter bytes after ``name`` and its space;
    ``params_offset`` is where they start in the bytes given to :func:`parse_telegram`."""

    kind: str
    name: str
    params: bytes
    dialect: Dialect
    params_offset: int = 0

    def reader(self):
        """A typed reader over the parameters (offsets in errors match the original bytes)."""
        return make_reader(self.dialect, self.params, 0, self.params_offset)

    @property
    def error_code(self) -> int | None:
        """The code of an ``sFA`` telegram, else None."""
        if self.kind != "sFA":
            return None
        if self.dialect == "cola-b":
            if len(self.params) != 2:
                raise DecodeError(self.params_offset, "sFA must carry a uint16 code")
            return struct.unpack(">H", self.params)[0]
        return self.reader().u16("sFA code")

    def key(self) -> tuple[str, str]:
        return self.kind, self.name


def parse_telegram(data: bytes, dialect: Dialect) -> Telegram:
    """Parse a framed telegram (or a bare body) into type, name and raw parameters."""
    body, base = unwrap_frame(data, dialect)
    kind_raw = body[:3]
    try:
        kind = kind_raw.decode("ascii")
    except UnicodeDecodeError:
        raise DecodeError(base, f"command type {kind_raw!r} is not ASCII") from None
    if kind not in COMMAND_TYPES:
        raise DecodeError(base, f"unknown command type {kind_raw!r}")
    if kind == "sFA":
        if dialect == "cola-a":
            if body[3:4] != b" ":
                raise DecodeError(base + 3, "sFA must be followed by a space and a code")
            return Telegram(kind, "", body[4:], dialect, base + 4)
        return Telegram(kind, "", body[3:], dialect, base + 3)
    if body[3:4] != b" ":
        raise DecodeError(base + 3, "command type must be followed by a space")
    sp = body.find(b" ", 4)
    name_end = len(body) if sp < 0 else sp
    name_raw = body[4:name_end]
    if not name_raw or not name_raw.isalnum():
        raise DecodeError(base + 4, f"bad command name {name_raw[:32]!r}")
    params_start = name_end + 1 if sp >= 0 else len(body)
    return Telegram(kind, name_raw.decode("ascii"), body[params_start:], dialect, base + params_start)


def build_body(kind: str, name: str, params: Sequence[Param] | bytes = (), dialect: Dialect = "cola-a",
               request: bool | None = None, trailing_space: bool | None = None) -> bytes:
    """The unframed body ``kind name params``.

    CoLa B replies keep the space after the name even without parameters (``sWA EIHstCola ``,
    real LMS111 capture); CoLa A does not, and neither do requests without parameters.
    """
    check_dialect(dialect)
    if kind not in COMMAND_TYPES:
        raise ValueError(f"unknown command type {kind!r}")
    if request is None:
        request = kind in REQUEST_TYPES
    raw = params if isinstance(params, (bytes, bytearray)) else encode_params(params, dialect, request)
    if kind == "sFA":
        return b"sFA" + (b" " + raw if dialect == "cola-a" else raw)
    head = kind.encode() + b" " + name.encode("ascii")
    if raw:
        return head + b" " + bytes(raw)
    if trailing_space is None:
        trailing_space = dialect == "cola-b" and not request
    return head + (b" " if trailing_space else b"")


def build_telegram(kind: str, name: str, params: Sequence[Param] | bytes = (), dialect: Dialect = "cola-a",
                   request: bool | None = None, trailing_space: bool | None = None) -> bytes:
    """A framed telegram ready to send."""
    return wrap_frame(build_body(kind, name, params, dialect, request, trailing_space), dialect)


def build_error(code: int, dialect: Dialect) -> bytes:
    """A framed ``sFA`` error answer."""
    if dialect == "cola-a":
        return wrap_frame(b"sFA %X" % code, dialect)
    return wrap_frame(b"sFA" + struct.pack(">H", code), dialect)

