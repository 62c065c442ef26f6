"""The mock drive as a CANopen slave, checked with canopen's own SDO client and raw frames."""

import uuid

import can
import canopen
import pytest
from canopen.objectdictionary import ObjectDictionary

from agv_runtime.devtools.mock_drive import MockDrive
from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.state_machine import State402
from tests.waiting import ManualClock, wait_until

TICK = 0.005  # s: the mock's own tick


@pytest.fixture
def setup():
    channel = f"mock-{uuid.uuid4().hex[:8]}"
    mock_bus = can.Bus(interface="virtual", channel=channel)
    # Simulated time: physics, heartbeats and watchdogs move only in step() below, so the checks
    # hold however slowly this process runs (the ticker thread sees a clock that stands still).
    clock = ManualClock()
    mock = MockDrive(mock_bus, "zlac8015d", (3,), tau=0.02, clock=clock).start()
    mock.test_clock = clock
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    net.notifier = can.Notifier(net.bus, net.listeners, timeout=0.05)
    node = canopen.RemoteNode(3, ObjectDictionary())
    net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 0.2
    yield mock, node, net
    net.notifier.stop(1.0)
    net.bus.shutdown()
    mock.stop()
    mock_bus.shutdown()


def step(mock: MockDrive, seconds: float) -> None:
    """Advance the mock's simulated time by ``seconds`` in ticks of TICK."""
    for _ in range(round(seconds / TICK)):
        mock.advance(mock.test_clock.advance(TICK))


def _drive_right_at_50_rpm(sdo) -> None:
    """zlac8015d over SDO: comm-loss watchdog 100 ms (0x2000), enabled, velocity mode, the right
    motor (0x60FF:02) at 50 rpm."""
    sdo.download(0x2000, 0, (100).to_bytes(2, "little"))
    for cw in (0x06, 0x07, 0x0F):
        sdo.download(0x6040, 0, cw.to_bytes(2, "little"))
    sdo.download(0x6060, 0, b"\x03")
    sdo.download(0x60FF, 2, (50).to_bytes(4, "little", signed=True))


def _abort(fn) -> int:
    with pytest.raises(canopen.SdoAbortedError) as err:
        fn()
    return err.value.code


def test_sdo_server_abort_codes(setup):
    mock, node, net = setup
    sdo = node.sdo
    assert _abort(lambda: sdo.upload(0x5FFF, 0)) == codec.ABORT_NO_OBJECT
    assert _abort(lambda: sdo.upload(0x60FF, 7)) == codec.ABORT_NO_SUBINDEX
    assert _abort(lambda: sdo.download(0x6041, 0, b"\x01\x00")) == codec.ABORT_READ_ONLY
    assert _abort(lambda: sdo.download(0x6040, 0, b"\x0f\x00\x00\x00")) == codec.ABORT_LENGTH_MISMATCH
    assert _abort(lambda: sdo.download(0x6060, 0, b"\x09")) == codec.ABORT_VALUE_RANGE  # ZLAC: PP, PV, PT only
    assert _abort(lambda: sdo.download(0x60FF, 1, (1001).to_bytes(4, "little", signed=True))) == codec.ABORT_VALUE_TOO_HIGH
    sdo.download(0x60FF, 1, (-100).to_bytes(4, "little", signed=True))
    assert sdo.upload(0x60FF, 1) == bytes.fromhex("9C FF FF FF")
    sdo.download(0x6060, 0, b"\x03")
    assert sdo.upload(0x6061, 0) == b"\x03"
    mock.set_ignore_sdo(True)
    with pytest.raises(canopen.SdoCommunicationError):
        sdo.upload(0x6041, 0)


def test_pdo_remap_rules(setup):
    mock, node, net = setup
    sdo = node.sdo
    entry = codec.mapping_entry(0x606C, 1, 32).to_bytes(4, "little")
    # Entries may change only while sub 0 is 0 (DS-301), and only mappable objects of the right size.
    sdo.download(0x1A00, 1, entry)
    sdo.download(0x1A00, 0, b"\x01")
    assert _abort(lambda: sdo.download(0x1A00, 1, entry)) == codec.ABORT_UNSUPPORTED_ACCESS
    sdo.download(0x1A00, 0, b"\x00")
    assert _abort(lambda: sdo.download(0x1A00, 2, codec.mapping_entry(0x2000, 0, 16).to_bytes(4, "little"))) == codec.ABORT_NOT_MAPPABLE
    assert _abort(lambda: sdo.download(0x1A00, 2, codec.mapping_entry(0x606C, 2, 16).to_bytes(4, "little"))) == codec.ABORT_NOT_MAPPABLE
    for k, sub in ((1, 1), (2, 2), (3, 1)):
        sdo.download(0x1A00, k, codec.mapping_entry(0x606C, sub, 32).to_bytes(4, "little"))
    assert _abort(lambda: sdo.download(0x1A00, 0, b"\x03")) == codec.ABORT_PDO_TOO_LONG
    # A valid PDO's COB-ID cannot be changed; in Operational the mapping is locked.
    assert _abort(lambda: sdo.download(0x1400, 1, (0x250).to_bytes(4, "little"))) == codec.ABORT_VALUE_RANGE
    net.send_message(0, bytes((0x01, 3)))  # NMT start; the next request queues behind it on the bus
    assert _abort(lambda: sdo.download(0x1A00, 0, b"\x00")) == codec.ABORT_DEVICE_STATE


