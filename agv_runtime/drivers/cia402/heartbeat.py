"""This computer's heartbeat (cia402 drives consume it through 0x1016 and act on its loss by
0x6007): one frame every ``period`` s from a loop task, for as long as the context is entered.

Sent from the event loop through the controller's send path rather than canopen's
``send_periodic`` (a python-can cyclic task): that path reports every frame for recording and
turns a failed send into a fault, which a bus-side cyclic task would do neither of.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Optional

from agv_runtime.drivers.cia402 import codec


class HeartbeatProducer:
    def __init__(self, send: Callable[[int, bytes], object], node_id: int, period: float):
        self._send = send
        self._frame = codec.heartbeat_frame(node_id, codec.NmtState.OPERATIONAL)
        self._period = period
        self._task: Optional[asyncio.Task] = None

    def __enter__(self) -> HeartbeatProducer:
        self._task = asyncio.get_running_loop().create_task(self._run(), name="cia402-master-heartbeat")
        return self

    def __exit__(self, *exc) -> None:
        if self._task is not None:
            self._task.cancel()
            self._task = None

    async def _run(self) -> None:
        while True:
            self._send(*self._frame)
            await asyncio.sleep(self._period)
