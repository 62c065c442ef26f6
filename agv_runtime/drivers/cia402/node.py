"""One drive node: its canopen RemoteNode, its supervision state and its CiA 402 bring-up.

NMT commands go through canopen's NMT master (``node.nmt.send_command``), heartbeats arrive
through its heartbeat consumer and EMCYs through its EMCY consumer (the controller registers
the callbacks); SDO transfers use canopen's blocking SDO client in worker threads
(``asyncio.to_thread``), serialised per node. Every failure becomes a :class:`DriveError` naming
the node, the object and the step (can_drive.md §1.3, §1.6, §1.9).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Optional

import can
import canopen
from canopen.objectdictionary import ObjectDictionary

from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.events import DriveError, DriveFault, FaultKind
from agv_runtime.drivers.cia402.profiles import NodeLayout, SdoCheck, SdoWrite
from agv_runtime.drivers.cia402.settings import DriveSettings
from agv_runtime.drivers.cia402.state_machine import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    State402,
    decode_statusword,
    is_fault,
)

STATE_POLL = 0.005  # s between statusword reads while waiting for a CiA 402 step


@dataclass
class DriveNode:
    """State of one node as the controller sees it; ``clock`` as the controller's."""

    layout: NodeLayout
    remote: canopen.RemoteNode
    settings: DriveSettings
    clock: Callable[[], float]
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    enabled: bool = False
    fault: Optional[DriveFault] = None
    nmt_state: Optional[int] = None
    last_heartbeat: Optional[float] = None
    op_heartbeat: asyncio.Event = field(default_factory=asyncio.Event)
    statusword: Optional[int] = None

    @classmethod
    def create(cls, layout: NodeLayout, settings: DriveSettings, clock: Callable[[], float]) -> DriveNode:
        remote = canopen.RemoteNode(layout.node_id, ObjectDictionary())
        remote.sdo.RESPONSE_TIMEOUT = settings.sdo_timeout
        return cls(layout, remote, settings, clock)

    @property
    def node_id(self) -> int:
        return self.layout.node_id

    def heard(self, state: int, t: float) -> None:
        """A heartbeat (NMT ``state``) received at ``t``."""
        self.last_heartbeat = t
        self.nmt_state = state
        if state == codec.NmtState.OPERATIONAL:
            self.op_heartbeat.set()

    # ------------------------------------------------------------------ bring-up
    async def bring_up(self) -> None:
        """Pre-operational, fault reset if needed, every SDO of the profile, NMT start, an
        Operational heartbeat, then shutdown -> switch on -> enable operation, each confirmed
        on the statusword. Raises :class:`DriveError`."""
        s, nid = self.settings, self.node_id
        self.enabled = False
        self.remote.emcy.reset()  # canopen's EMCY log and active list start afresh per bring-up
        self.send_nmt(codec.NmtCommand.PRE_OPERATIONAL)
        await self.sdo_read(0x1000, 0, "device type")
        state = await self.read_state()
        if is_fault(state):
            await self.write_controlword(0x00)
            await self.write_controlword(0x80)
            await self.wait_state((State402.SWITCH_ON_DISABLED,), "fault reset")
        elif state not in (State402.SWITCH_ON_DISABLED, State402.NOT_READY_TO_SWITCH_ON):
            await self.write_controlword(CW_DISABLE_VOLTAGE)
            await self.wait_state((State402.SWITCH_ON_DISABLED,), "disable voltage")
        for step in self.layout.bring_up:
            if isinstance(step, SdoWrite):
                await self.sdo_write(step.index, step.sub, step.data, step.what)
            elif isinstance(step, SdoCheck):
                data = await self.sdo_read(step.index, step.sub, step.what)
                value = codec.unpack_value(data.ljust(4, b"\0") if len(data) < codec.DATA_TYPES[step.dtype][1] else data, step.dtype)
                if value != step.expected:
                    raise DriveError(
                        f"drive node {nid}: {step.what} 0x{step.index:04X}:{step.sub:02X} reads {value}, expected {step.expected}",
                        DriveFault(FaultKind.STATE_TIMEOUT, nid, "mode not accepted", self.clock()),
                    )
        self.op_heartbeat.clear()
        self.send_nmt(codec.NmtCommand.START)
        try:
            await asyncio.wait_for(self.op_heartbeat.wait(), s.startup_timeout)
        except TimeoutError:
            msg = (f"drive node {nid}: no Operational heartbeat within {s.startup_timeout:.2f} s after NMT start "
                   f"(0x1017 = {s.heartbeat_ms} ms)")
            raise DriveError(msg, DriveFault(FaultKind.NEVER_HEARD, nid, msg, self.clock())) from None
        for cw, want, name in (
            (CW_SHUTDOWN, State402.READY_TO_SWITCH_ON, "shutdown (0x06)"),
            (CW_SWITCH_ON, State402.SWITCHED_ON, "switch on (0x07)"),
            (CW_ENABLE_OPERATION, State402.OPERATION_ENABLED, "enable operation (0x0F)"),
        ):
            await self.write_controlword(cw)
            await self.wait_state((want,), name)
        self.last_heartbeat = self.clock()
        self.enabled = True

    async def disable(self) -> None:
        """Disable voltage (controlword 0x00), confirmed as Switch on disabled."""
        await self.write_controlword(CW_DISABLE_VOLTAGE)
        await self.wait_state((State402.SWITCH_ON_DISABLED,))

    async def quick_stop(self) -> None:
        await self.write_controlword(CW_QUICK_STOP)

    # ------------------------------------------------------------------ NMT, SDO
    def send_nmt(self, command: int) -> None:
        try:
            self.remote.nmt.send_command(int(command))
        except can.CanError as exc:
            msg = f"drive node {self.node_id}: NMT 0x{int(command):02X}: send failed: {exc}"
            raise DriveError(msg, DriveFault(FaultKind.SEND_FAILED, None, msg, self.clock())) from None

    async def read_state(self) -> State402:
        data = await self.sdo_read(0x6041, 0, "statusword")
        words = statuswords(data)
        self.statusword = words[0]
        states = [decode_statusword(w) for w in words]
        for st in states:
            if is_fault(st):
                return st
        return states[0] if all(st is states[0] for st in states) else State402.UNKNOWN

    async def wait_state(self, wanted: tuple[State402, ...], step: str = "") -> State402:
        end = self.clock() + self.settings.state_timeout
        while True:
            state = await self.read_state()
            if state in wanted:
                return state
            if is_fault(state) and State402.FAULT not in wanted:
                msg = f"drive node {self.node_id}: statusword 0x{self.statusword:04X} shows {state.value} during {step or 'bring-up'}"
                raise DriveError(msg, DriveFault(FaultKind.STATUSWORD_FAULT, self.node_id, msg, self.clock(), self.statusword))
            if self.clock() >= end:
                msg = (f"drive node {self.node_id}: {step or 'state change'} not confirmed within {self.settings.state_timeout:.2f} s "
                       f"(statusword 0x{self.statusword:04X} = {state.value}, wanted {wanted[0].value})")
                raise DriveError(msg, DriveFault(FaultKind.STATE_TIMEOUT, self.node_id, msg, self.clock(), self.statusword))
            await asyncio.sleep(STATE_POLL)

    async def write_controlword(self, cw: int) -> None:
        await self.sdo_write(0x6040, 0, codec.pack_value(cw, "u16"), f"controlword 0x{cw:02X}")

    async def sdo_write(self, index: int, sub: int, data: bytes, what: str) -> None:
        await self._sdo(self.remote.sdo.download, (index, sub, data), f"write {index:04X}:{sub:02X} ({what})")

    async def sdo_read(self, index: int, sub: int, what: str) -> bytes:
        data: bytes = await self._sdo(self.remote.sdo.upload, (index, sub), f"read {index:04X}:{sub:02X} ({what})")
        return data

    async def _sdo(self, fn: Callable[..., Any], args: tuple, text: str) -> Any:
        nid = self.node_id
        async with self.lock:
            try:
                return await asyncio.to_thread(fn, *args)
            except canopen.SdoAbortedError as exc:
                msg = f"drive node {nid}: SDO {text} aborted: {codec.abort_text(exc.code)}"
                raise DriveError(msg, DriveFault(FaultKind.SDO_ABORT, nid, msg, self.clock(), exc.code)) from None
            except canopen.SdoCommunicationError as exc:
                msg = f"drive node {nid} does not answer: SDO {text}: {exc} within {self.settings.sdo_timeout:.2f} s"
                raise DriveError(msg, DriveFault(FaultKind.NO_ANSWER, nid, msg, self.clock())) from None
            except can.CanError as exc:
                msg = f"drive node {nid}: SDO {text}: send failed: {exc}"
                raise DriveError(msg, DriveFault(FaultKind.SEND_FAILED, None, msg, self.clock())) from None


def statuswords(data: bytes) -> tuple[int, ...]:
    """One statusword, or two (a 32-bit ZLAC 6041: high half left, low half right, §2.1)."""
    if len(data) >= 4 and data[2:4] != b"\0\0":
        value = int.from_bytes(data[:4], "little")
        return (value >> 16, value & 0xFFFF)
    return (int.from_bytes(data[:2].ljust(2, b"\0"), "little"),)
