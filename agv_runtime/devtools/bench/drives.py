"""`agv bench drives`: cost of the per-period drive path (pure parts): wheel speeds -> RPDO bytes,
TPDO bytes -> feedback values, for both profiles."""

from __future__ import annotations

import argparse
import time

from agv_runtime.config import load_config
from agv_runtime.control.kinematics import wheel_speeds
from agv_runtime.drivers.cia402.profiles import LEFT, RIGHT, build_profile, wheel_scaling
from agv_runtime.runtime.device_settings import drive_settings
from agv_runtime.types import VelocityCommand


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--iterations", type=int, default=20000, help="calls per measurement")


def run(args: argparse.Namespace) -> dict:
    out = {}
    for profile in ("cia402", "zlac8015d"):
        cfg = load_config(None, [f"drives.profile={profile}"]).drives
        settings = drive_settings(cfg)
        p, s = build_profile(settings), wheel_scaling(settings)
        cmd = VelocityCommand(0.4, 0.3)
        t = time.perf_counter()
        for _ in range(args.iterations):
            left, right = wheel_speeds(cmd, cfg.track_width, cfg.wheel_radius, 50.0)
            raw = {LEFT: p.command_raw(s.motor_rpm(LEFT, left)), RIGHT: p.command_raw(s.motor_rpm(RIGHT, right))}
            for node in p.nodes:
                p.encode_rpdo(node, raw)
        enc = (time.perf_counter() - t) / args.iterations * 1e6
        tpdo = p.nodes[0].tpdos[0]
        data = bytes(sum(4 if e.dtype.endswith("32") else 2 for e in tpdo.entries))
        t = time.perf_counter()
        for _ in range(args.iterations):
            p.decode_tpdo(tpdo, data)
        dec = (time.perf_counter() - t) / args.iterations * 1e6
        out[profile] = {"command_to_rpdo_us": round(enc, 2), "tpdo_decode_us": round(dec, 2)}
    return out
