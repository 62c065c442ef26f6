"""CoLa A reader: same values, same DecodeError offsets and messages as the pre-rewrite reader.

Two kinds of evidence: (1) differential, the reference reader of ``cola_a_reference`` (the code
before the cursor rewrite) and today's reader on the same random, mutated and real telegrams;
(2) hand-injected faults whose byte offset the test works out itself from where it put them.
"""

from __future__ import annotations

import struct
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from cola_a_reference import ReferenceColaAReader
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import agv_runtime.drivers.lms111.scandata as scandata
from agv_runtime.drivers.lms111.errors import DecodeError
from agv_runtime.drivers.lms111.framing import wrap_frame
from agv_runtime.drivers.lms111.scandata import (
    Channel,
    DeviceTime,
    Encoder,
    EventInfo,
    Position,
    ScanData,
    decode_scandata,
    encode_scandata,
)
from agv_runtime.drivers.lms111.values import ColaAReader

SAMPLES = Path(__file__).parent / "data" / "lms111_samples"
ASCII_SAMPLES = sorted(p.name for p in SAMPLES.iterdir() if p.suffix == ".txt" and "startup" not in p.name)


@contextmanager
def reference_reader():
    """decode_scandata with the pre-rewrite CoLa A reader."""
    with mock.patch.object(scandata, "make_reader", lambda dialect, buf, pos=0, base=0: ReferenceColaAReader(buf, pos, base)):
        yield


def outcome(fn):
    """The value, or ("error", offset, reason) for a DecodeError (anything else propagates)."""
    try:
        return fn()
    except DecodeError as exc:
        return ("error", exc.offset, exc.reason)


def decode_both(frame: bytes):
    new = outcome(lambda: decode_scandata(frame, "cola-a"))
    with reference_reader():
        old = outcome(lambda: decode_scandata(frame, "cola-a"))
    return new, old


def token_starts(frame: bytes) -> list[int]:
    """Byte offset in a framed telegram (STX at 0) of every space-separated token of its body."""
    out, pos = [], 1
    for tok in frame[1:-1].split(b" "):
        out.append(pos)
        pos += len(tok) + 1
    return out


# ---------------------------------------------------------------- strategies

u8s = st.integers(0, 0xFF)
u16s = st.integers(0, 0xFFFF)
u32s = st.integers(0, 0xFFFFFFFF)
i32s = st.integers(-(2**31), 2**31 - 1)
reals = st.floats(width=32, allow_nan=False, allow_infinity=False)


def values(bits: int):
    """Values of every hex length (1 to bits // 4 digits), so tokens are "0", "2B3", "FFFF" ..."""
    return st.integers(1, bits // 4).flatmap(lambda d: st.integers(0 if d == 1 else 16 ** (d - 1), 16**d - 1))


@st.composite
def channel(draw, bits: int, prefix: str):
    n = draw(st.integers(0, 60))
    data = np.array(draw(st.lists(values(bits), min_size=n, max_size=n)), dtype=np.uint16 if bits == 16 else np.uint8)
    return Channel(f"{prefix}{draw(st.integers(1, 5))}", draw(reals), draw(reals), draw(i32s), draw(u16s), data, bits)


@st.composite
def scans(draw):
    text = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), min_size=1, max_size=16).filter(
        lambda s: s[0] != " " and s[-1] != " ")
    return ScanData(
        command_type=draw(st.sampled_from(["sSN", "sRA"])), version=draw(u16s), device_number=draw(u16s),
        serial_number=draw(u32s), device_status=(draw(u8s), draw(u8s)), telegram_counter=draw(u16s),
        scan_counter=draw(u16s), time_since_startup_us=draw(u32s), time_of_transmission_us=draw(u32s),
        digital_inputs=(draw(u8s), draw(u8s)), digital_outputs=(draw(u8s), draw(u8s)), reserved=draw(u16s),
        scan_frequency=draw(u32s), measurement_frequency=draw(u32s),
        encoders=tuple(Encoder(draw(u32s), draw(u16s)) for _ in range(draw(st.integers(0, 2)))),
        channels16=tuple(draw(st.lists(channel(16, "DIST"), min_size=1, max_size=3))),
        channels8=tuple(draw(st.lists(channel(8, "RSSI"), max_size=2))),
        position=draw(st.none() | st.builds(Position, reals, reals, reals, reals, reals, reals, u8s)),
        device_name=draw(st.none() | text), comment=draw(st.none() | text),
        device_time=draw(st.none() | st.builds(DeviceTime, u16s, u8s, u8s, u8s, u8s, u8s, u32s)),
        event=draw(st.none() | st.builds(EventInfo, st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ", min_size=4, max_size=4),
                                         u32s, u32s, i32s)),
    )


