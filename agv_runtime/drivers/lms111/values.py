"""SOPAS parameter values in both dialects: typed readers and writers (lms111.md §1.2, §1.3).

CoLa A (ASCII): tokens separated by one space; numbers in replies are uppercase hex without
leading zeros (signed values as 32-bit two's complement), in requests hex or signed decimal
(``+5000``, ``-450000``); REAL is the 8-hex-digit IEEE-754 pattern; a string is ``<len> <chars>``
and the chars may contain spaces; a "byte" field (output channel, access level) is two hex digits.
CoLa B (binary): big-endian integers and REALs, a string is uint16 length + chars.

Readers and writers share one interface, so a telegram layout is written once for both
dialects. Arrays are converted with numpy, never per value in Python.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from agv_runtime.drivers.lms111.errors import DecodeError

Dialect = str  # "cola-a" | "cola-b"
DIALECTS = ("cola-a", "cola-b")

_HEX_DIGITS = b"0123456789ABCDEFabcdef"
_HEX_UPPER = np.frombuffer(b"0123456789ABCDEF", dtype=np.uint8)
# ASCII byte -> hex digit value, 255 for anything else.
_HEX_LUT = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX_LUT[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX_LUT[_c] = 10 + _i

# bytes.translate table: hex digit -> its value, space -> 0, anything else -> 255.
_DIGIT_TABLE = _HEX_LUT.tobytes()[:0x20] + b"\x00" + _HEX_LUT.tobytes()[0x21:]
_HEX_DIGITS_AND_SPACE = _HEX_DIGITS + b" "
# Per array width in hex digits: digit offsets from a token's end (column), place values.
_RIGHT_ALIGN = {w: (np.arange(w, dtype=np.int64) - w)[:, None] for w in (2, 4, 8)}
_PLACE_VALUES: dict[int, np.ndarray] = {
    w: (16 ** np.arange(w - 1, -1, -1)).astype(dt) for w, dt in ((2, np.uint8), (4, np.uint16), (8, np.uint32))}
_F32 = struct.Struct(">f")

_UNSIGNED_MAX = {"u8": 0xFF, "byte": 0xFF, "u16": 0xFFFF, "u32": 0xFFFFFFFF}
_ARRAY_DTYPES = {8: np.uint8, 16: np.uint16, 32: np.uint32}


def check_dialect(dialect: str) -> str:
    if dialect not in DIALECTS:
        raise ValueError(f"unknown CoLa dialect {dialect!r} (expected 'cola-a' or 'cola-b')")
    return dialect


class Param(NamedTuple):
    """One typed parameter for a writer: kind is u8, byte, u16, u32, i32, real, string or fixed."""

    kind: str
    # int for the integer kinds, float for real, str for string and fixed; the constructors
    # below give each kind its type, the writers dispatch on ``kind``.
    value: Any


def u8(v: int) -> Param:
    return Param("u8", int(v))


def byte(v: int) -> Param:
    return Param("byte", int(v))


def u16(v: int) -> Param:
    return Param("u16", int(v))


def u32(v: int) -> Param:
    return Param("u32", int(v))


def i32(v: int) -> Param:
    return Param("i32", int(v))


def real(v: float) -> Param:
    return Param("real", float(v))


def string(s: str) -> Param:
    return Param("string", str(s))


def fixed(s: str) -> Param:
    """Fixed-length characters without a length prefix (channel content ``DIST1``)."""
    return Param("fixed", str(s))


# ---------------------------------------------------------------- writers


class ColaAWriter:
    """Builds a CoLa A parameter list. ``request`` selects the request number style."""

    def __init__(self, request: bool = False):
        self.request = request
        self.parts: list[bytes] = []

    def put(self, p: Param) -> None:
        kind, v = p
        if kind == "byte":
            _check_unsigned(v, kind)
            self.parts.append(b"%02X" % v)
        elif kind in ("u8", "u16", "u32"):
            _check_unsigned(v, kind)
            self.parts.append(b"%X" % v)
        elif kind == "i32":
            if not -(2**31) <= v < 2**31:
                raise ValueError(f"i32 value {v} out of range")
            self.parts.append((b"%+d" % v) if self.request else (b"%X" % (v & 0xFFFFFFFF)))
        elif kind == "real":
            self.parts.append(struct.pack(">f", v).hex().upper().encode())
        elif kind == "string":
            raw = v.encode("latin-1")
            self.parts.append((b"%+d" % len(raw)) if self.request else (b"%X" % len(raw)))
            if raw:
                self.parts.append(raw)
        elif kind == "fixed":
            self.parts.append(v.encode("latin-1"))
        else:
            raise ValueError(f"unknown parameter kind {kind!r}")

    def put_array(self, values: np.ndarray, bits: int) -> None:
        values = np.asarray(values)
        if values.size:
            self.parts.append(format_hex_tokens(values, bits))

    def getvalue(self) -> bytes:
        return b" ".join(self.parts)


class ColaBWriter:
    """Builds a CoLa B (big-endian binary) parameter block."""

    def __init__(self, request: bool = False):
        self.buf = bytearray()

    def put(self, p: Param) -> None:
        kind, v = p
        if kind in ("u8", "byte"):
            _check_unsigned(v, kind)
            self.buf.append(v)
        elif kind == "u16":
            _check_unsigned(v, kind)
            self.buf += struct.pack(">H", v)
        elif kind == "u32":
            _check_unsigned(v, kind)
            self.buf += struct.pack(">I", v)
        elif kind == "i32":
            self.buf += struct.pack(">i", v)
        elif kind == "real":
            self.buf += struct.pack(">f", v)
        elif kind == "string":
            raw = v.encode("latin-1")
            self.buf += struct.pack(">H", len(raw)) + raw
        elif kind == "fixed":
            self.buf += v.encode("latin-1")
        else:
            raise ValueError(f"unknown parameter kind {kind!r}")

    def put_array(self, values: np.ndarray, bits: int) -> None:
        dt = {8: ">u1", 16: ">u2", 32: ">u4"}[bits]
        arr = np.asarray(values)
        if arr.size and (arr.min() < 0 or arr.max() >= 2**bits):
            raise ValueError(f"array value out of range for {bits} bits")
        self.buf += arr.astype(dt).tobytes()

    def getvalue(self) -> bytes:
        return bytes(self.buf)


def make_writer(dialect: Dialect, request: bool = False):
    return ColaAWriter(request) if check_dialect(dialect) == "cola-a" else ColaBWriter(request)


def encode_params(params: Sequence[Param], dialect: Dialect, request: bool = False) -> bytes:
    w = make_writer(dialect, request)
    for p in params:
        w.put(p)
    return w.getvalue()


def _check_unsigned(v: int, kind: str) -> None:
    if not 0 <= v <= _UNSIGNED_MAX[kind]:
        raise ValueError(f"{kind} value {v} out of range")


def format_hex_tokens(values: np.ndarray, bits: int = 16) -> bytes:
    """Space-separated uppercase hex without leading zeros, vectorised (CoLa A data arrays)."""
    v = np.asarray(values).astype(np.uint64)
    if v.size and int(v.max()) >= 2**bits:
        raise ValueError(f"array value out of range for {bits} bits")
    max_digits = bits // 4
    nd = np.ones(v.shape, dtype=np.int64)
    for k in range(1, max_digits):
        nd += v >= (1 << (4 * k))
    starts = np.cumsum(nd + 1) - (nd + 1)
    out = np.full(int(nd.sum() + v.size - 1), 0x20, dtype=np.uint8)
    for k in range(max_digits):  # loop over digit positions, not over values
        m = nd > k
        shift = (4 * (nd[m] - 1 - k)).astype(np.uint64)
        out[starts[m] + k] = _HEX_UPPER[((v[m] >> shift) & np.uint64(0xF)).astype(np.intp)]
    return out.tobytes()


# ---------------------------------------------------------------- readers


class ColaBReader:
    """Reads big-endian values from ``buf`` starting at ``pos``; offsets in errors are ``base + pos``."""

    def __init__(self, buf: bytes, pos: int = 0, base: int = 0):
        self.buf = buf
        self.pos = pos
        self.base = base

    def _need(self, n: int, what: str) -> int:
        p = self.pos
        if p + n > len(self.buf):
            raise DecodeError(self.base + p, f"telegram ends inside {what} ({n} bytes needed, {len(self.buf) - p} left)")
        self.pos = p + n
        return p

    def u8(self, what: str = "uint8") -> int:
        return self.buf[self._need(1, what)]

    byte = u8

    def u16(self, what: str = "uint16") -> int:
        return struct.unpack_from(">H", self.buf, self._need(2, what))[0]

    def u32(self, what: str = "uint32") -> int:
        return struct.unpack_from(">I", self.buf, self._need(4, what))[0]

    def i32(self, what: str = "int32") -> int:
        return struct.unpack_from(">i", self.buf, self._need(4, what))[0]

    def real(self, what: str = "REAL") -> float:
        return struct.unpack_from(">f", self.buf, self._need(4, what))[0]

    def string(self, what: str = "string", max_len: int | None = None) -> str:
        n = self.u16(what + " length")
        if max_len is not None and n > max_len:
            raise DecodeError(self.base + self.pos - 2, f"{what} length {n} exceeds {max_len}")
        p = self._need(n, what)
        return self.buf[p : p + n].decode("latin-1")

    def fixed(self, n: int, what: str = "characters") -> str:
        p = self._need(n, what)
        return self.buf[p : p + n].decode("latin-1")

    def array(self, n: int, bits: int, what: str = "data") -> np.ndarray:
        size = bits // 8
        p = self._need(n * size, what)
        dt = {8: ">u1", 16: ">u2", 32: ">u4"}[bits]
        return np.frombuffer(self.buf, dtype=dt, count=n, offset=p).astype(_ARRAY_DTYPES[bits])

    def offset(self) -> int:
        return self.base + self.pos

    def at_end(self) -> bool:
        return self.pos >= len(self.buf)

    def expect_end(self) -> None:
        if self.pos != len(self.buf):
            raise DecodeError(self.base + self.pos, f"{len(self.buf) - self.pos} unexpected bytes after the last field")


class ColaAReader:
    """Reads space-separated CoLa A tokens from ``buf`` beginning at byte ``pos``.

    A byte cursor: ``_p`` is where the next token starts (``len(buf) + 1`` once the last token
    is consumed), so a scalar field costs one ``find`` and a slice and an error's offset is
    ``base + _p``, exact with no token table. Data arrays are decoded with numpy over their
    contiguous byte region. The token model is that of ``buf[pos:].split(b" ")`` (no tokens
    when ``pos >= len(buf)``): two spaces make an empty token, which every field rejects.
    """

    def __init__(self, buf: bytes, pos: int = 0, base: int = 0):
        self.buf = buf
        self.base = base
        self._n = len(buf)
        self._p = pos if pos < len(buf) else len(buf) + 1

    def _tokens_left(self) -> int:
        p = self._p
        return 0 if p > self._n else self.buf.count(b" ", p) + 1

    def offset(self) -> int:
        return self.base + min(self._p, self._n)

    def _token(self, what: str) -> tuple[bytes, int]:
        p = self._p
        n = self._n
        if p > n:
            raise DecodeError(self.base + n, f"telegram ends before {what}")
        e = self.buf.find(b" ", p)
        if e < 0:
            e = n
        if e == p:  # two spaces, or a trailing space (an empty last token)
            raise DecodeError(self.base + p, f"empty token (two spaces) where {what} was expected")
        self._p = e + 1
        return self.buf[p:e], p

    def _number(self, what: str) -> tuple[int, bool, int]:
        """(value, was_signed_decimal, byte offset)."""
        tok, s = self._token(what)
        c = tok[0]
        if c == 0x2B or c == 0x2D:  # "+" / "-": a signed decimal (requests)
            digits = tok[1:]
            if not digits or not digits.isdigit():
                raise DecodeError(self.base + s, f"bad decimal number {tok!r} for {what}")
            return int(tok), True, s
        if len(tok) > 8 or tok.translate(None, _HEX_DIGITS):
            raise DecodeError(self.base + s, f"bad hex number {tok[:16]!r} for {what}")
        return int(tok, 16), False, s

    def _unsigned(self, limit: int, kind: str, what: str) -> int:
        # _token and _number inlined for the common case (an uppercase hex reply token): this is
        # called ~35 times per scan telegram.
        p = self._p
        buf = self.buf
        e = buf.find(b" ", p)
        if e < 0:
            e = self._n
        tok = buf[p:e]
        if e <= p or tok[0] == 0x2B or tok[0] == 0x2D or len(tok) > 8 or tok.translate(None, _HEX_DIGITS):
            v, _, s = self._number(what)  # the exact errors, and signed decimals
        else:
            self._p = e + 1
            v = int(tok, 16)
            s = p
        if not 0 <= v <= limit:
            raise DecodeError(self.base + s, f"{what} value {v} does not fit {kind}")
        return v

    def u8(self, what: str = "uint8") -> int:
        return self._unsigned(0xFF, "u8", what)

    byte = u8

    def u16(self, what: str = "uint16") -> int:
        return self._unsigned(0xFFFF, "u16", what)

    def u32(self, what: str = "uint32") -> int:
        return self._unsigned(0xFFFFFFFF, "u32", what)

    def i32(self, what: str = "int32") -> int:
        v, decimal, s = self._number(what)
        if decimal:
            if not -(2**31) <= v < 2**31:
                raise DecodeError(self.base + s, f"{what} value {v} does not fit int32")
            return v
        return v - (1 << 32) if v >= (1 << 31) else v

    def real(self, what: str = "REAL") -> float:
        tok, s = self._token(what)
        if len(tok) != 8 or tok.translate(None, _HEX_DIGITS):
            raise DecodeError(self.base + s, f"{what} must be 8 hex digits, got {tok[:16]!r}")
        return _F32.unpack(int(tok, 16).to_bytes(4, "big"))[0]

    def string(self, what: str = "string", max_len: int | None = None) -> str:
        n, _, s = self._number(what + " length")
        if n < 0 or (max_len is not None and n > max_len):
            raise DecodeError(self.base + s, f"{what} length {n} out of range")
        if n == 0:
            return ""
        start = self._p  # one past the length token's end (len(buf) + 1 if it was the last)
        stop = start + n
        size = self._n
        if stop > size:
            raise DecodeError(self.base + start, f"telegram ends inside {what} ({n} characters declared)")
        if stop < size and self.buf[stop] != 0x20:
            raise DecodeError(self.base + stop, f"{what} is longer than its declared length {n}")
        self._p = stop + 1
        return self.buf[start:stop].decode("latin-1")

    def fixed(self, n: int, what: str = "characters") -> str:
        tok, s = self._token(what)
        if len(tok) != n:
            raise DecodeError(self.base + s, f"{what} must be {n} characters, got {tok[:16]!r}")
        return tok.decode("latin-1")

    def array(self, n: int, bits: int, what: str = "data") -> np.ndarray:
        """n hex tokens as unsigned ``bits``-bit values (vectorised over the tokens' bytes).

        Errors, in this order: too few tokens left (offset: end of telegram), the first token
        that is empty or longer than ``bits // 4`` digits, the first token with a non-hex byte.
        """
        dtype = _ARRAY_DTYPES[bits]
        if n == 0:
            return np.zeros(0, dtype=dtype)
        p = self._p
        size = self._n
        width = bits // 4
        if p > size:
            raise DecodeError(self.base + size, f"telegram ends inside {what} ({n} values declared, 0 tokens left)")
        arr = np.frombuffer(self.buf, dtype=np.uint8)
        # n valid tokens and their separators fit in n * (width + 1) bytes; look further only
        # when they do not (a token too long, or the telegram ends inside the array).
        limit = min(size, p + n * (width + 1))
        sp = (arr[p:limit] == 0x20).nonzero()[0]
        if sp.size < n and limit < size:
            limit = size
            sp = (arr[p:] == 0x20).nonzero()[0]
        if sp.size < n - 1:
            raise DecodeError(self.base + size, f"telegram ends inside {what} ({n} values declared, {sp.size + 1} tokens left)")
        end = int(sp[n - 1]) if sp.size >= n else limit - p  # region end, relative to p
        # starts[k]: where token k starts, relative to p; starts[n] = end + 1.
        starts = np.empty(n + 1, dtype=np.int64)
        starts[0] = 0
        np.add(sp[: n - 1], 1, out=starts[1:n])
        starts[n] = end + 1
        spans = starts[1:] - starts[:-1]  # token length + 1
        if np.minimum.reduce(spans) < 2 or np.maximum.reduce(spans) > width + 1:
            k = int(np.argmax((spans < 2) | (spans > width + 1)))
            raise DecodeError(self.base + p + int(starts[k]), f"{what}[{k}] is not a {bits}-bit hex value")
        region = self.buf[p : p + end]
        if region.translate(None, _HEX_DIGITS_AND_SPACE):
            bad = int(np.argmax(np.frombuffer(region.translate(_DIGIT_TABLE), dtype=np.uint8) == 255))
            k = int(np.searchsorted(starts, bad, side="right")) - 1
            raise DecodeError(self.base + p + int(starts[k]), f"{what}[{k}] has a non-hex character")
        # Digit values, with the separator before each token as a 0 (index 0 stands for the one
        # before the first token). Right-aligned digit c of token k (c = width - 1 the last) is
        # at index starts[k + 1] - width + c; indices before the token are clamped onto its
        # separator, which gives the leading zeros.
        digits = np.frombuffer((b" " + region).translate(_DIGIT_TABLE), dtype=np.uint8)
        idx = _RIGHT_ALIGN[width] + starts[1:]  # (width, n)
        np.maximum(idx, starts[:-1], out=idx)
        values = _PLACE_VALUES[width] @ digits.take(idx)
        self._p = p + end + 1
        return values.astype(dtype, copy=False)

    def at_end(self) -> bool:
        return self._p > self._n

    def expect_end(self) -> None:
        if not self.at_end():
            raise DecodeError(self.offset(), f"{self._tokens_left()} unexpected tokens after the last field")


def make_reader(dialect: Dialect, buf: bytes, pos: int = 0, base: int = 0):
    if check_dialect(dialect) == "cola-a":
        return ColaAReader(buf, pos, base)
    return ColaBReader(buf, pos, base)
