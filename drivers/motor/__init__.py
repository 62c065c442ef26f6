"""CANopen CiA 402 wheel drives: bus factory, pure codecs, profiles and the asyncio controller."""

from drivers.motor.bus import BusOpenError, open_bus
from drivers.motor.controller import DriveController, WheelFeedback
from drivers.motor.events import DriveError, DriveEvent, DriveFault, EventKind, FaultKind

__all__ = [
    "BusOpenError",
    "DriveController",
    "DriveError",
    "DriveEvent",
    "DriveFault",
    "EventKind",
    "FaultKind",
    "WheelFeedback",
    "open_bus",
]