def simple_scan(data16, data8=None, **kw) -> ScanData:
    ch16 = (Channel("DIST1", 1.0, 0.0, -450000, 5000, np.asarray(data16, dtype=np.uint16)),)
    ch8 = () if data8 is None else (Channel("RSSI1", 1.0, 0.0, -450000, 5000, np.asarray(data8, dtype=np.uint8), 8),)
    return ScanData(channels16=ch16, channels8=ch8, **kw)


# ---------------------------------------------------------------- round trips, differential


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scans())
def test_random_scans_round_trip_like_the_reference(s):
    frame = encode_scandata(s, "cola-a")
    new, old = decode_both(frame)
    assert new == s
    assert old == s
    for ch in new.channels:
        assert ch.data.dtype == (np.uint16 if ch.bits == 16 else np.uint8)


# Bytes a fault is made of: hex digits of both cases, signs, separators, junk and control bytes.
FAULT_BYTES = st.sampled_from([b"0", b"7", b"F", b"a", b"G", b"x", b"+", b"-", b" ", b"  ", b"\t", b"\x00", b"\xff", b""])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scans(), st.data())
def test_mutated_telegrams_fail_exactly_like_the_reference(s, data):
    body = bytearray(encode_scandata(s, "cola-a")[1:-1])
    for _ in range(data.draw(st.integers(1, 3))):
        pos = data.draw(st.integers(0, len(body)))
        how = data.draw(st.sampled_from(["replace", "insert", "delete"]))
        piece = data.draw(FAULT_BYTES)
        if how == "replace":
            body[pos : pos + 1] = piece
        elif how == "insert":
            body[pos:pos] = piece
        else:
            del body[pos : pos + data.draw(st.integers(1, 6))]
    if data.draw(st.booleans()):
        body = body[: data.draw(st.integers(0, len(body)))]
    for frame in (wrap_frame(bytes(body), "cola-a"), bytes(body)):
        new, old = decode_both(frame)
        assert new == old


@pytest.mark.parametrize("name", ASCII_SAMPLES)
def test_real_captures_decode_like_the_reference(name):
    body = (SAMPLES / name).read_bytes().rstrip(b"\r\n")
    new, old = decode_both(body)
    assert isinstance(new, ScanData) and new == old
    # Faults at a few spread positions of the real telegram behave the same too.
    rng = np.random.default_rng(len(body))
    for pos in rng.integers(0, len(body), 40):
        for piece in (b"G", b" ", b"", b"12345"):
            new, old = decode_both(wrap_frame(body[:pos] + piece + body[pos + 1 :], "cola-a"))
            assert new == old


# Reader level (commands, Telegram.reader()): any field sequence over any token soup.
TOKENS = st.sampled_from([b"0", b"1", b"7F", b"FF", b"100", b"FFFF", b"10000", b"FFFFFFFF", b"100000000",
                          b"+5000", b"-450000", b"+", b"-", b"+1a", b"3F800000", b"3f80000", b"abc", b"DIST1",
                          b"G", b"x", b"0x10", b" 1", b"", b"1_0", b"\t1", b"\xff"])
FIELDS = st.sampled_from(["u8", "u16", "u32", "i32", "real", "string", "string4", "fixed5", "array16", "array8",
                          "array32", "offset", "at_end", "expect_end"])


def read_field(r, field: str, n: int):
    if field == "real":
        return struct.pack(">d", r.real("f"))  # bit pattern: NaN payloads compare too
    if field in ("u8", "u16", "u32", "i32"):
        return getattr(r, field)("f")
    if field == "string":
        return r.string("s")
    if field == "string4":
        return r.string("s", 4)
    if field == "fixed5":
        return r.fixed(5, "c")
    if field.startswith("array"):
        a = r.array(n, int(field[5:]), "d")
        return (str(a.dtype), a.tolist())
    return getattr(r, field)()


