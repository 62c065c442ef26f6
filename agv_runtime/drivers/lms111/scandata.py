"""The LMDscandata telegram (lms111.md §3): every field, both dialects, decode and encode.

Units are the device's own (angles 1/10000 degree in the SICK frame, frequencies 1/100 Hz,
times µs since power-on, distances in mm x scale factor); :mod:`agv_runtime.drivers.lms111.convert` turns a
decoded scan into the robot-frame :class:`agv_runtime.types.Scan`. The layout is read from the
telegram (counts and flags announce the conditional blocks), never from constants.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from agv_runtime.drivers.lms111.errors import DecodeError
from agv_runtime.drivers.lms111.framing import unwrap_frame, wrap_frame
from agv_runtime.drivers.lms111.values import (
    Dialect,
    check_dialect,
    fixed,
    i32,
    make_reader,
    make_writer,
    real,
    string,
    u8,
    u16,
    u32,
)

SCANDATA = "LMDscandata"
NO_RETURN_BELOW = 16  # values 0..15 are invalid/dazzled/reserved (LMS4400 OI p.56)


@dataclass(frozen=True)
class Encoder:
    position: int  # ticks
    speed: int  # ticks/mm


@dataclass(frozen=True, eq=False)
class Channel:
    """One output channel (DIST1..n or RSSI1..n). ``bits`` is 16 or 8.

    Beam k is at SICK angle ``(start_angle + k * angle_step) / 10000`` degrees.
    """

    content: str
    scale: float
    offset: float
    start_angle: int  # 1/10000 degree, signed, SICK frame (90 deg = straight ahead)
    angle_step: int  # 1/10000 degree
    data: np.ndarray  # uint16 or uint8 raw values
    bits: int = 16

    @property
    def count(self) -> int:
        return int(self.data.size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Channel):
            return NotImplemented
        return (
            (self.content, self.scale, self.offset, self.start_angle, self.angle_step, self.bits)
            == (other.content, other.scale, other.offset, other.start_angle, other.angle_step, other.bits)
            and np.array_equal(self.data, other.data)
        )


@dataclass(frozen=True)
class Position:
    x: float
    y: float
    z: float
    rot_x: float
    rot_y: float
    rot_z: float
    rot_type: int


@dataclass(frozen=True)
class DeviceTime:
    """The optional clock block (1970-01-01 unless the device clock was set)."""

    year: int
    month: int
    day: int
    hour: int
    minute: int
    second: int
    microsecond: int


@dataclass(frozen=True)
class EventInfo:
    type: str  # 4 characters, e.g. "FDIN"
    encoder_position: int
    time_us: int
    angle: int  # 1/10000 degree


@dataclass(frozen=True)
class ScanData:
    """A decoded LMDscandata telegram, field for field (§3 numbering in comments)."""

    command_type: str = "sSN"  # 1: "sSN" streamed, "sRA" polled
    version: int = 1  # 3
    device_number: int = 1  # 4
    serial_number: int = 0  # 5
    device_status: tuple[int, int] = (0, 0)  # 6-7
    telegram_counter: int = 0  # 8
    scan_counter: int = 0  # 9
    time_since_startup_us: int = 0  # 10: time of the scan's first beam
    time_of_transmission_us: int = 0  # 11
    digital_inputs: tuple[int, int] = (0, 0)  # 12-13
    digital_outputs: tuple[int, int] = (0, 0)  # 14-15
    reserved: int = 0  # 16 (layer angle on MRS)
    scan_frequency: int = 5000  # 17: 1/100 Hz
    measurement_frequency: int = 360  # 18: 100 Hz units
    encoders: tuple[Encoder, ...] = ()  # 19
    channels16: tuple[Channel, ...] = ()  # 20-27
    channels8: tuple[Channel, ...] = ()  # 28
    position: Optional[Position] = None  # 29
    device_name: Optional[str] = None  # 30
    comment: Optional[str] = None  # 31
    device_time: Optional[DeviceTime] = None  # 32
    event: Optional[EventInfo] = None  # 33

    @property
    def frequency_hz(self) -> float:
        return self.scan_frequency / 100.0

    @property
    def channels(self) -> tuple[Channel, ...]:
        return self.channels16 + self.channels8

    def channel(self, content: str) -> Optional[Channel]:
        """The channel named ``content`` (e.g. "DIST1", "RSSI1"), 16-bit first, else None."""
        for ch in self.channels:
            if ch.content == content:
                return ch
        return None


def decode_scandata(data: bytes, dialect: Dialect) -> ScanData:
    """Decode an LMDscandata telegram (a whole frame, or a bare body).

    Raises :class:`DecodeError` with the byte offset (into ``data``) of the first bad field,
    including for bytes left over after the last field.
    """
    check_dialect(dialect)
    body, base = unwrap_frame(bytes(data), dialect)
    kind = body[:4]
    if kind not in (b"sSN ", b"sRA "):
        raise DecodeError(base, f"not a scan telegram: starts with {body[:4]!r}")
    if body[4:16] != b"LMDscandata ":
        raise DecodeError(base + 4, f"not LMDscandata: {body[4:20]!r}")
    r = make_reader(dialect, body, 16, base)
    version = r.u16("version")
    device_number = r.u16("device number")
    serial = r.u32("serial number")
    status = (r.u8("device status"), r.u8("device status"))
    tel = r.u16("telegram counter")
    scan = r.u16("scan counter")
    t_scan = r.u32("time since start-up")
    t_tx = r.u32("time of transmission")
    din = (r.u8("digital inputs"), r.u8("digital inputs"))
    dout = (r.u8("digital outputs"), r.u8("digital outputs"))
    reserved = r.u16("reserved")
    freq = r.u32("scan frequency")
    mfreq = r.u32("measurement frequency")
    n_enc = r.u16("number of encoders")
    encoders = tuple(Encoder(r.u32("encoder position"), r.u16("encoder speed")) for _ in range(n_enc))
    n16 = r.u16("number of 16-bit channels")
    ch16 = tuple(_read_channel(r, 16) for _ in range(n16))
    n8 = r.u16("number of 8-bit channels")
    ch8 = tuple(_read_channel(r, 8) for _ in range(n8))
    position = None
    if _flag(r, "position flag"):
        x, y, z, rot_x, rot_y, rot_z = (r.real("position") for _ in range(6))
        position = Position(x, y, z, rot_x, rot_y, rot_z, r.u8("rotation type"))
    name = r.string("device name", 16) if _flag(r, "device name flag") else None
    comment = r.string("comment", 128) if _flag(r, "comment flag") else None
    dtime = None
    if _flag(r, "time flag"):
        dtime = DeviceTime(r.u16("year"), r.u8("month"), r.u8("day"), r.u8("hour"), r.u8("minute"),
                           r.u8("second"), r.u32("microseconds"))
    event = None
    if _flag(r, "event flag"):
        event = EventInfo(r.fixed(4, "event type"), r.u32("event encoder position"), r.u32("event time"),
                          r.i32("event angle"))
    r.expect_end()
    return ScanData(kind[:3].decode(), version, device_number, serial, status, tel, scan, t_scan, t_tx, din,
                    dout, reserved, freq, mfreq, encoders, ch16, ch8, position, name, comment, dtime, event)


def _flag(r, what: str) -> bool:
    at = r.offset()
    v = r.u16(what)
    if v not in (0, 1):
        raise DecodeError(at, f"{what} must be 0 or 1, got {v}")
    return v == 1


def _read_channel(r, bits: int) -> Channel:
    at = r.offset()
    content = r.fixed(5, "channel content")
    if not (content[:4].isalpha() and content[4].isdigit()):
        raise DecodeError(at, f"bad channel content {content!r} (expected e.g. DIST1, RSSI1)")
    scale = r.real(f"{content} scale factor")
    offset = r.real(f"{content} scale offset")
    start = r.i32(f"{content} start angle")
    step = r.u16(f"{content} angular step")
    n = r.u16(f"{content} number of data")
    data = r.array(n, bits, f"{content} data")
    return Channel(content, scale, offset, start, step, data, bits)


def encode_scandata(scan: ScanData, dialect: Dialect) -> bytes:
    """The framed telegram for ``scan`` (the inverse of :func:`decode_scandata`)."""
    return wrap_frame(encode_scandata_body(scan, dialect), dialect)


def encode_scandata_body(s: ScanData, dialect: Dialect) -> bytes:
    w = make_writer(dialect, request=False)
    put = w.put
    for p in (
        u16(s.version), u16(s.device_number), u32(s.serial_number), u8(s.device_status[0]),
        u8(s.device_status[1]), u16(s.telegram_counter), u16(s.scan_counter), u32(s.time_since_startup_us),
        u32(s.time_of_transmission_us), u8(s.digital_inputs[0]), u8(s.digital_inputs[1]),
        u8(s.digital_outputs[0]), u8(s.digital_outputs[1]), u16(s.reserved), u32(s.scan_frequency),
        u32(s.measurement_frequency), u16(len(s.encoders)),
    ):
        put(p)
    for e in s.encoders:
        put(u32(e.position))
        put(u16(e.speed))
    for chans, bits in ((s.channels16, 16), (s.channels8, 8)):
        put(u16(len(chans)))
        for ch in chans:
            if ch.bits != bits:
                raise ValueError(f"channel {ch.content} has {ch.bits} bits in the {bits}-bit list")
            for p in (fixed(ch.content), real(ch.scale), real(ch.offset), i32(ch.start_angle),
                      u16(ch.angle_step), u16(ch.count)):
                put(p)
            w.put_array(ch.data, bits)
    put(u16(s.position is not None))
    if s.position is not None:
        pos = s.position
        for v in (pos.x, pos.y, pos.z, pos.rot_x, pos.rot_y, pos.rot_z):
            put(real(v))
        put(u8(pos.rot_type))
    for text in (s.device_name, s.comment):
        put(u16(text is not None))
        if text is not None:
            put(string(text))
    put(u16(s.device_time is not None))
    if s.device_time is not None:
        t = s.device_time
        for p in (u16(t.year), u8(t.month), u8(t.day), u8(t.hour), u8(t.minute), u8(t.second), u32(t.microsecond)):
            put(p)
    put(u16(s.event is not None))
    if s.event is not None:
        ev = s.event
        for p in (fixed(ev.type), u32(ev.encoder_position), u32(ev.time_us), i32(ev.angle)):
            put(p)
    head = s.command_type.encode() + b" LMDscandata "
    return head + w.getvalue()
