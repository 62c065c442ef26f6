"""Zenoh telemetry: state publishing, remote commands, liveliness.

Public API: :class:`Telemetry`, :class:`TelemetryError`, the command types
(:class:`GoalCommand`, :class:`StopCommand`, :class:`ReleaseCommand`),
:func:`map_goal_validator`, :func:`session_config`; payload builders in :mod:`.payloads`.
"""

from agv_runtime.telemetry.commands import (
    Command,
    CommandRejected,
    GoalCommand,
    GoalValidator,
    InitialPoseCommand,
    ReleaseCommand,
    StopCommand,
    map_goal_validator,
    parse_goal,
)
from agv_runtime.telemetry.session import Telemetry, TelemetryError
from agv_runtime.telemetry.session_config import session_config

__all__ = ["Command", "CommandRejected", "GoalCommand", "GoalValidator", "InitialPoseCommand", "ReleaseCommand", "StopCommand",
           "Telemetry", "TelemetryError", "map_goal_validator", "parse_goal", "session_config"]
