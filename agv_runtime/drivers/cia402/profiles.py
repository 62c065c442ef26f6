"""Drive profiles: which nodes, which objects, which units (pure).

Two addressing schemes of can_drive.md §2 are supported:

- ``cia402``: one node per wheel, standard objects at sub-index 0; 0x60FF/0x606C in drive units
  (``drives.velocity_command_scale`` / ``velocity_feedback_scale`` per motor rpm), 0x6083/0x6084
  in drive units per second, lost master detected by the drive through the 0x1016 heartbeat
  consumer and acted on by 0x6007.
- ``zlac8015d``: one node for both wheels, sub-index 1 = left and 2 = right; 0x60FF in integer
  rpm, 0x606C in 0.1 rpm, 0x6083/0x6084 ramp times in ms, TPDO event timer in 500 µs, its own
  0x2000 "communication power-down protection time" (can_drive.md §2.1, §6 item 10).

A profile lists, per node, every SDO write of the bring-up (in order), the RPDO carrying the
target velocities and the TPDOs carrying statusword, velocity actual and position actual.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Optional

from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.codec import COB_ID_INVALID, RPDO_BASE, TPDO_BASE, mapping_entry
from agv_runtime.drivers.cia402.settings import DriveSettings

LEFT, RIGHT = "left", "right"
SIDES = (LEFT, RIGHT)

MODE_PROFILE_VELOCITY = 3


@dataclass(frozen=True)
class SdoWrite:
    index: int
    sub: int
    dtype: str
    value: int
    what: str

    @property
    def data(self) -> bytes:
        return codec.pack_value(self.value, self.dtype)


@dataclass(frozen=True)
class SdoCheck:
    """Read an object back and require a value (e.g. 0x6061 == 3 after 0x6060 = 3)."""

    index: int
    sub: int
    dtype: str
    expected: int
    what: str


@dataclass(frozen=True)
class PdoEntry:
    index: int
    sub: int
    dtype: str
    field: str  # "statusword", "target", "velocity" or "position"
    side: Optional[str]  # None for a per-node object (statusword)

    @property
    def wheel(self) -> str:
        """The side of a per-wheel entry (target, velocity, position)."""
        if self.side is None:
            raise ValueError(f"0x{self.index:04X}:{self.sub} ({self.field}) is a per-node object, not a wheel's")
        return self.side

    @property
    def bits(self) -> int:
        return codec.DATA_TYPES[self.dtype][1] * 8


@dataclass(frozen=True)
class PdoLayout:
    number: int  # 1..4 (CiA numbering)
    cob_id: int
    entries: tuple[PdoEntry, ...]

    @functools.cached_property
    def dtypes(self) -> tuple[str, ...]:
        return tuple(e.dtype for e in self.entries)


@dataclass(frozen=True)
class NodeLayout:
    node_id: int
    sides: tuple[str, ...]
    bring_up: tuple[SdoWrite | SdoCheck, ...]  # everything before NMT start
    rpdo: PdoLayout
    tpdos: tuple[PdoLayout, ...]


@dataclass(frozen=True)
class DriveProfile:
    name: str
    nodes: tuple[NodeLayout, ...]
    command_units_per_rpm: float  # 0x60FF units per motor rpm
    feedback_units_per_rpm: float  # 0x606C units per motor rpm
    command_limit: int  # |0x60FF| limit in drive units

    def node_for(self, side: str) -> NodeLayout:
        return next(n for n in self.nodes if side in n.sides)

    def command_raw(self, motor_rpm: float) -> int:
        raw = int(round(motor_rpm * self.command_units_per_rpm))
        return max(-self.command_limit, min(self.command_limit, raw))

    def feedback_rpm(self, raw: int) -> float:
        return raw / self.feedback_units_per_rpm

    def encode_rpdo(self, node: NodeLayout, raw: dict[str, int]) -> bytes:
        """The RPDO payload commanding ``raw[side]`` drive units on ``node``."""
        return codec.pack_pdo(tuple(raw[e.wheel] for e in node.rpdo.entries), node.rpdo.dtypes)

    def decode_tpdo(self, tpdo: PdoLayout, data: bytes) -> Optional[list[tuple[PdoEntry, int]]]:
        values = codec.unpack_pdo(data, tpdo.dtypes)
        if values is None:
            return None
        return list(zip(tpdo.entries, values))


@dataclass(frozen=True)
class WheelScaling:
    """Wheel angular speed/position (rad/s, rad; + = robot forward) <-> motor rpm / counts."""

    gear_ratio: float
    encoder_cpr: int
    polarity: dict

    def motor_rpm(self, side: str, wheel_rad_s: float) -> float:
        return self.polarity[side] * wheel_rad_s * self.gear_ratio * 60.0 / (2.0 * math.pi)

    def wheel_rad_s(self, side: str, motor_rpm: float) -> float:
        return self.polarity[side] * motor_rpm * 2.0 * math.pi / (60.0 * self.gear_ratio)

    def wheel_rad(self, side: str, counts: int) -> float:
        return self.polarity[side] * counts * 2.0 * math.pi / (self.encoder_cpr * self.gear_ratio)


def wheel_scaling(cfg: DriveSettings) -> WheelScaling:
    return WheelScaling(cfg.gear_ratio, cfg.encoder_cpr, {LEFT: cfg.left_polarity, RIGHT: cfg.right_polarity})


def _pdo_comm_and_map(
    kind: str, number: int, node_id: int, entries: tuple[PdoEntry, ...], event_timer: Optional[int]
) -> tuple[PdoLayout, list[SdoWrite]]:
    """The DS-301 remap sequence: disable, sub 0 = 0, entries, sub 0 = n, type, timer, enable."""
    rx = kind == "rpdo"
    comm = (0x1400 if rx else 0x1800) + number - 1
    mapi = (0x1600 if rx else 0x1A00) + number - 1
    cob = (RPDO_BASE if rx else TPDO_BASE)[number - 1] + node_id
    name = f"{'RPDO' if rx else 'TPDO'}{number}"
    w = [
        SdoWrite(comm, 1, "u32", COB_ID_INVALID | cob, f"{name} COB-ID, disabled for remapping"),
        SdoWrite(mapi, 0, "u8", 0, f"{name} mapping count = 0"),
    ]
    for k, e in enumerate(entries, start=1):
        w.append(SdoWrite(mapi, k, "u32", mapping_entry(e.index, e.sub, e.bits), f"{name} entry {k}: {e.index:04X}:{e.sub:02X}"))
    w.append(SdoWrite(mapi, 0, "u8", len(entries), f"{name} mapping count"))
    w.append(SdoWrite(comm, 2, "u8", 255, f"{name} transmission type 255 (event driven)"))
    if event_timer is not None:
        w.append(SdoWrite(comm, 5, "u16", event_timer, f"{name} event timer"))
    w.append(SdoWrite(comm, 1, "u32", cob, f"{name} COB-ID, enabled"))
    return PdoLayout(number, cob, entries), w


def _disable_pdo(kind: str, number: int, node_id: int) -> SdoWrite:
    rx = kind == "rpdo"
    comm = (0x1400 if rx else 0x1800) + number - 1
    cob = (RPDO_BASE if rx else TPDO_BASE)[number - 1] + node_id
    return SdoWrite(comm, 1, "u32", COB_ID_INVALID | cob, f"{'RPDO' if rx else 'TPDO'}{number} disabled (unused)")


def _cia402_node(cfg: DriveSettings, node_id: int, side: str) -> NodeLayout:
    w: list = [SdoWrite(0x1017, 0, "u16", cfg.heartbeat_ms, "producer heartbeat time (ms)")]
    if cfg.comm_loss_ms:
        w.append(SdoWrite(0x1016, 1, "u32", (cfg.master_node_id << 16) | cfg.comm_loss_ms, "consumer heartbeat of the master"))
        w.append(SdoWrite(0x6007, 0, "i16", cfg.abort_connection_option, "abort connection option code"))
    else:
        w.append(SdoWrite(0x1016, 1, "u32", 0, "consumer heartbeat off"))
        w.append(SdoWrite(0x6007, 0, "i16", 0, "abort connection option code: no action"))
    w.append(SdoWrite(0x6060, 0, "i8", MODE_PROFILE_VELOCITY, "modes of operation = profile velocity"))
    w.append(SdoCheck(0x6061, 0, "i8", MODE_PROFILE_VELOCITY, "modes of operation display"))
    w.append(SdoWrite(0x6083, 0, "u32", int(round(cfg.accel_rpm_s * cfg.velocity_command_scale)), "profile acceleration"))
    w.append(SdoWrite(0x6084, 0, "u32", int(round(cfg.decel_rpm_s * cfg.velocity_command_scale)), "profile deceleration"))
    w.append(SdoWrite(0x60FF, 0, "i32", 0, "target velocity = 0"))
    rpdo, ws = _pdo_comm_and_map("rpdo", 1, node_id, (PdoEntry(0x60FF, 0, "i32", "target", side),), None)
    w += ws
    w += [_disable_pdo("rpdo", n, node_id) for n in (2, 3, 4)]
    t1, ws = _pdo_comm_and_map(
        "tpdo", 1, node_id,
        (PdoEntry(0x6041, 0, "u16", "statusword", None), PdoEntry(0x606C, 0, "i32", "velocity", side)),
        cfg.tpdo_period_ms,
    )
    w += ws
    t2, ws = _pdo_comm_and_map("tpdo", 2, node_id, (PdoEntry(0x6064, 0, "i32", "position", side),), cfg.tpdo_period_ms)
    w += ws
    w += [_disable_pdo("tpdo", n, node_id) for n in (3, 4)]
    return NodeLayout(node_id, (side,), tuple(w), rpdo, (t1, t2))


def _zlac_node(cfg: DriveSettings) -> NodeLayout:
    nid = cfg.node_id
    w: list = [
        SdoWrite(0x1017, 0, "u16", cfg.heartbeat_ms, "producer heartbeat time (ms)"),
        SdoWrite(0x2000, 0, "u16", cfg.comm_loss_ms, "communication power-down protection time (ms)"),
        SdoWrite(0x200F, 0, "u16", 0, "asynchronous control (60FF:01/02 separately)"),
        SdoWrite(0x6060, 0, "i8", MODE_PROFILE_VELOCITY, "modes of operation = profile velocity"),
        SdoCheck(0x6061, 0, "i8", MODE_PROFILE_VELOCITY, "modes of operation display"),
        SdoWrite(0x6083, 1, "u32", cfg.accel_ms, "left acceleration time (ms)"),
        SdoWrite(0x6083, 2, "u32", cfg.accel_ms, "right acceleration time (ms)"),
        SdoWrite(0x6084, 1, "u32", cfg.decel_ms, "left deceleration time (ms)"),
        SdoWrite(0x6084, 2, "u32", cfg.decel_ms, "right deceleration time (ms)"),
        SdoWrite(0x60FF, 1, "i32", 0, "left target velocity = 0"),
        SdoWrite(0x60FF, 2, "i32", 0, "right target velocity = 0"),
    ]
    rpdo, ws = _pdo_comm_and_map(
        "rpdo", 1, nid, (PdoEntry(0x60FF, 1, "i32", "target", LEFT), PdoEntry(0x60FF, 2, "i32", "target", RIGHT)), None
    )
    w += ws
    w += [_disable_pdo("rpdo", n, nid) for n in (2, 3, 4)]
    timer = 2 * cfg.tpdo_period_ms  # the ZLAC counts its event timer in 500 µs
    t1, ws = _pdo_comm_and_map(
        "tpdo", 1, nid, (PdoEntry(0x606C, 1, "i32", "velocity", LEFT), PdoEntry(0x606C, 2, "i32", "velocity", RIGHT)), timer
    )
    w += ws
    t2, ws = _pdo_comm_and_map(
        "tpdo", 2, nid, (PdoEntry(0x6064, 1, "i32", "position", LEFT), PdoEntry(0x6064, 2, "i32", "position", RIGHT)), timer
    )
    w += ws
    t3, ws = _pdo_comm_and_map("tpdo", 3, nid, (PdoEntry(0x6041, 0, "u16", "statusword", None),), timer)
    w += ws
    w.append(_disable_pdo("tpdo", 4, nid))
    return NodeLayout(nid, (LEFT, RIGHT), tuple(w), rpdo, (t1, t2, t3))


def build_profile(cfg: DriveSettings) -> DriveProfile:
    """The profile ``cfg`` asks for, with every bring-up write computed from it."""
    if cfg.profile == "zlac8015d":
        return DriveProfile("zlac8015d", (_zlac_node(cfg),), 1.0, 10.0, 1000)
    nodes = (_cia402_node(cfg, cfg.left_node_id, LEFT), _cia402_node(cfg, cfg.right_node_id, RIGHT))
    return DriveProfile("cia402", nodes, cfg.velocity_command_scale, cfg.velocity_feedback_scale, 2**31 - 1)
