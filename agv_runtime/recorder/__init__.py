"""MCAP recording of everything the runtime sees and does.

Public API: :class:`McapRecorder` (writer thread, rotation, fail-safe), :class:`RecorderStatus`,
:class:`RecorderState`, :class:`RecorderLogHandler`, :data:`CHANNELS` (topic -> schema),
:func:`recover` (``agv log-recover``). Message builders are in :mod:`.messages`.
"""

from agv_runtime.recorder.channels import CHANNELS, TOPICS, ChannelSpec
from agv_runtime.recorder.recover import RecoverError, RecoverReport, recover
from agv_runtime.recorder.writer import McapRecorder, RecorderLogHandler, RecorderState, RecorderStatus

__all__ = ["CHANNELS", "TOPICS", "ChannelSpec", "McapRecorder", "RecorderLogHandler", "RecorderState",
           "RecorderStatus", "RecoverError", "RecoverReport", "recover"]
