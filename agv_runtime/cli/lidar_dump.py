"""`agv lidar-dump`: connect to an LMS111 (real or mock) and print its scans.

With ``--json`` every scan is one JSON object on its own line (a stable contract):
``{"scan_counter", "telegram_counter", "device_time_us", "frequency_hz", "start_angle_rad",
"angle_step_rad", "ranges", "intensities"}``; angles in the robot frame (rad), ranges in metres
with ``null`` for no return, intensities a list or ``null``.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import sys

import numpy as np

from agv_runtime.cli import CliError, add_config_arguments, config_from_args
from agv_runtime.config import ConfigError
from agv_runtime.drivers.lms111.settings import Lms111Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument("--host", help="device address (default: lidar.host)")
    parser.add_argument("--port", type=int, help="TCP port (default: lidar.port)")
    parser.add_argument("--dialect", choices=("cola-a", "cola-b"), help="CoLa dialect (default: lidar.dialect)")
    parser.add_argument("--count", type=int, default=0, metavar="N", help="stop after N scans (default: until Ctrl-C)")
    parser.add_argument("--json", action="store_true", help="one JSON object per scan")


def scan_json(frame) -> str:
    """The JSON line of one :class:`ScanFrame` (the CLI contract)."""
    scan = frame.scan
    ranges = np.round(scan.ranges, 4).astype(object)
    ranges[~scan.valid] = None
    inten = None if scan.intensities is None else np.round(scan.intensities, 3).tolist()
    return json.dumps({
        "scan_counter": frame.scan_counter,
        "telegram_counter": frame.telegram_counter,
        "device_time_us": frame.device_time_us,
        "frequency_hz": frame.frequency_hz,
        "start_angle_rad": scan.angle_min,
        "angle_step_rad": scan.angle_increment,
        "ranges": ranges.tolist(),
        "intensities": inten,
    })


def scan_text(frame) -> str:
    s = frame.scan
    valid = s.ranges[s.valid]
    span = f"{valid.min():.3f}..{valid.max():.3f} m" if valid.size else "no returns"
    return (f"scan {frame.scan_counter} telegram {frame.telegram_counter} t={frame.device_time_us} us "
            f"{frame.frequency_hz:g} Hz: {s.count} beams, {int(s.valid.sum())} valid, {span}")


def run(args: argparse.Namespace) -> int:
    from agv_runtime.runtime.device_settings import lidar_settings

    cfg = config_from_args(args).lidar
    changes = {k: v for k, v in (("host", args.host), ("port", args.port), ("dialect", args.dialect)) if v is not None}
    if args.port is not None and not 1 <= args.port <= 65535:
        raise CliError(f"--port must be 1..65535, got {args.port}")
    cfg = dataclasses.replace(cfg, **changes)
    if args.count < 0:
        raise CliError(f"--count must be >= 0, got {args.count}")
    try:
        cfg.validate()
    except ConfigError as exc:
        raise CliError(f"lidar.{exc}") from None
    return asyncio.run(_dump(lidar_settings(cfg), args.count, args.json))


async def _dump(cfg: Lms111Settings, count: int, as_json: bool) -> int:
    from agv_runtime.drivers.lms111.client import Lms111Client
    from agv_runtime.drivers.lms111.errors import Lms111Error

    done = asyncio.Event()
    seen = 0
    fmt = scan_json if as_json else scan_text

    def on_scan(frame) -> None:
        nonlocal seen
        if count and seen >= count:
            return
        seen += 1
        sys.stdout.write(fmt(frame) + "\n")
        sys.stdout.flush()
        if count and seen >= count:
            done.set()

    client = Lms111Client(cfg, on_scan)
    task = asyncio.ensure_future(client.run_once())
    waiter = asyncio.ensure_future(done.wait())
    await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
    waiter.cancel()
    if task.done():
        exc = task.exception()
        if isinstance(exc, (Lms111Error, OSError)):
            raise CliError(str(exc))
        if exc is not None:
            raise exc
        return 0
    task.cancel()  # clean shutdown: sEN LMDscandata 0, LMCstopmeas
    try:
        await task
    except asyncio.CancelledError:
        pass
    return 0
