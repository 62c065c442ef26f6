"""CANopen CiA 402 wheel drives: bus factory, pure codecs, profiles and the asyncio controller.

Depends on python-can, canopen and agv_runtime's value types only (README, layer map): the
shell maps the ``can.*`` / ``drives.*`` config onto :class:`BusSettings` / :class:`DriveSettings`
(agv_runtime/runtime/device_settings.py); the `agv drive-jog` command lives in agv_runtime/cli.
"""

from agv_runtime.drivers.cia402.bus import BusOpenError, open_bus
from agv_runtime.drivers.cia402.controller import DriveController, WheelFeedback
from agv_runtime.drivers.cia402.events import DriveError, DriveEvent, DriveFault, DriveState, EventKind, FaultKind
from agv_runtime.drivers.cia402.settings import BusSettings, DriveSettings

__all__ = [
    "BusOpenError",
    "BusSettings",
    "DriveController",
    "DriveError",
    "DriveEvent",
    "DriveFault",
    "DriveSettings",
    "DriveState",
    "EventKind",
    "FaultKind",
    "WheelFeedback",
    "open_bus",
]
