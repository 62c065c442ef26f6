"""MockDrive: a CANopen slave that behaves like the wheel drives, in both profiles.

What it models (can_drive.md §1, §2.1, §7): an object dictionary with types and access rights;
an expedited SDO server answering with real abort codes; NMT; the CiA 402 state machine with the
§1.9 masks (targets ignored unless Operation enabled); PDO mapping with the DS-301 rules (remap
only in Pre-operational with sub 0 = 0 first; COB-ID changes only while disabled); TPDOs on
their event timer (ms, or 500 µs on the ZLAC); heartbeat producer (0x1017); a first-order
velocity lag toward the target; encoder integration into a wrapping 32-bit counter; its own stop
on lost communication (ZLAC 0x2000; CiA 402 0x1016 consumer + 0x6007); fault injection.

Threads: a python-can Notifier receives; a ticker thread advances physics and timers every
``tick`` s. One lock guards the state. :meth:`MockDrive.advance` runs one tick at a given time,
for a lock-step simulator that passes its own clock.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Optional

import can

from agv_runtime.devtools.mock_drive.od import COMM_RANGE, OD, Entry, cia402_od, zlac8015d_od
from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.state_machine import (
    SW_PV_ZERO_SPEED,
    SW_REMOTE,
    SW_TARGET_REACHED,
    State402,
    apply_controlword,
    statusword_for,
)

PROFILES = ("cia402", "zlac8015d")
MODES = {"cia402": {1, 3, 4, 6, 8, 9, 10}, "zlac8015d": {1, 3, 4}}


@dataclass
class _Axis:
    sub: int  # 0 (cia402) or 1/2 (zlac8015d)
    rpm: float = 0.0
    position: float = 0.0  # counts, unwrapped


@dataclass
class MockNode:
    node_id: int
    profile: str
    od: OD
    axes: list[_Axis]
    nmt: int = codec.NmtState.PRE_OPERATIONAL
    state: State402 = State402.SWITCH_ON_DISABLED
    last_cw: int = 0
    heartbeat_on: bool = True
    silent: bool = False
    ignore_sdo: bool = False
    persistent_fault: bool = False
    aborts: dict = field(default_factory=dict)  # (index, sub) -> abort code (injected)
    next_heartbeat: float = 0.0
    next_tpdo: dict = field(default_factory=dict)
    last_master_rx: Optional[float] = None  # zlac 0x2000 watchdog
    last_master_hb: Optional[float] = None  # cia402 0x1016 consumer
    comm_lost: bool = False
    comm_loss_trips: int = 0
    watch_after: float = float("-inf")  # comm-loss watchdog paused until then (a stall of this process)
    sdo_requests: int = 0
    rpdos: int = 0
    bad_pdos: int = 0
    boots: int = 0  # boot-up frames sent (power-on, reboot, NMT reset)

    def get(self, index: int, sub: int = 0) -> int:
        return self.od[(index, sub)].value


class MockDrive:
    """The drive(s) on ``bus``: ``profile`` "cia402" (``node_ids`` = (left, right)) or
    "zlac8015d" (``node_ids`` = (node,)). Velocity scales are 0x60FF / 0x606C units per motor rpm
    (the ZLAC is fixed at 1 and 10); ``tau`` is the first-order lag (s) of the motor speed."""

    def __init__(
        self,
        bus: can.BusABC,
        profile: str = "cia402",
        node_ids: Iterable[int] = (1, 2),
        *,
        encoder_cpr: int = 4096,
        command_units_per_rpm: float = 1.0,
        feedback_units_per_rpm: float = 1.0,
        tau: float = 0.05,
        tick: float = 0.005,
        initial_position: int = 0,
        clock: Callable[[], float] = time.monotonic,
        own_bus: bool = False,
    ):
        if profile not in PROFILES:
            raise ValueError(f"unknown drive profile {profile!r} (expected one of {', '.join(PROFILES)})")
        node_ids = tuple(node_ids)
        if profile == "zlac8015d":
            node_ids = node_ids[:1]
        self.bus = bus
        self.profile = profile
        self.cpr = encoder_cpr
        if profile == "zlac8015d":
            command_units_per_rpm, feedback_units_per_rpm = 1.0, 10.0
        self.cmd_scale = command_units_per_rpm
        self.fb_scale = feedback_units_per_rpm
        self.tau = tau
        self.tick = tick
        self.clock = clock
        self._initial_position = initial_position
        self._own_bus = own_bus
        self._lock = threading.RLock()
        self._send_lock = threading.Lock()
        self._last_tick: Optional[float] = None
        self.nodes: dict[int, MockNode] = {nid: self._new_node(nid) for nid in node_ids}
        self._notifier: Optional[can.Notifier] = None
        self._thread: Optional[threading.Thread] = None
        self._running = threading.Event()
        self._rebooting: dict[int, float] = {}  # node id -> clock time its boot completes
        self.sent: list[tuple[int, bytes]] = []  # bounded log of transmitted frames (tests)

    @classmethod
    def from_config(cls, bus: can.BusABC, drives_cfg, **kw) -> MockDrive:
        """A mock matching ``drives.*`` (profile, node ids, CPR, velocity scales)."""
        ids = (drives_cfg.node_id,) if drives_cfg.profile == "zlac8015d" else (drives_cfg.left_node_id, drives_cfg.right_node_id)
        return cls(
            bus, drives_cfg.profile, ids, encoder_cpr=drives_cfg.encoder_cpr,
            command_units_per_rpm=drives_cfg.velocity_command_scale,
            feedback_units_per_rpm=drives_cfg.velocity_feedback_scale, **kw,
        )

    def _new_node(self, nid: int) -> MockNode:
        if self.profile == "zlac8015d":
            node = MockNode(nid, self.profile, zlac8015d_od(nid), [_Axis(1), _Axis(2)])
        else:
            node = MockNode(nid, self.profile, cia402_od(nid), [_Axis(0)])
        for ax in node.axes:
            ax.position = float(self._initial_position)
        self._refresh(node)
        return node

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> MockDrive:
        """Receive on the bus, send boot-up, and tick in a background thread."""
        self._notifier = can.Notifier(self.bus, [_Listener(self)], timeout=0.05)
        with self._lock:
            now = self.clock()
            self._last_tick = now
            for node in self.nodes.values():
                self._boot(node, now)
        self._running.set()
        self._thread = threading.Thread(target=self._ticker, name="mock-drive", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._notifier is not None:
            self._notifier.stop(1.0)
            self._notifier = None
        if self._own_bus:
            self.bus.shutdown()

    def __enter__(self) -> MockDrive:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _ticker(self) -> None:
        while self._running.is_set():
            self.advance(self.clock())
            time.sleep(self.tick)

    # ------------------------------------------------------------------ fault injection
    def _select(self, node: Optional[int]) -> list[MockNode]:
        return list(self.nodes.values()) if node is None else [self.nodes[node]]

    def inject_emcy(self, code: int = 0x2310, register: int = 0x03, data: bytes = b"", node: Optional[int] = None,
                    fault: bool = True, persistent: bool = False) -> None:
        """Send an EMCY; with ``fault`` the drive also goes to Fault (a ``persistent`` fault
        survives fault reset until :meth:`clear_fault`)."""
        with self._lock:
            for n in self._select(node):
                n.od[(0x1001, 0)].value = register
                n.od[(0x603F, 0)].value = code
                self._send_frame(n, *codec.emcy_frame(n.node_id, code, register, data))
                if fault:
                    n.state = State402.FAULT
                    n.persistent_fault = persistent
                self._refresh(n)

    def inject_fault(self, node: Optional[int] = None, code: int = 0x5530, persistent: bool = False) -> None:
        """Go to Fault without an EMCY (seen only on the statusword)."""
        with self._lock:
            for n in self._select(node):
                n.od[(0x603F, 0)].value = code
                n.state = State402.FAULT
                n.persistent_fault = persistent
                self._refresh(n)

    def clear_fault(self, node: Optional[int] = None) -> None:
        """The fault cause is gone: a fault reset will now succeed."""
        with self._lock:
            for n in self._select(node):
                n.persistent_fault = False

    def stop_heartbeat(self, node: Optional[int] = None) -> None:
        with self._lock:
            for n in self._select(node):
                n.heartbeat_on = False

    def resume_heartbeat(self, node: Optional[int] = None) -> None:
        with self._lock:
            for n in self._select(node):
                n.heartbeat_on = True
                n.next_heartbeat = self.clock()

    def set_ignore_sdo(self, on: bool = True, node: Optional[int] = None) -> None:
        with self._lock:
            for n in self._select(node):
                n.ignore_sdo = on

    def abort_on(self, index: int, sub: int, code: int, node: Optional[int] = None) -> None:
        """Answer every SDO access to ``index:sub`` with abort ``code`` (0 removes it)."""
        with self._lock:
            for n in self._select(node):
                if code:
                    n.aborts[(index, sub)] = code
                else:
                    n.aborts.pop((index, sub), None)

    def disconnect(self, node: Optional[int] = None) -> None:
        """Unplug: the node neither sends nor receives (its motor coasts to a stop)."""
        with self._lock:
            for n in self._select(node):
                n.silent = True

    def power_cycle(self, node: Optional[int] = None) -> None:
        """Reboot with factory defaults (plugged back in): boot-up frame, Pre-operational, SOD."""
        with self._lock:
            for nid in [n.node_id for n in self._select(node)]:
                old = self.nodes[nid]
                fresh = self._new_node(nid)
                for a_new, a_old in zip(fresh.axes, old.axes):
                    a_new.position = a_old.position  # the encoder does not jump
                fresh.boots = old.boots
                self._refresh(fresh)
                self.nodes[nid] = fresh
                self._boot(fresh, self.clock())

    def reboot(self, node: Optional[int] = None, boot_time: float = 0.5) -> None:
        """Reboot as a real CiA 402 drive does (a brown-out, a watchdog reset, a firmware
        restart): from now the node is off the bus and its power stage is off (the motor
        coasts down, 0x60FF is lost); after ``boot_time`` s (its firmware start-up) it sends the
        boot-up frame (0x700+id, data 0x00) and comes up in Pre-operational / Switch on
        disabled with factory defaults (0x1017, PDO mapping, 0x2000/0x6007 and modes of
        operation as shipped: nothing the master wrote survives, none was stored with 0x1010),
        heartbeats with state 0x7F, and waits for a full re-init. The encoder count is kept."""
        with self._lock:
            due = self.clock() + max(0.0, boot_time)
            for n in self._select(node):
                n.silent = True  # neither sends nor receives while it boots
                n.state = State402.NOT_READY_TO_SWITCH_ON
                self._rebooting[n.node_id] = due

    @property
    def rebooting(self) -> bool:
        with self._lock:
            return bool(self._rebooting)

    def _finish_reboots(self, now: float) -> None:
        for nid, due in list(self._rebooting.items()):
            if now < due:
                continue
            del self._rebooting[nid]
            old = self.nodes[nid]
            fresh = self._new_node(nid)
            for a_new, a_old in zip(fresh.axes, old.axes):
                a_new.position = a_old.position
                a_new.rpm = a_old.rpm  # still coasting
            fresh.boots = old.boots
            self._refresh(fresh)
            self.nodes[nid] = fresh
            self._boot(fresh, now)

    # ------------------------------------------------------------------ inspection (tests)
    def state(self, node: Optional[int] = None) -> State402:
        with self._lock:
            return self._select(node)[0].state

    def node(self, node_id: Optional[int] = None) -> MockNode:
        return self._select(node_id)[0]

    def rpm(self, node: Optional[int] = None, axis: int = 0) -> float:
        with self._lock:
            return self._select(node)[0].axes[axis].rpm

    # ------------------------------------------------------------------ receive
    def on_message(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        cob, data = msg.arbitration_id, bytes(msg.data)
        with self._lock:
            now = self.clock()
            if cob == codec.NMT_COB:
                if len(data) == 2:
                    for n in self.nodes.values():
                        if data[1] in (0, n.node_id) and not n.silent:
                            n.last_master_rx = now
                            self._nmt(n, data[0], now)
                return
            for n in self.nodes.values():
                if n.silent:
                    continue
                if cob == codec.SDO_RX_BASE + n.node_id:
                    n.last_master_rx = now
                    n.sdo_requests += 1
                    if not n.ignore_sdo:
                        self._sdo(n, data)
                elif (0x1016, 1) in n.od and cob == codec.HEARTBEAT_BASE + ((n.get(0x1016, 1) >> 16) & 0x7F):
                    n.last_master_hb = now
                    n.comm_lost = False
                elif n.nmt == codec.NmtState.OPERATIONAL:
                    for k in range(4):
                        comm = n.od[(0x1400 + k, 1)].value
                        if not comm & codec.COB_ID_INVALID and comm & 0x7FF == cob:
                            n.last_master_rx = now
                            n.comm_lost = False
                            self._rpdo(n, k, data)

    def _nmt(self, n: MockNode, cmd: int, now: float) -> None:
        if cmd == codec.NmtCommand.START:
            n.nmt = codec.NmtState.OPERATIONAL
            n.next_tpdo = {}
        elif cmd == codec.NmtCommand.STOP:
            n.nmt = codec.NmtState.STOPPED
        elif cmd == codec.NmtCommand.PRE_OPERATIONAL:
            n.nmt = codec.NmtState.PRE_OPERATIONAL
        elif cmd == codec.NmtCommand.RESET_NODE:
            fresh = self._new_node(n.node_id)
            for a_new, a_old in zip(fresh.axes, n.axes):
                a_new.position = a_old.position
            fresh.boots = n.boots
            self.nodes[n.node_id] = fresh
            self._boot(fresh, now)
        elif cmd == codec.NmtCommand.RESET_COMMUNICATION:
            for (index, _sub), e in n.od.items():
                if COMM_RANGE[0] <= index <= COMM_RANGE[1]:
                    e.value = e.default
            self._boot(n, now)

    def _boot(self, n: MockNode, now: float) -> None:
        n.boots += 1
        n.nmt = codec.NmtState.BOOT_UP
        self._send_frame(n, *codec.heartbeat_frame(n.node_id, codec.NmtState.BOOT_UP))
        n.nmt = codec.NmtState.PRE_OPERATIONAL
        n.next_heartbeat = now
        n.last_master_hb = None
        n.last_master_rx = None
        n.comm_lost = False

    # ------------------------------------------------------------------ SDO server
    def _sdo(self, n: MockNode, data: bytes) -> None:
        if len(data) != 8:
            return
        req = codec.parse_sdo(data)
        ccs = req.command >> 5
        if ccs == 4:  # abort from the client: nothing to answer
            return
        if (req.index, req.sub) in n.aborts:
            return self._reply(n, codec.sdo_abort(req.index, req.sub, n.aborts[(req.index, req.sub)]))
        if ccs == 2:
            return self._reply(n, self._sdo_upload(n, req))
        if ccs == 1:
            expedited = req.command & 0x02
            if not expedited:
                return self._reply(n, codec.sdo_abort(req.index, req.sub, codec.ABORT_BAD_COMMAND))
            size = 4 - ((req.command >> 2) & 0x3) if req.command & 0x01 else None
            return self._reply(n, self._sdo_download(n, req, size))
        self._reply(n, codec.sdo_abort(req.index, req.sub, codec.ABORT_BAD_COMMAND))

    def _lookup(self, n: MockNode, index: int, sub: int) -> tuple[Optional[Entry], int]:
        entry = n.od.get((index, sub))
        if entry is not None:
            return entry, 0
        if any(i == index for i, _ in n.od):
            return None, codec.ABORT_NO_SUBINDEX
        return None, codec.ABORT_NO_OBJECT

    def _sdo_upload(self, n: MockNode, req: codec.SdoFrame) -> bytes:
        entry, abort = self._lookup(n, req.index, req.sub)
        if entry is None:
            return codec.sdo_abort(req.index, req.sub, abort)
        if entry.access == "wo":
            return codec.sdo_abort(req.index, req.sub, codec.ABORT_WRITE_ONLY)
        return codec.sdo_upload_response(req.index, req.sub, codec.pack_value(entry.value, entry.dtype))

    def _sdo_download(self, n: MockNode, req: codec.SdoFrame, size: Optional[int]) -> bytes:
        index, sub = req.index, req.sub
        entry, abort = self._lookup(n, index, sub)
        if entry is None:
            return codec.sdo_abort(index, sub, abort)
        if entry.access in ("ro", "const"):
            return codec.sdo_abort(index, sub, codec.ABORT_READ_ONLY)
        if size is not None and size != entry.size:
            return codec.sdo_abort(index, sub, codec.ABORT_LENGTH_MISMATCH)
        value = codec.unpack_value(req.payload, entry.dtype)
        if entry.low is not None and value < entry.low:
            return codec.sdo_abort(index, sub, codec.ABORT_VALUE_TOO_LOW)
        if entry.high is not None and value > entry.high:
            return codec.sdo_abort(index, sub, codec.ABORT_VALUE_TOO_HIGH)
        abort = self._check_write(n, index, sub, value)
        if abort:
            return codec.sdo_abort(index, sub, abort)
        self._write(n, index, sub, value)
        return codec.sdo_download_response(index, sub)

    def _check_write(self, n: MockNode, index: int, sub: int, value: int) -> int:
        """DS-301 / CiA 402 rules a real drive enforces on a write; 0 = accepted."""
        if 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03:
            if n.nmt == codec.NmtState.OPERATIONAL:
                return codec.ABORT_DEVICE_STATE
            count = n.od[(index, 0)].value
            if sub >= 1:
                if count != 0:
                    return codec.ABORT_UNSUPPORTED_ACCESS  # sub 0 must be 0 while entries change
                if value:
                    target, abort = self._lookup(n, value >> 16, (value >> 8) & 0xFF)
                    if target is None or not target.mappable or target.size * 8 != value & 0xFF:
                        return codec.ABORT_NOT_MAPPABLE
            elif value:
                bits = 0
                for k in range(1, value + 1):
                    entry = n.od[(index, k)].value
                    if not entry:
                        return codec.ABORT_NOT_MAPPABLE
                    bits += entry & 0xFF
                if bits > 64:
                    return codec.ABORT_PDO_TOO_LONG
        if (0x1400 <= index <= 0x1403 or 0x1800 <= index <= 0x1803) and sub == 1:
            old = n.od[(index, 1)].value
            if not old & codec.COB_ID_INVALID and not value & codec.COB_ID_INVALID and old != value:
                return codec.ABORT_VALUE_RANGE  # a valid COB-ID is changed only while disabled
        if index == 0x6060 and value not in MODES[n.profile]:
            return codec.ABORT_VALUE_RANGE
        if index == 0x1016 and sub == 1 and value and (value >> 16) & 0xFF in (0, n.node_id):
            return codec.ABORT_VALUE_RANGE
        return 0

    def _write(self, n: MockNode, index: int, sub: int, value: int) -> None:
        n.od[(index, sub)].value = value
        if index == 0x6040:
            new = apply_controlword(n.state, value, n.last_cw)
            if n.state is State402.FAULT and new is State402.SWITCH_ON_DISABLED:
                if n.persistent_fault:
                    new = State402.FAULT
                else:
                    n.od[(0x603F, 0)].value = 0
                    n.od[(0x1001, 0)].value = 0
                    self._send_frame(n, *codec.emcy_frame(n.node_id, 0, 0))
            n.state = new
            n.last_cw = value
        elif index == 0x6060:
            n.od[(0x6061, 0)].value = value
        elif index == 0x1017:
            n.next_heartbeat = self.clock()
        elif index == 0x60FF and sub == 3 and n.profile == "zlac8015d" and n.get(0x200F):
            left, right = value & 0xFFFF, value >> 16
            n.od[(0x60FF, 1)].value = left - 0x10000 if left & 0x8000 else left
            n.od[(0x60FF, 2)].value = right - 0x10000 if right & 0x8000 else right
        elif 0x1800 <= index <= 0x1803:
            n.next_tpdo.pop(index - 0x1800, None)
        self._refresh(n)

    def _reply(self, n: MockNode, data: bytes) -> None:
        self._send_frame(n, codec.SDO_TX_BASE + n.node_id, data)

    # ------------------------------------------------------------------ PDOs
    def _mapping(self, n: MockNode, map_index: int) -> list[tuple[int, int, str]]:
        out = []
        for k in range(1, n.od[(map_index, 0)].value + 1):
            index, sub, _ = codec.parse_mapping_entry(n.od[(map_index, k)].value)
            out.append((index, sub, n.od[(index, sub)].dtype))
        return out

    def _rpdo(self, n: MockNode, k: int, data: bytes) -> None:
        mapping = self._mapping(n, 0x1600 + k)
        values = codec.unpack_pdo(data, tuple(t for _, _, t in mapping)) if mapping else None
        if values is None:
            n.bad_pdos += 1
            return
        n.rpdos += 1
        for (index, sub, _), value in zip(mapping, values):
            entry = n.od[(index, sub)]
            if entry.low is not None:
                value = max(entry.low, value)
            if entry.high is not None:
                value = min(entry.high, value)
            self._write(n, index, sub, value)

    def _send_tpdos(self, n: MockNode, now: float) -> None:
        unit = 0.0005 if n.profile == "zlac8015d" else 0.001
        for k in range(4):
            comm = n.od[(0x1800 + k, 1)].value
            timer = n.od[(0x1800 + k, 5)].value
            ttype = n.od[(0x1800 + k, 2)].value
            if comm & codec.COB_ID_INVALID or timer == 0 or ttype not in (254, 255):
                continue
            due = n.next_tpdo.get(k)
            if due is None or now >= due:
                n.next_tpdo[k] = now + timer * unit if due is None or now - due > timer * unit else due + timer * unit
                mapping = self._mapping(n, 0x1A00 + k)
                if mapping:
                    payload = codec.pack_pdo(tuple(n.get(i, s) for i, s, _ in mapping), tuple(t for _, _, t in mapping))
                    self._send_frame(n, comm & 0x7FF, payload)

    # ------------------------------------------------------------------ time
    def advance(self, now: float) -> None:
        """One tick at time ``now`` (s): physics, watchdogs, heartbeats, TPDOs."""
        with self._lock:
            if self._last_tick is not None and now < self._last_tick:
                # The ticker read the clock before a caller's advance() to a later time got the
                # lock: time never runs backwards here, or the next tick would count twice.
                now = self._last_tick
            dt = 0.0 if self._last_tick is None else now - self._last_tick
            self._last_tick = now
            if self._rebooting:
                self._finish_reboots(now)
            for n in list(self.nodes.values()):
                self._watchdog(n, now, dt)
                self._physics(n, dt)
                if n.silent:
                    continue
                period = n.get(0x1017) / 1000.0
                if period > 0 and n.heartbeat_on and now >= n.next_heartbeat:
                    n.next_heartbeat = max(n.next_heartbeat + period, now + 0.5 * period)
                    self._send_frame(n, *codec.heartbeat_frame(n.node_id, n.nmt))
                if n.nmt == codec.NmtState.OPERATIONAL:
                    self._send_tpdos(n, now)

    def _stalled(self, n: MockNode, now: float, dt: float, limit: float) -> bool:
        """True while the master's silence cannot be judged: this tick came more than half the
        watchdog ``limit`` after the previous one, so this process (which runs the master too, in
        tests) was stalled, and the master's frames sent meanwhile still wait in the receive
        queue. A real drive does not pause with the master; the mock gives the queue a quarter
        of the limit to drain."""
        if limit > 0 and dt > limit / 2:
            n.watch_after = now + limit / 4
        return now < n.watch_after

    def _watchdog(self, n: MockNode, now: float, dt: float = 0.0) -> None:
        if n.comm_lost:
            return
        if n.profile == "zlac8015d":
            limit = n.get(0x2000) / 1000.0
            if self._stalled(n, now, dt, limit):
                return
            if limit > 0 and n.state is State402.OPERATION_ENABLED and n.last_master_rx is not None \
                    and now - n.last_master_rx > limit:
                n.comm_lost = True
                n.comm_loss_trips += 1
                for ax in n.axes:
                    n.od[(0x60FF, ax.sub)].value = 0
            return
        consumer = n.get(0x1016, 1)
        limit = (consumer & 0xFFFF) / 1000.0
        if self._stalled(n, now, dt, limit):
            return
        if not consumer or limit <= 0 or n.last_master_hb is None or now - n.last_master_hb <= limit:
            return  # monitoring starts with the first heartbeat (CiA 301)
        n.comm_lost = True
        n.comm_loss_trips += 1
        option = n.get(0x6007)
        if not n.silent:
            self._send_frame(n, *codec.emcy_frame(n.node_id, 0x8130, 0x11))
        if option == 1:
            n.state = State402.FAULT
            n.od[(0x603F, 0)].value = 0x8130
        elif option == 2:
            n.state = State402.SWITCH_ON_DISABLED
        elif option == 3 and n.state is State402.OPERATION_ENABLED:
            n.state = State402.QUICK_STOP_ACTIVE
        n.od[(0x60FF, 0)].value = 0

    def _physics(self, n: MockNode, dt: float) -> None:
        enabled = n.state is State402.OPERATION_ENABLED and n.nmt != codec.NmtState.STOPPED and not n.silent
        alpha = 1.0 - math.exp(-dt / self.tau) if self.tau > 0 else 1.0
        for ax in n.axes:
            target = n.get(0x60FF, ax.sub) / self.cmd_scale if enabled else 0.0
            ax.rpm += (target - ax.rpm) * alpha
            if abs(ax.rpm) < 1e-6:
                ax.rpm = 0.0
            ax.position += ax.rpm / 60.0 * self.cpr * dt
        self._refresh(n)

    def _refresh(self, n: MockNode) -> None:
        """Mirror the axis state into 0x6041, 0x606C, 0x6064."""
        extra = SW_REMOTE
        all_reached = True
        for ax in n.axes:
            raw_pos = int(round(ax.position)) & 0xFFFFFFFF
            n.od[(0x6064, ax.sub)].value = raw_pos - (1 << 32) if raw_pos & 0x80000000 else raw_pos
            n.od[(0x606C, ax.sub)].value = int(round(ax.rpm * self.fb_scale))
            target = n.get(0x60FF, ax.sub) / self.cmd_scale if n.state is State402.OPERATION_ENABLED else 0.0
            all_reached &= abs(target - ax.rpm) < 1.0
        if all_reached:
            extra |= SW_TARGET_REACHED
        if n.state is State402.OPERATION_ENABLED and all(abs(ax.rpm) < 1.0 for ax in n.axes):
            extra |= SW_PV_ZERO_SPEED
        n.od[(0x6041, 0)].value = statusword_for(n.state, extra)

    def _send_frame(self, n: MockNode, cob: int, data: bytes) -> None:
        if n.silent:
            return
        msg = can.Message(arbitration_id=cob, data=data, is_extended_id=False)
        try:
            with self._send_lock:
                self.bus.send(msg)
        except can.CanError:
            return
        self.sent.append((cob, bytes(data)))
        if len(self.sent) > 5000:
            del self.sent[:1000]


class _Listener(can.Listener):
    def __init__(self, drive: MockDrive):
        self._drive = drive

    def on_message_received(self, msg: can.Message) -> None:
        self._drive.on_message(msg)
