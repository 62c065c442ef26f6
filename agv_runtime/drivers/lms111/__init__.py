"""SICK LMS111 over TCP (CoLa A and CoLa B): pure codec modules and a thin asyncio client.

- :mod:`.framing`: byte stream -> telegrams (both dialects), wrap/unwrap, XOR checksum
- :mod:`.values`: typed parameter readers/writers shared by both dialects
- :mod:`.telegram`: build and parse SOPAS command telegrams, ``sFA`` errors
- :mod:`.scandata`: the LMDscandata telegram, every field, decode and encode
- :mod:`.convert`: decoded scan -> robot-frame :class:`agv_runtime.types.Scan`, :class:`ScanFrame`
- :mod:`.settings`: :class:`Lms111Settings`, what the client is told (the shell maps ``lidar.*``)
- :mod:`.client`: :class:`Lms111Client` (asyncio), imported lazily so the codec stays I/O-free

Depends on numpy and agv_runtime's value types only; the `agv lidar-dump` command lives in
agv_runtime/cli/lidar_dump.py.
"""

from agv_runtime.drivers.lms111.convert import MountPose, ScanFrame, decode_frame, to_scan
from agv_runtime.drivers.lms111.errors import (
    DecodeError,
    LidarError,
    Lms111Error,
    ReplyTimeout,
    SopasError,
    StartupError,
    StreamLost,
)
from agv_runtime.drivers.lms111.framing import (
    ColaAFramer,
    ColaBFramer,
    FramerStats,
    make_framer,
    unwrap_frame,
    wrap_frame,
)
from agv_runtime.drivers.lms111.scandata import (
    Channel,
    DeviceTime,
    Encoder,
    EventInfo,
    Position,
    ScanData,
    decode_scandata,
    encode_scandata,
)
from agv_runtime.drivers.lms111.settings import Lms111Settings
from agv_runtime.drivers.lms111.telegram import Telegram, build_error, build_telegram, parse_telegram

__all__ = [
    "Channel", "ColaAFramer", "ColaBFramer", "DecodeError", "DeviceTime", "Encoder", "EventInfo", "FramerStats",
    "LidarError", "Lms111Error", "Lms111Settings", "MountPose", "Position", "ReplyTimeout", "ScanData", "ScanFrame", "SopasError",
    "StartupError", "StreamLost", "Telegram", "build_error", "build_telegram", "decode_frame", "decode_scandata",
    "encode_scandata", "make_framer", "parse_telegram", "to_scan", "unwrap_frame", "wrap_frame",
]
