"""Pure CANopen codecs, the CiA 402 state machine and the profiles' bring-up lists."""

import math

import pytest

from agv_runtime.config import load_config
from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.profiles import LEFT, RIGHT, SdoCheck, SdoWrite, build_profile, wheel_scaling
from agv_runtime.drivers.cia402.state_machine import State402, apply_controlword, decode_statusword, statusword_for
from agv_runtime.runtime.device_settings import drive_settings

S = State402


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_sdo_expedited_frames_match_can_drive_1_6():
    assert codec.sdo_download_request(0x60FF, 1, codec.pack_value(100, "i32")) == h("23 FF 60 01 64 00 00 00")
    assert codec.sdo_upload_request(0x60FF, 1) == h("40 FF 60 01 00 00 00 00")
    assert codec.sdo_download_request(0x6040, 0, codec.pack_value(0x0F, "u16")) == h("2B 40 60 00 0F 00 00 00")
    assert codec.sdo_download_request(0x1017, 0, codec.pack_value(500, "u16")) == h("2B 17 10 00 F4 01 00 00")
    assert codec.sdo_download_request(0x6060, 0, codec.pack_value(3, "i8")) == h("2F 60 60 00 03 00 00 00")
    assert codec.sdo_download_response(0x60FF, 1) == h("60 FF 60 01 00 00 00 00")
    assert codec.sdo_upload_response(0x60FF, 1, codec.pack_value(100, "i32")) == h("43 FF 60 01 64 00 00 00")
    abort = codec.sdo_abort(0x6041, 0, codec.ABORT_READ_ONLY)
    assert abort == h("80 41 60 00 02 00 01 06")
    assert codec.sdo_abort_code(codec.parse_sdo(abort)) == 0x06010002
    assert codec.nmt_frame(codec.NmtCommand.START, 1) == (0x000, h("01 01"))
    # ZLAC8015D async speed writes (§2.1): +100 and -100 rpm on the left motor.
    assert codec.sdo_download_request(0x60FF, 1, codec.pack_value(-100, "i32")) == h("23 FF 60 01 9C FF FF FF")


def test_pdo_mapping_entries_and_zlac_tpdo_example():
    assert codec.mapping_entry(0x60FF, 1, 32) == 0x60FF0120
    assert codec.parse_mapping_entry(0x606C0320) == (0x606C, 3, 32)
    # [ZL-MAN §2.6.3]: TPDO0 mapped with 606C:03 -> "23 00 1A 01 20 00 6C 60"
    mapping = codec.pack_value(codec.mapping_entry(0x606C, 3, 32), "u32")
    assert codec.sdo_download_request(0x1A00, 1, mapping) == h("23 00 1A 01 20 03 6C 60")
    assert codec.pack_pdo((100, -100), ("i32", "i32")) == h("64 00 00 00 9C FF FF FF")
    assert codec.unpack_pdo(h("27 02 E8 03 00 00"), ("u16", "i32")) == (0x0227, 1000)
    assert codec.unpack_pdo(h("27 02"), ("u16", "i32")) is None  # wrong length: dropped


def test_emcy_and_heartbeat_parse():
    cob, data = codec.emcy_frame(1, 0x8130, 0x11)
    assert (cob, data) == (0x081, h("30 81 11 00 00 00 00 00"))  # captured in can_drive.md §1.5
    e = codec.parse_emcy(data)
    assert (e.code, e.register) == (0x8130, 0x11)
    assert codec.parse_emcy(b"\x01\x02") is None
    assert codec.heartbeat_frame(5, codec.NmtState.OPERATIONAL) == (0x705, b"\x05")
    assert codec.parse_heartbeat(b"\x7f") == 0x7F and codec.parse_heartbeat(b"") is None


def test_error_frame_classification():
    assert codec.classify_error_frame(0x040, bytes(8)).bus_off
    passive = codec.classify_error_frame(0x004, bytes((0, 0x20, 0, 0, 0, 0, 0, 0)))
    assert passive.severe and not passive.bus_off and "passive" in passive.text
    warning = codec.classify_error_frame(0x004, bytes((0, 0x08, 0, 0, 0, 0, 0, 0)))
    assert not warning.severe and "warning" in warning.text
    assert codec.classify_error_frame(0x020, bytes(8)).severe  # no ACK
    assert not codec.classify_error_frame(0x100, bytes(8)).severe


@pytest.mark.parametrize(
    "sw,state",
    [
        (0x0000, S.NOT_READY_TO_SWITCH_ON), (0x0040, S.SWITCH_ON_DISABLED), (0x0250, S.SWITCH_ON_DISABLED),
        (0x0021, S.READY_TO_SWITCH_ON), (0x0231, S.READY_TO_SWITCH_ON), (0x0023, S.SWITCHED_ON),
        (0x0027, S.OPERATION_ENABLED), (0x1637, S.OPERATION_ENABLED), (0xF427, S.OPERATION_ENABLED),
        (0x0007, S.QUICK_STOP_ACTIVE), (0x0217, S.QUICK_STOP_ACTIVE), (0x000F, S.FAULT_REACTION_ACTIVE),
        (0x0008, S.FAULT), (0x0228, S.FAULT), (0x0038, S.FAULT), (0x0068, S.UNKNOWN),
    ],
)
def test_statusword_masks(sw, state):
    assert decode_statusword(sw) is state