@settings(max_examples=400, deadline=None)
@given(st.lists(TOKENS, max_size=12), st.booleans(), st.integers(0, 3), st.integers(0, 20),
       st.lists(st.tuples(FIELDS, st.integers(0, 5)), min_size=1, max_size=10))
def test_reader_fields_match_the_reference(tokens, trailing_space, pos, base, fields):
    buf = b" ".join(tokens) + (b" " if trailing_space else b"")
    new, old = ColaAReader(buf, pos, base), ReferenceColaAReader(buf, pos, base)
    for field, n in fields:  # carries on after an error: the cursor must agree there too
        assert outcome(partial(read_field, new, field, n)) == outcome(partial(read_field, old, field, n)), (field, n)


# ---------------------------------------------------------------- injected faults, offsets worked out here


def data_token_index(frame: bytes, content: bytes = b"DIST1") -> int:
    """Index (in the body's tokens) of the first data value of channel ``content``."""
    return frame[1:-1].split(b" ").index(content) + 6


def replace_token(frame: bytes, index: int, new: bytes) -> bytes:
    toks = frame[1:-1].split(b" ")
    toks[index] = new
    return wrap_frame(b" ".join(toks), "cola-a")


def expect_error(frame: bytes, offset: int, reason: str) -> None:
    with pytest.raises(DecodeError) as exc:
        decode_scandata(frame, "cola-a")
    assert (exc.value.offset, exc.value.reason) == (offset, reason)
    with reference_reader(), pytest.raises(DecodeError) as exc:
        decode_scandata(frame, "cola-a")
    assert (exc.value.offset, exc.value.reason) == (offset, reason)


DATA = [0, 0x2B3, 0xFFFF, 5, 0x10, 0xABC, 0x1000, 3, 0xFF, 0x7]


def test_variable_length_and_lowercase_hex_tokens_decode():
    frame = encode_scandata(simple_scan(DATA, [0, 0xF, 0x10, 0xFF]), "cola-a")
    assert b" 0 2B3 FFFF 5 10 ABC 1000 3 FF 7 " in frame
    s = decode_scandata(frame, "cola-a")
    assert s.channel("DIST1").data.tolist() == DATA and s.channel("RSSI1").data.tolist() == [0, 0xF, 0x10, 0xFF]
    k = data_token_index(frame)
    lower = replace_token(replace_token(frame, k + 1, b"2b3"), k + 5, b"abc")
    assert decode_scandata(lower, "cola-a").channel("DIST1").data.tolist() == DATA


@pytest.mark.parametrize("value", range(len(DATA)))
@pytest.mark.parametrize("bad", [b"G", b"x", b"\t", b"-", b"\xff"])
def test_non_hex_byte_inside_a_data_token(value, bad):
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    k = data_token_index(frame) + value
    start = token_starts(frame)[k]
    tok = frame[1:-1].split(b" ")[k]
    where = len(tok) // 2
    broken = frame[: start + where] + bad + frame[start + where + 1 :]
    expect_error(broken, start, f"DIST1 data[{value}] has a non-hex character")


def test_first_bad_data_token_is_reported_and_length_errors_come_first():
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    k = data_token_index(frame)
    starts = token_starts(frame)
    two_bad = replace_token(replace_token(frame, k + 3, b"G"), k + 7, b"Z")
    expect_error(two_bad, starts[k + 3], "DIST1 data[3] has a non-hex character")
    # An over-long token later in the array is reported before a non-hex one earlier.
    both = replace_token(replace_token(frame, k + 2, b"G"), k + 8, b"10000")
    expect_error(both, token_starts(both)[k + 8], "DIST1 data[8] is not a 16-bit hex value")


@pytest.mark.parametrize("value", [0, 4, len(DATA) - 1])
def test_over_long_data_tokens(value):
    frame = encode_scandata(simple_scan(DATA, [1, 2, 3]), "cola-a")
    k = data_token_index(frame) + value
    broken = replace_token(frame, k, b"10000")  # five digits in a 16-bit array
    expect_error(broken, token_starts(broken)[k], f"DIST1 data[{value}] is not a 16-bit hex value")
    k8 = data_token_index(frame, b"RSSI1") + 1
    broken = replace_token(frame, k8, b"100")  # three digits in an 8-bit array
    expect_error(broken, token_starts(broken)[k8], "RSSI1 data[1] is not a 8-bit hex value")


