"""The CoLa A reader as it was before the token-cursor rewrite (commit d30a34c), kept as a test oracle.

Tests decode the same telegrams with it and with :class:`agv_runtime.drivers.lms111.values.ColaAReader` and
require identical values, and identical DecodeError offsets and messages. Not used by the runtime.
"""

from __future__ import annotations

import struct

import numpy as np

from agv_runtime.drivers.lms111.errors import DecodeError

_HEX_DIGITS = b"0123456789ABCDEFabcdef"
_HEX_LUT = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789ABCDEF"):
    _HEX_LUT[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX_LUT[_c] = 10 + _i
_UNSIGNED_MAX = {"u8": 0xFF, "byte": 0xFF, "u16": 0xFFFF, "u32": 0xFFFFFFFF}
_ARRAY_DTYPES = {8: np.uint8, 16: np.uint16, 32: np.uint32}


class ReferenceColaAReader:
    """Reads space-separated CoLa A tokens from ``buf`` beginning at byte ``pos``.

    The token boundaries are found once with numpy; offsets in errors are ``base + byte index``.
    """

    def __init__(self, buf: bytes, pos: int = 0, base: int = 0):
        self.buf = buf
        self.base = base
        arr = np.frombuffer(buf, dtype=np.uint8)
        self._arr = arr
        sp = np.flatnonzero(arr[pos:] == 0x20) + pos
        n = sp.size + 1
        self.starts = np.empty(n, dtype=np.int64)
        self.ends = np.empty(n, dtype=np.int64)
        self.starts[0] = pos
        self.starts[1:] = sp + 1
        self.ends[:-1] = sp
        self.ends[-1] = len(buf)
        self.i = 0
        if pos >= len(buf):
            self.i = n  # nothing to read

    @property
    def ntokens(self) -> int:
        return self.starts.size

    def offset(self) -> int:
        if self.i < self.starts.size:
            return self.base + int(self.starts[self.i])
        return self.base + len(self.buf)

    def _token(self, what: str) -> tuple[bytes, int]:
        i = self.i
        if i >= self.starts.size:
            raise DecodeError(self.base + len(self.buf), f"telegram ends before {what}")
        s, e = int(self.starts[i]), int(self.ends[i])
        if s == e:
            raise DecodeError(self.base + s, f"empty token (two spaces) where {what} was expected")
        self.i = i + 1
        return self.buf[s:e], s

    def _number(self, what: str) -> tuple[int, bool, int]:
        """(value, was_signed_decimal, byte offset)."""
        tok, s = self._token(what)
        if tok[:1] in (b"+", b"-"):
            digits = tok[1:]
            if not digits or not digits.isdigit():
                raise DecodeError(self.base + s, f"bad decimal number {tok!r} for {what}")
            return int(tok), True, s
        if len(tok) > 8 or tok.translate(None, _HEX_DIGITS):
            raise DecodeError(self.base + s, f"bad hex number {tok[:16]!r} for {what}")
        return int(tok, 16), False, s

    def _unsigned(self, kind: str, what: str) -> int:
        v, _, s = self._number(what)
        if not 0 <= v <= _UNSIGNED_MAX[kind]:
            raise DecodeError(self.base + s, f"{what} value {v} does not fit {kind}")
        return v

    def u8(self, what: str = "uint8") -> int:
        return self._unsigned("u8", what)

    byte = u8

    def u16(self, what: str = "uint16") -> int:
        return self._unsigned("u16", what)

    def u32(self, what: str = "uint32") -> int:
        return self._unsigned("u32", what)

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
        return struct.unpack(">f", bytes.fromhex(tok.decode()))[0]

    def string(self, what: str = "string", max_len: int | None = None) -> str:
        n, _, s = self._number(what + " length")
        if n < 0 or (max_len is not None and n > max_len):
            raise DecodeError(self.base + s, f"{what} length {n} out of range")
        if n == 0:
            return ""
        start = int(self.ends[self.i - 1]) + 1
        stop = start + n
        if stop > len(self.buf):
            raise DecodeError(self.base + start, f"telegram ends inside {what} ({n} characters declared)")
        if stop < len(self.buf) and self.buf[stop] != 0x20:
            raise DecodeError(self.base + stop, f"{what} is longer than its declared length {n}")
        text = self.buf[start:stop].decode("latin-1")
        nxt = stop + 1
        if nxt > len(self.buf):
            self.i = self.starts.size
        else:
            self.i = int(np.searchsorted(self.starts, nxt))
        return text

    def fixed(self, n: int, what: str = "characters") -> str:
        tok, s = self._token(what)
        if len(tok) != n:
            raise DecodeError(self.base + s, f"{what} must be {n} characters, got {tok[:16]!r}")
        return tok.decode("latin-1")

    def array(self, n: int, bits: int, what: str = "data") -> np.ndarray:
        """n hex tokens as unsigned ``bits``-bit values (vectorised)."""
        i = self.i
        if n == 0:
            return np.zeros(0, dtype=_ARRAY_DTYPES[bits])
        if i + n > self.starts.size:
            raise DecodeError(self.base + len(self.buf),
                              f"telegram ends inside {what} ({n} values declared, {self.starts.size - i} tokens left)")
        s = self.starts[i : i + n]
        e = self.ends[i : i + n]
        lengths = e - s
        width = bits // 4
        bad = (lengths < 1) | (lengths > width)
        if bad.any():
            k = int(np.argmax(bad))
            raise DecodeError(self.base + int(s[k]), f"{what}[{k}] is not a {bits}-bit hex value")
        cols = np.arange(width, dtype=np.int64)
        idx = e[:, None] - 1 - cols[None, :]
        use = cols[None, :] < lengths[:, None]
        digits = _HEX_LUT[self._arr[np.where(use, idx, s[:, None])]]
        if (digits[use] == 255).any():
            k = int(np.argmax(((digits == 255) & use).any(axis=1)))
            raise DecodeError(self.base + int(s[k]), f"{what}[{k}] has a non-hex character")
        digits = np.where(use, digits, 0).astype(np.uint32)
        values = (digits << (4 * cols.astype(np.uint32))[None, :]).sum(axis=1, dtype=np.uint32)
        self.i = i + n
        return values.astype(_ARRAY_DTYPES[bits])

    def at_end(self) -> bool:
        return self.i >= self.starts.size

    def expect_end(self) -> None:
        if not self.at_end():
            raise DecodeError(self.offset(), f"{self.starts.size - self.i} unexpected tokens after the last field")