def test_controlword_transitions_follow_the_table():
    seq = [(0x06, S.READY_TO_SWITCH_ON), (0x07, S.SWITCHED_ON), (0x0F, S.OPERATION_ENABLED),
           (0x02, S.QUICK_STOP_ACTIVE), (0x0F, S.OPERATION_ENABLED), (0x07, S.SWITCHED_ON),
           (0x06, S.READY_TO_SWITCH_ON), (0x0F, S.OPERATION_ENABLED), (0x06, S.READY_TO_SWITCH_ON),
           (0x00, S.SWITCH_ON_DISABLED), (0x07, S.SWITCH_ON_DISABLED), (0x0F, S.SWITCH_ON_DISABLED)]
    state, prev = S.SWITCH_ON_DISABLED, 0
    for cw, want in seq:
        state = apply_controlword(state, cw, prev)
        prev = cw
        assert state is want, (hex(cw), state)
    # Fault: only a rising edge of bit 7 resets, and nothing else leaves it.
    assert apply_controlword(S.FAULT, 0x0F, 0x00) is S.FAULT
    assert apply_controlword(S.FAULT, 0x80, 0x80) is S.FAULT
    assert apply_controlword(S.FAULT, 0x80, 0x00) is S.SWITCH_ON_DISABLED
    assert apply_controlword(S.QUICK_STOP_ACTIVE, 0x00, 0x02) is S.SWITCH_ON_DISABLED
    for st in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE):
        assert decode_statusword(statusword_for(st, 0x1600)) is st


def _cfg(*sets):
    return drive_settings(load_config(None, list(sets)).drives)


def test_zlac_bring_up_objects_units_and_order():
    p = build_profile(_cfg("drives.profile=zlac8015d", "drives.accel_ms=300", "drives.comm_loss_ms=400", "drives.tpdo_period_ms=10"))
    node, = p.nodes
    assert node.sides == (LEFT, RIGHT)
    writes = {(w.index, w.sub): w for w in node.bring_up if isinstance(w, SdoWrite)}
    assert writes[(0x2000, 0)].value == 400 and writes[(0x2000, 0)].data == h("90 01")
    assert writes[(0x6083, 1)].value == 300 and writes[(0x6083, 2)].value == 300  # ramp time in ms
    assert writes[(0x1800, 5)].value == 20  # event timer counts 500 us on the ZLAC
    assert (0x6007, 0) not in writes  # the ZLAC has no 0x6007
    order = [(w.index, w.sub) for w in node.bring_up]
    assert order.index((0x6060, 0)) < order.index((0x6061, 0)) and isinstance(node.bring_up[order.index((0x6061, 0))], SdoCheck)
    # Remap order: COB-ID disabled, count 0, entries, count n, ..., COB-ID enabled.
    rp = [w for w in node.bring_up if w.index in (0x1400, 0x1600)]
    assert [(w.index, w.sub, w.value) for w in rp] == [
        (0x1400, 1, 0x80000201), (0x1600, 0, 0), (0x1600, 1, 0x60FF0120), (0x1600, 2, 0x60FF0220),
        (0x1600, 0, 2), (0x1400, 2, 255), (0x1400, 1, 0x201)]
    assert p.encode_rpdo(node, {LEFT: 100, RIGHT: -100}) == h("64 00 00 00 9C FF FF FF")
    assert p.command_raw(1500.0) == 1000 and p.feedback_rpm(1234) == pytest.approx(123.4)
    values = dict(((e.field, e.side), v) for e, v in p.decode_tpdo(node.tpdos[0], h("E8 03 00 00 18 FC FF FF")))
    assert values == {("velocity", LEFT): 1000, ("velocity", RIGHT): -1000}


def test_cia402_units_polarity_and_consumer_heartbeat():
    cfg = _cfg("drives.velocity_command_scale=10", "drives.velocity_feedback_scale=10", "drives.gear_ratio=2",
               "drives.master_node_id=100", "drives.comm_loss_ms=300")
    p = build_profile(cfg)
    left, right = p.nodes
    assert (left.node_id, right.node_id) == (1, 2) and left.sides == (LEFT,)
    w = {(x.index, x.sub): x for x in left.bring_up if isinstance(x, SdoWrite)}
    assert w[(0x1016, 1)].value == (100 << 16) | 300
    assert w[(0x6007, 0)].value == 3 and w[(0x6007, 0)].dtype == "i16"
    assert w[(0x6083, 0)].value == 20000  # 2000 rpm/s x 10 units per rpm
    s = wheel_scaling(cfg)
    # 1 wheel rev/s forward = 60 wheel rpm = 120 motor rpm; the mirrored right motor turns backwards.
    assert s.motor_rpm(LEFT, 2 * math.pi) == pytest.approx(120.0)
    assert s.motor_rpm(RIGHT, 2 * math.pi) == pytest.approx(-120.0)
    assert s.wheel_rad_s(RIGHT, -120.0) == pytest.approx(2 * math.pi)
    assert s.wheel_rad(LEFT, 4096 * 2) == pytest.approx(2 * math.pi)
    assert p.encode_rpdo(left, {LEFT: 1000, RIGHT: 0}) == h("E8 03 00 00")
