"""CanLink: the bus, canopen's network and python-can's Notifier, with every frame reported.

One lifecycle (``with link:`` on the event-loop thread): open the bus unless one was injected,
start a :class:`can.Notifier` with ``loop=`` so every received frame is dispatched on the event
loop (python-can reads on a thread, or with ``loop.add_reader`` on buses with a file descriptor
such as SocketCAN), stop it and shut an opened bus down on exit.

Receive order, per frame, on the loop thread: first :attr:`CanLink.on_rx` with the frame and its
receipt stamp (the injected clock), which reports it for recording and handles what canopen has
no service for (TPDOs, error frames); then canopen's own listener (SDO responses, the NMT
heartbeat consumer and the EMCY consumer, whose callbacks therefore see the same stamp in
:attr:`CanLink.last_rx_stamp`). Every transmission, the controller's own frames and canopen's
(NMT, SDO requests from worker threads), goes through :meth:`CanLink.send` or canopen's
``send_message`` and is reported to ``on_tx`` with its send stamp. Exact frames in and out are
what replay needs.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable
from typing import Optional

import can
import canopen

from agv_runtime.drivers.cia402.bus import BusOpenError, open_bus
from agv_runtime.drivers.cia402.settings import BusSettings

log = logging.getLogger(__name__)

RxCallback = Callable[[can.Message, float], None]
TxCallback = Callable[[can.Message, float], None]
ErrorCallback = Callable[[Exception, float], None]

NOTIFIER_TIMEOUT = 0.05  # s: the reader thread's recv timeout, i.e. how long stop() may wait


class _Network(canopen.Network):
    """canopen network whose transmissions go through the link (reported for recording). No
    ``check()`` of the reader here: the controller watches :attr:`CanLink.receiving` itself and
    restarts the reader on recovery."""

    def __init__(self, bus: can.BusABC, link: CanLink):
        super().__init__(bus)
        self._link = link

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        msg = can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False, is_remote_frame=remote)
        self._link.transmit(msg)


class _Tap(can.Listener):
    """First listener: stamp, report, route; a failing callback must not starve canopen's."""

    def __init__(self, link: CanLink):
        self._link = link

    def on_message_received(self, msg: can.Message) -> None:
        link = self._link
        t = link.clock()
        link.last_rx_stamp = t
        try:
            link.on_rx(msg, t)
        except Exception as exc:  # as asyncio would report a failing callback of its own
            loop = link.loop
            if loop is not None:
                loop.call_exception_handler({"message": "CAN receive callback failed", "exception": exc})

    def on_error(self, exc: Exception) -> None:
        self._link.on_error(exc, self._link.clock())

    def stop(self) -> None:
        pass


class CanLink:
    """See the module docstring. ``bus``: an open bus to use (not shut down here), or None to
    open ``settings``' bus. Callbacks run on the event-loop thread (``on_tx`` also on SDO worker
    threads, handed to the loop)."""

    def __init__(
        self,
        settings: BusSettings,
        on_rx: RxCallback,
        on_tx: Optional[TxCallback],
        on_error: ErrorCallback,
        bus: Optional[can.BusABC] = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.settings = settings
        self.on_rx = on_rx
        self.on_tx = on_tx
        self.on_error = on_error
        self.clock = clock
        self.bus = bus
        self._own_bus = bus is None
        self.loop: Optional[asyncio.AbstractEventLoop] = None
        self._loop_thread: Optional[int] = None
        self.network: Optional[_Network] = None
        self._notifier: Optional[can.Notifier] = None
        self.last_rx_stamp: Optional[float] = None
        self.closed = False
        # One writer at a time (the remote bus is a websocket; SDO requests come from workers).
        self.send_lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> CanLink:
        """Open (on the loop thread); raises :class:`BusOpenError` if the bus does not open."""
        self.loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        if self.bus is None:
            self.bus = open_bus(self.settings)
        self.network = _Network(self.bus, self)
        self._start_notifier()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop receiving; shut the bus down if this link opened it. Idempotent."""
        self.closed = True
        if self._notifier is not None:
            self._notifier.stop(4 * NOTIFIER_TIMEOUT)
            self._notifier = None
        if self._own_bus and self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def _start_notifier(self) -> None:
        assert self.network is not None and self.bus is not None
        self._notifier = can.Notifier(self.bus, [_Tap(self), *self.network.listeners],
                                      timeout=NOTIFIER_TIMEOUT, loop=self.loop)
        self.network.notifier = self._notifier

    @property
    def receiving(self) -> bool:
        """False once python-can's reader gave up (a receive error ends its thread)."""
        n = self._notifier
        return n is not None and not n.stopped and n.exception is None

    def restart_receiver(self) -> None:
        """A new Notifier after the reader died (recovery: the bus may be back)."""
        if self.closed or self.receiving:
            return
        if self._notifier is not None:
            self._notifier.stop(4 * NOTIFIER_TIMEOUT)
        log.info("CAN receiver restarted")
        self._start_notifier()

    def add_node(self, node: canopen.RemoteNode) -> None:
        assert self.network is not None
        self.network.add_node(node)

    # ------------------------------------------------------------------ transmit
    def send(self, cob_id: int, data: bytes) -> bool:
        """Send a CANopen frame (11-bit id); False after close. Raises :class:`can.CanError`."""
        if self.bus is None or self.closed:
            return False  # closed: callbacks still queued on the loop send nothing
        self.transmit(can.Message(arbitration_id=cob_id, data=data, is_extended_id=False))
        return True

    def transmit(self, msg: can.Message) -> None:
        if self.bus is None or self.closed:
            raise can.CanOperationError("CAN link closed")
        with self.send_lock:
            self.bus.send(msg)
        t = self.clock()
        msg.timestamp = time.time()
        cb, loop = self.on_tx, self.loop
        if cb is None or loop is None:
            return
        try:
            if threading.get_ident() == self._loop_thread:
                # RPDOs and heartbeats sent from the loop (inside a tick, too): reported right
                # after the current callback, not inside it; no self-pipe write, no wake-up.
                loop.call_soon(cb, msg, t)
            else:  # SDO worker threads
                loop.call_soon_threadsafe(cb, msg, t)
        except RuntimeError:  # loop closed
            pass


__all__ = ["BusOpenError", "CanLink"]
