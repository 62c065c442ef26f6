"""`recorder.*`: MCAP logging (bytes, seconds)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agv_runtime.config.loader import ConfigError, spec


@dataclass(frozen=True)
class RecorderConfig:
    enabled: bool = spec(True, doc="record MCAP logs at all (false: no recorder, no log folder)")
    dir: str = spec("logs", doc="directory for MCAP files (relative: to the config file's folder)")
    prefix: str = spec("agv", doc="file names are <prefix>_<UTC date-time>_<seq>.mcap")
    compression: Literal["zstd", "lz4", "none"] = spec("zstd", doc="chunk compression of the MCAP files")
    chunk_size: int = spec(
        256 * 1024, ge=1024, le=64 * 1024 * 1024,
        doc="a chunk is closed once it holds this many uncompressed bytes",
    )
    chunk_max_age: float = spec(
        0.5, gt=0.0, le=1.0,
        doc="a chunk is also closed once its first message is this old (s): bounds what a crash loses",
    )
    max_file_bytes: int = spec(512 * 1024 * 1024, ge=64 * 1024, doc="rotate to a new file past this size")
    max_file_seconds: float = spec(600.0, gt=0.0, doc="rotate to a new file after this long (s)")
    min_free_bytes: int = spec(
        100 * 1024 * 1024, ge=0,
        doc="below this much free disk (never less than the ~1.2 MB needed to finish the open file) the "
            "oldest own files are deleted; if that is not enough, recording pauses with an alarm and resumes "
            "in a new file when there is room (bytes)",
    )
    retention_bytes: int = spec(
        32 * 1024 ** 3, ge=0,
        doc="our files (<prefix>_*.mcap, the one being written included) together stay below this: the oldest "
            "finished ones are deleted (bytes; 0 = no limit). Default: half of a 64 GB disk",
    )
    retention_age: float = spec(
        7 * 24 * 3600.0, ge=0.0,
        doc="a finished file last written longer ago than this is deleted (s; 0 = no limit). Default: 7 days",
    )
    retry_seconds: float = spec(
        5.0, ge=0.05, le=3600.0,
        doc="while recording is paused by a write error or a full disk, try again this often (s)",
    )
    queue_size: int = spec(
        4096, ge=16,
        doc="messages buffered for the writer thread; beyond it they are dropped and counted (per topic)",
    )
    essential_reserve: int = spec(
        16384, ge=0,
        doc="extra queue room only /runtime/tick, /lidar/telegram and /can/rx may use, so replay inputs are not dropped",
    )
    fsync: bool = spec(True, doc="fsync after each chunk (survives power loss, not just a crash)")

    def validate(self) -> None:
        if not self.dir:
            raise ConfigError("dir", "expected a non-empty directory")
        if not self.prefix or "/" in self.prefix:
            raise ConfigError("prefix", "expected a non-empty file name prefix without '/'")
