"""Typed fault and event values the drive controller reports upward."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Optional


class DriveState(StrEnum):
    """The drive controller's state (WheelFeedback.state). A StrEnum: diagnostics, telemetry and
    ``agv drive-jog`` print its value, and it compares equal to that string."""

    IDLE = "idle"
    STARTING = "starting"
    ENABLED = "enabled"
    FAULT = "fault"
    RECOVERING = "recovering"
    STOPPING = "stopping"
    STOPPED = "stopped"


class FaultKind(str, Enum):
    NO_ANSWER = "no_answer"  # SDO timeout / no reply at all
    NEVER_HEARD = "never_heard"  # no heartbeat within the start-up timeout
    HEARTBEAT_LOST = "heartbeat_lost"  # ~2.5 heartbeat periods of silence
    REBOOTED = "rebooted"  # boot-up frame or a heartbeat state other than Operational
    EMCY = "emcy"
    STATUSWORD_FAULT = "statusword_fault"  # the statusword shows Fault / Fault reaction active
    STATE_LOST = "state_lost"  # the drive left Operation enabled without being told to
    SDO_ABORT = "sdo_abort"
    STATE_TIMEOUT = "state_timeout"  # a CiA 402 step not confirmed on the statusword in time
    BUS_OFF = "bus_off"
    BUS_ERROR = "bus_error"  # severe error frame: error passive, no ACK, TX timeout
    SEND_FAILED = "send_failed"


@dataclass(frozen=True)
class DriveFault:
    kind: FaultKind
    node_id: Optional[int]  # None: the whole bus
    message: str
    stamp: float
    code: Optional[int] = None  # EMCY error code, SDO abort code, error-frame flags


class EventKind(str, Enum):
    FAULT = "fault"
    RECOVERED = "recovered"
    RECOVERY_FAILED = "recovery_failed"
    COMMAND_TIMEOUT = "command_timeout"
    BUS_WARNING = "bus_warning"
    EMCY_RESET = "emcy_reset"
    EMCY_INFO = "emcy_info"  # an EMCY from a drive not enabled (bring-up, already faulted): no new fault
    ENABLED = "enabled"
    STOPPED = "stopped"


@dataclass(frozen=True)
class DriveEvent:
    kind: EventKind
    stamp: float
    message: str
    node_id: Optional[int] = None
    fault: Optional[DriveFault] = None


class DriveError(Exception):
    """Bring-up or shutdown failed; the message is one line naming the node and the step."""

    def __init__(self, message: str, fault: Optional[DriveFault] = None):
        super().__init__(message)
        self.fault = fault