def test_targets_ignored_unless_operation_enabled_then_ramp_and_integrate(setup):
    mock, node, net = setup
    sdo = node.sdo
    cw = lambda v: sdo.download(0x6040, 0, v.to_bytes(2, "little"))  # noqa: E731
    sdo.download(0x6060, 0, b"\x03")
    sdo.download(0x60FF, 1, (200).to_bytes(4, "little", signed=True))
    step(mock, 0.1)
    assert mock.rpm(axis=0) == 0.0  # Switch on disabled: the target is ignored
    cw(0x06)
    cw(0x07)
    step(mock, 0.1)
    assert mock.state() is State402.SWITCHED_ON and mock.rpm(axis=0) == 0.0
    cw(0x0F)
    assert mock.state() is State402.OPERATION_ENABLED
    step(mock, 0.3)
    assert mock.rpm(axis=0) == pytest.approx(200, rel=0.01)  # first-order lag, tau 20 ms
    p0 = mock.node().get(0x6064, 1)
    step(mock, 0.2)
    dp = mock.node().get(0x6064, 1) - p0
    assert dp == pytest.approx(200 / 60 * 4096 * 0.2, rel=0.002)  # counts at 200 rpm over 0.2 s
    assert mock.node().get(0x606C, 1) == pytest.approx(2000, rel=0.01)  # 0.1 rpm units
    cw(0x02)  # quick stop: stays powered, speed ramps to zero
    assert mock.state() is State402.QUICK_STOP_ACTIVE
    step(mock, 0.2)
    assert abs(mock.rpm(axis=0)) < 1
    sw = int.from_bytes(sdo.upload(0x6041, 0), "little")
    assert sw & 0x6F == 0x07


def test_heartbeat_producer_and_zlac_comm_loss_stop(setup):
    mock, node, net = setup
    seen = []
    net.subscribe(0x703, lambda cob, data, ts: seen.append(bytes(data)))
    node.sdo.download(0x1017, 0, (20).to_bytes(2, "little"))

    def heartbeats() -> list[bytes]:
        return [d for cob, d in list(mock.sent) if cob == 0x703]

    mock.advance(mock.test_clock())  # the one due now (the ticker may have sent it already)
    before = len(heartbeats())
    step(mock, 0.15)
    assert len(heartbeats()) - before == 7  # at 20, 40, ..., 140 ms of simulated time
    assert wait_until(lambda: len(seen) >= 8)  # and they reach the bus
    assert set(seen) == {b"\x7f"}  # Pre-operational
    mock.stop_heartbeat()
    n = len(heartbeats())
    step(mock, 0.15)
    assert len(heartbeats()) == n  # injected heartbeat stop
    _drive_right_at_50_rpm(node.sdo)
    step(mock, 0.05)
    assert mock.rpm(axis=1) > 10 and mock.node().comm_loss_trips == 0
    step(mock, 0.1)  # master silent for > 100 ms: the drive stops by itself
    assert mock.node().comm_loss_trips == 1 and mock.node().get(0x60FF, 2) == 0
    step(mock, 0.15)
    assert abs(mock.rpm(axis=1)) < 1


def test_zlac_comm_loss_watchdog_waits_out_a_stall_of_this_process(setup):
    mock, node, net = setup
    _drive_right_at_50_rpm(node.sdo)
    mock.advance(mock.test_clock.advance(0.3))  # one tick 300 ms late: the process was stalled
    assert mock.node().comm_loss_trips == 0
    node.sdo.download(0x60FF, 2, (50).to_bytes(4, "little", signed=True))  # what the master sent meanwhile
    step(mock, 0.08)  # 80 ms of silence: below the 100 ms limit
    assert mock.node().comm_loss_trips == 0
    step(mock, 0.05)  # the master really is silent now
    assert mock.node().comm_loss_trips == 1 and mock.node().get(0x60FF, 2) == 0
