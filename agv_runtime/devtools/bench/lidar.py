"""`agv bench lidar`: LMDscandata decode time per telegram at 1081 points (0.25 deg, 270 deg).

Targets (issue 4): <= 100 µs per CoLa B telegram, <= 300 µs per CoLa A telegram, for
:func:`decode_scandata`; also reported: the robot-frame :func:`decode_frame` (decode + Scan),
the framer on a stream of telegrams, and the builder (mock side).
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import numpy as np

from agv_runtime.drivers.lms111.convert import decode_frame
from agv_runtime.drivers.lms111.framing import make_framer
from agv_runtime.drivers.lms111.scandata import Channel, DeviceTime, ScanData, decode_scandata, encode_scandata

TARGET_US = {"cola-b": 100.0, "cola-a": 300.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--points", type=int, default=1081, help="beams per scan (default 1081)")
    parser.add_argument("--repeat", type=int, default=2000, help="decodes per figure (default 2000)")
    parser.add_argument("--seed", type=int, default=1)


def _telegram_scan(points: int, seed: int) -> ScanData:
    rng = np.random.default_rng(seed)
    # Realistic mix: mostly 0.3..20 m (3-4 hex digits in CoLa A), some no-returns.
    mm = rng.integers(300, 20000, points)
    mm[rng.random(points) < 0.05] = 0
    dist = Channel("DIST1", 1.0, 0.0, -450000, int(round(2700000 / max(points - 1, 1))), mm.astype(np.uint16))
    return ScanData(channels16=(dist,), device_time=DeviceTime(1970, 1, 1, 0, 42, 39, 166000),
                    telegram_counter=63336, scan_counter=4, time_since_startup_us=1948810585,
                    time_of_transmission_us=1948813715)


def _time_us(fn, repeat: int) -> dict:
    for _ in range(min(50, repeat)):
        fn()
    samples = np.empty(repeat)
    clock = time.perf_counter
    for k in range(repeat):
        t0 = clock()
        fn()
        samples[k] = clock() - t0
    samples *= 1e6
    return {"median_us": float(np.median(samples)), "p95_us": float(np.percentile(samples, 95)),
            "min_us": float(samples.min())}


def run(args: argparse.Namespace) -> dict:
    scan = _telegram_scan(args.points, args.seed)
    out: dict = {"points": args.points, "repeat": args.repeat}
    for dialect in ("cola-b", "cola-a"):
        raw = encode_scandata(scan, dialect)
        assert np.array_equal(decode_scandata(raw, dialect).channels16[0].data, scan.channels16[0].data)
        stream = raw * 20
        # partial binds this iteration's telegram and framer (a closure would see the last one's).
        frame_stream = partial(make_framer(dialect).feed, stream)
        decode = _time_us(partial(decode_scandata, raw, dialect), args.repeat)
        out[dialect] = {
            "telegram_bytes": len(raw),
            "decode": decode,
            "decode_to_scan": _time_us(partial(decode_frame, raw, dialect), args.repeat),
            "framer_per_telegram_us": _time_us(frame_stream, max(10, args.repeat // 20))["median_us"] / 20,
            "encode": _time_us(partial(encode_scandata, scan, dialect), max(10, args.repeat // 4)),
            "target_us": TARGET_US[dialect],
            "meets_target": decode["median_us"] <= TARGET_US[dialect],
        }
    return out


if __name__ == "__main__":  # python -m agv_runtime.devtools.bench.lidar [--json]
    import json

    p = argparse.ArgumentParser()
    add_arguments(p)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    print(json.dumps(run(a)))
