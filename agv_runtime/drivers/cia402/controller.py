"""DriveController: the two wheel drives over CANopen CiA 402 profile velocity (asyncio shell).

Parts, each with one lifecycle, entered on the controller's exit stack by :meth:`start` and
left by :meth:`close`:

* :class:`~agv_runtime.drivers.cia402.link.CanLink`: the bus, canopen's network and python-can's
  ``Notifier(loop=...)``: every frame in and out is dispatched on the event loop and reported
  (``on_frame``) with its stamp on the injected clock, the one the feedback carries;
* :class:`~agv_runtime.drivers.cia402.heartbeat.HeartbeatProducer`: this computer's heartbeat
  (cia402 with ``comm_loss_ms``), from the first SDO of the bring-up on;
* per node a :class:`~agv_runtime.drivers.cia402.node.DriveNode`: canopen's NMT master,
  heartbeat consumer and EMCY consumer, the SDO bring-up.

What stays here is the controller's own job: the per-period path (:meth:`command_wheels`, one
RPDO per node out; the TPDO decode in, never blocking), supervision (:meth:`supervise`: drive
heartbeat timeouts, the command timeout, the RPDO keep-alive, recovery) and the fault latch.
SDO transfers happen only during bring-up, recovery and stop.

Safety: the drives are configured to stop by themselves when this computer goes quiet (0x2000
on the ZLAC8015D, the 0x1016 heartbeat consumer with 0x6007 on CiA 402 drives); any fault
here latches, zeroes the surviving drive, quick-stops the faulted one and reports a typed event;
recovery is a full re-init that never resumes the old target (can_drive.md §1.3).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import Any, Optional

import can

from agv_runtime.drivers.cia402 import codec
from agv_runtime.drivers.cia402.bus import BusOpenError
from agv_runtime.drivers.cia402.events import DriveError, DriveEvent, DriveFault, DriveState, EventKind, FaultKind
from agv_runtime.drivers.cia402.feedback import FeedbackDecoder
from agv_runtime.drivers.cia402.heartbeat import HeartbeatProducer
from agv_runtime.drivers.cia402.link import CanLink
from agv_runtime.drivers.cia402.node import DriveNode
from agv_runtime.drivers.cia402.profiles import LEFT, RIGHT, SIDES, PdoLayout, build_profile, wheel_scaling
from agv_runtime.drivers.cia402.settings import BusSettings, DriveSettings
from agv_runtime.drivers.cia402.state_machine import State402, decode_statusword, is_fault
from agv_runtime.wheels import saturate_wheels

log = logging.getLogger(__name__)

FrameCallback = Callable[[str, can.Message, float], None]
EventCallback = Callable[[DriveEvent], None]

_EVENTS_KEPT = 500
RECOVERY_LOG_PERIOD = 30.0  # s: failed recoveries in a row are logged at most this often


@dataclass(frozen=True)
class WheelFeedback:
    """Newest drive feedback. Wheel angular speeds (rad/s) and cumulative, wrap-free wheel angles
    (rad) at the wheel after the gear, + = the wheel moves the robot forward. ``stamp`` is the
    receipt time (controller clock, s) of the newest TPDO. ``state`` is the controller state."""

    stamp: float
    left_rad_s: float
    right_rad_s: float
    left_pos_rad: float
    right_pos_rad: float
    state: DriveState
    fault: Optional[DriveFault]


class DriveController:
    """Brings up, commands and supervises the two wheel drives.

    ``bus_settings``/``settings``: what to open and how the drives are addressed and supervised
    (the shell maps ``can.*``/``drives.*`` onto them). ``bus``: an open python-can bus (tests,
    simulator; not shut down here) or None to open ``bus_settings``'. ``clock``: monotonic
    seconds, used for every stamp and timeout. ``on_frame(direction, msg, stamp)`` ("rx"/"tx";
    for "rx" the receipt stamp the feedback decoder used) and ``on_event(DriveEvent)`` are called
    on the event-loop thread. ``async with DriveController(...)`` is :meth:`start` ...
    :meth:`stop` + :meth:`close`.
    """

    def __init__(
        self,
        bus_settings: BusSettings,
        settings: DriveSettings,
        bus: Optional[can.BusABC] = None,
        clock: Callable[[], float] = time.monotonic,
        on_frame: Optional[FrameCallback] = None,
        on_event: Optional[EventCallback] = None,
    ):
        self.settings = settings
        self.profile = build_profile(settings)
        self.scaling = wheel_scaling(settings)
        self._clock = clock
        self._on_frame = on_frame
        self._on_event = on_event
        self._link = CanLink(bus_settings, self._on_rx, self._on_tx if on_frame is not None else None,
                             self._on_receive_error, bus=bus, clock=clock)
        self._parts = contextlib.ExitStack()
        self._nodes: list[DriveNode] = []
        self._tpdos: dict[int, tuple[DriveNode, PdoLayout]] = {}
        self._state = DriveState.IDLE
        self._fault: Optional[DriveFault] = None
        self._target = {LEFT: 0, RIGHT: 0}
        # TPDO -> wheel speeds/angles: the pure decoder replay uses too.
        self._decoder = FeedbackDecoder(self.profile, self.scaling)
        self._last_command = 0.0
        self._last_rpdo = 0.0
        self._last_recovery = 0.0
        self._last_supervise: Optional[float] = None
        self._judge_heartbeats_at = 0.0
        self._recovery: Optional[asyncio.Task] = None
        self._background: set[asyncio.Task] = set()
        self._sending_zero = False
        self._closed = False
        self.events: list[DriveEvent] = []
        self.error_frames = 0
        self._failed_recoveries = 0  # in a row, since the last recovery
        self._failure_logged_at = -float("inf")

    # ------------------------------------------------------------------ public API
    @property
    def healthy(self) -> bool:
        """True while every drive is in Operation enabled and no fault is latched."""
        return self._state is DriveState.ENABLED and self._fault is None and all(n.enabled for n in self._nodes)

    @property
    def state(self) -> DriveState:
        return self._state

    @property
    def fault(self) -> Optional[DriveFault]:
        return self._fault

    @property
    def last_rx_stamp(self) -> Optional[float]:
        """Receipt stamp (controller clock, s) of the newest received frame."""
        return self._link.last_rx_stamp

    async def __aenter__(self) -> DriveController:
        try:
            await self.start()
        except BaseException:
            self.close()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        try:
            await self.stop()
        except DriveError as err:  # a drive did not confirm; it stops itself on comm loss
            log.warning("%s", err)
        finally:
            self.close()

    async def start(self) -> None:
        """Open the bus and bring every drive to Operation enabled; raises :class:`DriveError`."""
        self._state = DriveState.STARTING
        try:
            self._parts.enter_context(self._link)
        except BusOpenError as exc:
            self._state = DriveState.IDLE
            raise DriveError(str(exc)) from None
        for layout in self.profile.nodes:
            node = DriveNode.create(layout, self.settings, self._clock)
            self._link.add_node(node.remote)
            node.remote.nmt.add_heartbeat_callback(functools.partial(self._on_heartbeat, node))
            node.remote.emcy.add_callback(functools.partial(self._on_emcy, node))
            self._nodes.append(node)
            for tpdo in layout.tpdos:
                self._tpdos[tpdo.cob_id] = (node, tpdo)
        s = self.settings
        if self.profile.name == "cia402" and s.comm_loss_ms:
            # From the first SDO on: a drive still watching a previous master's heartbeat (0x1016)
            # must not time out in the middle of this bring-up.
            self._parts.enter_context(HeartbeatProducer(self._send, s.master_node_id, s.master_heartbeat_ms / 1000.0))
        try:
            for node in self._nodes:
                await self._bring_up(node)
        except DriveError:
            for node in self._nodes:
                if node.enabled:
                    node.enabled = False
                    with contextlib.suppress(DriveError):
                        await node.write_controlword(0x00)
            self._state = DriveState.FAULT
            raise
        now = self._clock()
        self._target = {LEFT: 0, RIGHT: 0}
        self._last_command = now
        self._state = DriveState.ENABLED
        self._send_rpdos(now)
        self._emit(EventKind.ENABLED, "all drives in Operation enabled")

    def command_wheels(self, left_rad_s: float, right_rad_s: float) -> bool:
        """Command wheel angular speeds (rad/s at the wheel, + = robot forward); non-blocking.

        Sends one RPDO per node at once. Beyond ``drives.max_motor_rpm`` both wheels are scaled
        by one factor (curvature kept). Ignored (returns False, wheels stay at zero) while the
        drives are not healthy. Call on the event-loop thread.
        """
        now = self._clock()
        self._last_command = now
        if not self.healthy:
            return False
        lr = self.scaling.motor_rpm(LEFT, left_rad_s)
        rr = self.scaling.motor_rpm(RIGHT, right_rad_s)
        lr, rr = saturate_wheels(lr, rr, self.settings.max_motor_rpm)
        self._target = {LEFT: self.profile.command_raw(lr), RIGHT: self.profile.command_raw(rr)}
        self._send_rpdos(now)
        return self.healthy

    def feedback(self) -> WheelFeedback:
        w = self._decoder.state()
        return WheelFeedback(
            stamp=w.stamp,
            left_rad_s=w.left_rad_s,
            right_rad_s=w.right_rad_s,
            left_pos_rad=w.left_pos_rad,
            right_pos_rad=w.right_pos_rad,
            state=self._state,
            fault=self._fault,
        )

    async def run(self) -> None:
        """Supervise until cancelled: drive heartbeats, command timeout, RPDO keep-alive and
        recovery of faulted drives. (This computer's own heartbeat, cia402, runs from start()
        until close().)"""
        try:
            while True:
                self.supervise(self._clock())
                await asyncio.sleep(self._next_supervision(self._clock()))
        finally:
            if self._recovery is not None and not self._recovery.done():
                self._recovery.cancel()

    def _next_supervision(self, now: float) -> float:
        """Seconds until the next :meth:`supervise`: ``supervision_period`` while anything is in
        flux (start-up, fault, recovery, stop); while enabled, until the earliest check can fire
        (a heartbeat deadline, the command timeout, the RPDO keep-alive), never sooner than
        ``supervision_period``. Every one of those deadlines only moves later between two steps
        (a heartbeat, a command, an RPDO sent), so no check fires later than with a fixed period;
        the loop just wakes about 25 times a second instead of 100 at T = 80 ms."""
        s = self.settings
        period = s.supervision_period
        if self._state is not DriveState.ENABLED or self._fault is not None:
            return period
        due = self._last_rpdo + s.rpdo_period
        if any(self._target.values()):
            due = min(due, self._last_command + s.command_timeout)
        timeout = s.heartbeat_timeout
        for node in self._nodes:
            if node.enabled and node.last_heartbeat is not None:
                due = min(due, node.last_heartbeat + timeout)
        return max(period, due - now)

    def supervise(self, now: float) -> None:
        """One supervision step at time ``now`` (what :meth:`run` does every period).

        After a step that comes more than half a heartbeat timeout after the previous one (this
        process was stalled: CPU load, a long GC pause), drive heartbeats are judged again only
        one heartbeat period later: the heartbeats that arrived during the stall are still
        queued behind this step (python-can's reader, the loop's ready queue) and a drive that
        kept talking must not be declared lost for this computer's own pause. A drive that
        really went silent is then caught at most one heartbeat period later."""
        s = self.settings
        timeout = s.heartbeat_timeout
        if self._last_supervise is not None and now - self._last_supervise > timeout / 2:
            self._judge_heartbeats_at = now + s.heartbeat_ms / 1000.0
        self._last_supervise = now
        judge = now >= self._judge_heartbeats_at
        for node in self._nodes:
            if judge and node.enabled and node.last_heartbeat is not None and now - node.last_heartbeat > timeout:
                self._report(DriveFault(
                    FaultKind.HEARTBEAT_LOST, node.node_id,
                    f"drive node {node.node_id}: no heartbeat for {now - node.last_heartbeat:.3f} s "
                    f"(limit {timeout:.3f} s = {s.heartbeat_loss_factor} x {s.heartbeat_ms} ms)",
                    now,
                ))
        if any(self._target.values()) and now - self._last_command > s.command_timeout:
            self._target = {LEFT: 0, RIGHT: 0}
            self._emit(EventKind.COMMAND_TIMEOUT, f"no wheel command for {now - self._last_command:.3f} s: zero")
            self._send_rpdos(now)
        if self._state is not DriveState.IDLE and now - self._last_rpdo >= s.rpdo_period:
            self._send_rpdos(now)
        if self._state in (DriveState.ENABLED, DriveState.RECOVERING) and not self._link.receiving:
            # A receive error ended python-can's reader (on a file-descriptor bus it goes to the
            # loop's exception handler instead; heartbeat loss catches that within ~2.5 periods).
            self._report(DriveFault(FaultKind.BUS_ERROR, None, "CAN receiver stopped", now))
        if (
            s.auto_recover
            and self._state in (DriveState.FAULT, DriveState.RECOVERING)
            and any(n.fault is not None for n in self._nodes)
            and (self._recovery is None or self._recovery.done())
            and now - self._last_recovery >= s.recovery_interval
        ):
            self._last_recovery = now
            self._recovery = asyncio.get_running_loop().create_task(self._recover())

    async def stop(self) -> None:
        """Zero both wheels, wait (``drives.stop_timeout``) for standstill, then disable voltage
        (controlword 0x00, Switch on disabled confirmed). Raises DriveError if a drive did not."""
        if self._recovery is not None and not self._recovery.done():
            self._recovery.cancel()
        was = self._state
        self._state = DriveState.STOPPING
        self._target = {LEFT: 0, RIGHT: 0}
        self._send_rpdos(self._clock())
        if was in (DriveState.ENABLED, DriveState.FAULT, DriveState.RECOVERING):
            end = self._clock() + self.settings.stop_timeout
            while self._clock() < end and any(abs(rpm) >= 1.0 for rpm in self._decoder.speeds_rpm()):
                await asyncio.sleep(0.01)
        errors = []
        for node in self._nodes:
            node.enabled = False
            lost = node.fault is not None and node.fault.kind in (FaultKind.HEARTBEAT_LOST, FaultKind.NEVER_HEARD)
            if lost:
                continue
            try:
                await node.disable()
            except DriveError as exc:
                errors.append(str(exc))
        self._state = DriveState.STOPPED
        self._emit(EventKind.STOPPED, "drives zeroed and disabled")
        if errors:
            raise DriveError("; ".join(errors))

    def close(self) -> None:
        """Stop receiving and the heartbeat; shut the bus down if this controller opened it."""
        self._closed = True
        for task in list(self._background):
            task.cancel()
        if self._recovery is not None and not self._recovery.done():
            self._recovery.cancel()
        self._parts.close()

    # ------------------------------------------------------------------ recovery
    async def _bring_up(self, node: DriveNode) -> None:
        node.enabled = False
        # Before the first TPDO of the (re-)init: the next position reading is a new zero, the
        # total is kept (odometry continues across a re-init, e.g. a drive that rebooted).
        self._decoder.restart(node.layout.sides)
        await node.bring_up()

    async def _recover(self) -> None:
        faulted = [n for n in self._nodes if n.fault is not None]
        self._state = DriveState.RECOVERING
        self._link.restart_receiver()  # a receive error ended python-can's reader: the bus may be back
        try:
            for node in faulted:
                await self._bring_up(node)
        except DriveError as exc:
            self._state = DriveState.FAULT
            self._emit(EventKind.RECOVERY_FAILED, f"recovery failed: {exc}", exc.fault.node_id if exc.fault else None, exc.fault)
            return
        for node in faulted:
            node.fault = None
        self._fault = None
        self._target = {LEFT: 0, RIGHT: 0}  # never resume the old target
        self._state = DriveState.ENABLED
        self._emit(EventKind.RECOVERED, f"drive node(s) {', '.join(str(n.node_id) for n in faulted)} re-initialised")

    # ------------------------------------------------------------------ transmit
    def _send_rpdos(self, now: float) -> None:
        self._last_rpdo = now
        for node in self._nodes:
            raw = {side: (self._target[side] if node.enabled else 0) for side in SIDES}
            if not self._send(node.layout.rpdo.cob_id, self.profile.encode_rpdo(node.layout, raw)):
                return

    def _send(self, cob_id: int, data: bytes) -> bool:
        try:
            return self._link.send(cob_id, data)
        except can.CanError as exc:
            self._report(DriveFault(FaultKind.SEND_FAILED, None, f"CAN send of 0x{cob_id:03X} failed: {exc}", self._clock()))
            return False

    def _on_tx(self, msg: can.Message, t: float) -> None:
        if self._on_frame is not None:
            self._on_frame("tx", msg, t)

    # ------------------------------------------------------------------ receive (loop thread)
    def _on_rx(self, msg: can.Message, t: float) -> None:
        """Every received frame, first of all listeners; heartbeats, EMCYs and SDO answers then
        go on to canopen (:meth:`_on_heartbeat`, :meth:`_on_emcy`)."""
        if self._closed:
            return
        if self._on_frame is not None:
            self._on_frame("rx", msg, t)
        if msg.is_error_frame:
            self._on_error_frame(msg, t)
            return
        if msg.is_extended_id or msg.is_remote_frame:
            return
        route = self._tpdos.get(msg.arbitration_id)
        if route is not None:
            self._on_tpdo(route[0], route[1], bytes(msg.data), t)

    def _on_receive_error(self, exc: Exception, t: float) -> None:
        if not self._closed:
            self._report(DriveFault(FaultKind.BUS_ERROR, None, f"CAN receive failed: {exc}", t))

    def _on_heartbeat(self, node: DriveNode, state: int) -> None:
        """canopen's heartbeat consumer: ``state`` is the NMT state byte (toggle bit masked)."""
        if self._closed:
            return
        t = self._link.last_rx_stamp if self._link.last_rx_stamp is not None else self._clock()
        node.heard(state, t)
        if state != codec.NmtState.OPERATIONAL and node.enabled:
            what = "boot-up (the drive restarted)" if state == codec.NmtState.BOOT_UP else f"NMT state 0x{state:02X}"
            self._report(DriveFault(FaultKind.REBOOTED, node.node_id, f"drive node {node.node_id}: {what}", t, state))

    def _on_emcy(self, node: DriveNode, emcy: Any) -> None:
        """canopen's EMCY consumer: ``emcy`` a :class:`canopen.emcy.EmcyError` (code, register, data)."""
        if self._closed:
            return
        t = self._link.last_rx_stamp if self._link.last_rx_stamp is not None else self._clock()
        code = int(emcy.code)
        if code & 0xFF00 == 0:  # 00xx: error reset / no error (CiA 301)
            self._emit(EventKind.EMCY_RESET, f"drive node {node.node_id}: EMCY error reset", node.node_id)
            return
        if not node.enabled:
            # During bring-up or while already faulted: the statusword checks of the (re-)init
            # decide; a stale EMCY (e.g. a previous master's heartbeat loss) is no new fault.
            self._emit(EventKind.EMCY_INFO, f"drive node {node.node_id}: EMCY {codec.emcy_text(code)} while not enabled", node.node_id)
            return
        self._report(DriveFault(
            FaultKind.EMCY, node.node_id,
            f"drive node {node.node_id}: EMCY {codec.emcy_text(code)}, error register 0x{emcy.register:02X}, "
            f"data {bytes(emcy.data).hex(' ')}",
            t, code,
        ))

    def _on_tpdo(self, node: DriveNode, tpdo: PdoLayout, data: bytes, t: float) -> None:
        values = self._decoder.decode_tpdo(tpdo, data, t)
        if values is None:
            return  # wrong length: not our mapping (yet)
        for entry, value in values:
            if entry.field == "statusword":
                node.statusword = value
                state = decode_statusword(value)
                if node.enabled and is_fault(state):
                    self._report(DriveFault(
                        FaultKind.STATUSWORD_FAULT, node.node_id,
                        f"drive node {node.node_id}: statusword 0x{value:04X} shows {state.value}", t, value))
                elif node.enabled and state is not State402.OPERATION_ENABLED:
                    self._report(DriveFault(
                        FaultKind.STATE_LOST, node.node_id,
                        f"drive node {node.node_id}: left Operation enabled, statusword 0x{value:04X} = {state.value}", t, value))

    def _on_error_frame(self, msg: can.Message, t: float) -> None:
        self.error_frames += 1
        info = codec.classify_error_frame(msg.arbitration_id, bytes(msg.data))
        if info.severe:
            kind = FaultKind.BUS_OFF if info.bus_off else FaultKind.BUS_ERROR
            self._report(DriveFault(kind, None, f"CAN {info.text}", t, msg.arbitration_id))
            return
        self._emit(EventKind.BUS_WARNING, f"CAN {info.text}")
        if info.restarted and self._fault is not None and self._fault.kind in (FaultKind.BUS_OFF, FaultKind.BUS_ERROR):
            # SocketCAN's restart-ms (or `ip link set can0 type can restart`) brought the
            # controller back: the bus is usable now, re-initialise at the next supervision
            # step instead of waiting out recovery_interval.
            log.info("CAN controller restarted after %s: re-initialising the drives", self._fault.message)
            self._last_recovery = -float("inf")

    # ------------------------------------------------------------------ faults
    def _report(self, fault: DriveFault) -> None:
        hit = [n for n in self._nodes if fault.node_id is None or n.node_id == fault.node_id]
        if fault.kind is FaultKind.BUS_OFF and self._fault is not None and self._fault.kind is FaultKind.SEND_FAILED:
            # The sends failed first (ENOBUFS), the bus-off error frame says why: latch the cause.
            self._fault = fault
            for node in hit:
                node.fault = fault
            self._emit(EventKind.FAULT, fault.message, None, fault)
            return
        new = [n for n in hit if n.fault is None]
        if not new:
            return
        for node in new:
            node.fault = fault
            node.enabled = False
        if self._fault is None:
            self._fault = fault
        self._target = {LEFT: 0, RIGHT: 0}
        if self._state in (DriveState.ENABLED, DriveState.RECOVERING):
            self._state = DriveState.FAULT
        self._last_recovery = fault.stamp
        self._emit(EventKind.FAULT, fault.message, fault.node_id, fault)
        if not self._sending_zero:
            self._sending_zero = True
            try:
                self._send_rpdos(self._clock())  # zero on every node, the survivor included
            finally:
                self._sending_zero = False
        if fault.kind not in (FaultKind.SEND_FAILED, FaultKind.BUS_OFF) and self._link.loop is not None:
            for node in new:
                self._spawn(self._quick_stop(node))

    def _log_recovery_failure(self, event: DriveEvent) -> None:
        """A bus that stays off (no ``restart-ms``), a drive unplugged for an hour: recovery
        fails every ``recovery_interval``. The first failure is logged, then one line every
        ``RECOVERY_LOG_PERIOD`` s with the count, not a warning a second for hours."""
        self._failed_recoveries += 1
        if event.stamp - self._failure_logged_at < RECOVERY_LOG_PERIOD:
            return
        self._failure_logged_at = event.stamp
        if self._failed_recoveries == 1:
            log.warning("%s", event.message)
        else:
            log.warning("%s (%d failed attempts so far; retrying every %g s)", event.message,
                        self._failed_recoveries, self.settings.recovery_interval)

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _quick_stop(self, node: DriveNode) -> None:
        try:
            await node.quick_stop()
        except DriveError as exc:  # best effort: the drive may be gone
            log.debug("quick stop of node %d failed: %s", node.node_id, exc)

    def _emit(self, kind: EventKind, text: str, node_id: Optional[int] = None, fault: Optional[DriveFault] = None) -> None:
        event = DriveEvent(kind, self._clock(), text, node_id, fault)
        self.events.append(event)
        if len(self.events) > _EVENTS_KEPT:
            del self.events[:100]
        if kind is EventKind.RECOVERY_FAILED:
            self._log_recovery_failure(event)
        elif kind is EventKind.FAULT:
            log.warning("%s", text)
        elif kind is EventKind.RECOVERED:
            if self._failed_recoveries > 1:
                log.info("drives recovered after %d failed attempt(s)", self._failed_recoveries)
            self._failed_recoveries = 0
            self._failure_logged_at = -float("inf")
        if self._on_event is not None:
            self._on_event(event)