@pytest.mark.parametrize("value", [0, 3, len(DATA) - 1])
def test_double_space_in_the_data(value):
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    k = data_token_index(frame) + value
    at = token_starts(frame)[k]
    broken = frame[:at] + b" " + frame[at:]  # "x  tok": the empty token between the spaces starts at `at`
    expect_error(broken, at, f"DIST1 data[{value}] is not a 16-bit hex value")


def test_double_space_in_the_header():
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    at = token_starts(frame)[4]  # an extra space where the serial number starts
    expect_error(frame[:at] + b" " + frame[at:], at, "empty token (two spaces) where serial number was expected")


@pytest.mark.parametrize("kept", [0, 1, 6, len(DATA) - 1])
def test_telegram_truncated_inside_the_data(kept):
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    k = data_token_index(frame)
    toks = frame[1:-1].split(b" ")
    cut = wrap_frame(b" ".join(toks[: k + kept]), "cola-a")  # the first `kept` values survive
    etx = len(cut) - 1
    expect_error(cut, etx, f"telegram ends inside DIST1 data ({len(DATA)} values declared, {kept} tokens left)")


def test_telegram_truncated_in_the_header_and_trailer():
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    toks = frame[1:-1].split(b" ")
    cut = wrap_frame(b" ".join(toks[:5]), "cola-a")
    expect_error(cut, len(cut) - 1, "telegram ends before device status")
    cut = wrap_frame(b" ".join(toks[:-1]), "cola-a")
    expect_error(cut, len(cut) - 1, "telegram ends before event flag")


@pytest.mark.parametrize("garbage,count", [(b" 0", 1), (b" ZZ 1", 2), (b" ", 1), (b" 0 ", 2)])
def test_trailing_tokens(garbage, count):
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    broken = frame[:-1] + garbage + b"\x03"
    expect_error(broken, len(frame) - 1 + 1, f"{count} unexpected tokens after the last field")


def test_header_number_strictness():
    frame = encode_scandata(simple_scan(DATA), "cola-a")
    starts = token_starts(frame)
    # token 2 = version (u16), 4 = serial (u32); data count is token data_token_index - 1
    for tok, reason in [(b"+12", None), (b"-3", "version value -3 does not fit u16"),
                        (b"10000", "version value 65536 does not fit u16"), (b"1G", "bad hex number b'1G' for version"),
                        (b"+", "bad decimal number b'+' for version"), (b"0x1", "bad hex number b'0x1' for version"),
                        (b"123456789", "bad hex number b'123456789' for version")]:
        broken = replace_token(frame, 2, tok)
        if reason is None:
            assert decode_scandata(broken, "cola-a").version == 12
        else:
            expect_error(broken, starts[2], reason)
    k = data_token_index(frame)
    broken = replace_token(frame, k - 5, b"3F80000")  # scale factor: a REAL is exactly 8 hex digits
    expect_error(broken, starts[k - 5], "DIST1 scale factor must be 8 hex digits, got b'3F80000'")
    broken = replace_token(frame, k - 3, b"-450000")  # start angle as a signed decimal is accepted
    assert decode_scandata(broken, "cola-a").channel("DIST1").start_angle == -450000


def test_strings_with_spaces_and_declared_lengths():
    s = simple_scan(DATA, device_name="not defined", comment="a  b")
    frame = encode_scandata(s, "cola-a")
    assert b" B not defined " in frame and b" 4 a  b " in frame
    assert decode_scandata(frame, "cola-a") == s
    at = frame.index(b" B not defined ") + 1
    broken = frame[:at] + b"A" + frame[at + 1 :]  # declared 10: the 11th character is not a space
    expect_error(broken, at + 2 + 10, "device name is longer than its declared length 10")
    broken = frame[:at] + b"11" + frame[at + 1 :]  # 17 > 16 characters
    expect_error(broken, at, "device name length 17 out of range")
    cut = frame[: at + 2 + 5] + b"\x03"
    expect_error(cut, at + 2, "telegram ends inside device name (11 characters declared)")
