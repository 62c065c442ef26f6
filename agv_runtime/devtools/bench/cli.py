"""`agv bench NAME [--json]`: dispatch to one benchmark module in :mod:`agv_runtime.devtools.bench`.

Each benchmark module exposes ``add_arguments(parser)`` and ``run(args) -> dict`` (the figures);
this wrapper prints them as a table, or as one JSON object with ``--json``.
"""

from __future__ import annotations

import argparse
import importlib
import json

BENCHES: dict[str, tuple[str, str]] = {
    "plan": ("agv_runtime.devtools.bench.plan", "risk map and safe A* on generated warehouse maps"),
    "localize": ("agv_runtime.devtools.bench.localize", "scan-match localizer update time per 541-beam scan"),
    "sim": ("agv_runtime.devtools.bench.sim", "simulator: LMS111 ray casting, clearance, fast-runner ticks"),
    "lidar": ("agv_runtime.devtools.bench.lidar", "LMS111 LMDscandata decode time per telegram (CoLa A and B, 1081 points)"),
    "recorder": ("agv_runtime.devtools.bench.recorder", "per-tick cost of MCAP recording and Zenoh publishing to the loop"),
    "local": ("agv_runtime.devtools.bench.local", "HybridPlanner.step() at 541/1081 beams with switching vs a textbook DWA"),
    "fields": ("agv_runtime.devtools.bench.fields", "safety fields per 541-beam scan: point-in-polygon, evaluate, max_field_speed"),
    "drives": ("agv_runtime.devtools.bench.drives", "per-period CAN drive path: command -> RPDO bytes, TPDO decode"),
    "tracking": ("agv_runtime.devtools.bench.tracking",
                 "Tracker.update() per 541-beam scan: people in a hall, and a map-less clutter stress case"),
    "loop": ("agv_runtime.devtools.bench.loop",
             "live runtime tick compute/jitter/CPU with recorder and telemetry on (mock LMS111 + drive)"),
    "soak": ("agv_runtime.devtools.bench.soak", "the unmodified `agv run` for N minutes against the mocks: RSS, CPU, "
             "threads, fds, tick p99, log rate every 10 s"),
}


# The benchmark's own parser handles -h, so `agv bench NAME --help` shows that benchmark's options.
ADD_HELP = False


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # Only the chosen benchmark's module is imported (in run), so one benchmark's missing
    # module or heavy import never breaks another.
    names = ", ".join(BENCHES)
    # Only before NAME: after it, -h/--help belong to the benchmark (REMAINDER takes them).
    parser.add_argument("-h", "--help", dest="list_help", action="store_true", help="list the benchmarks and exit")
    parser.add_argument("bench", metavar="NAME", nargs="?", choices=sorted(BENCHES), help=f"one of: {names}")
    parser.add_argument("bench_args", nargs=argparse.REMAINDER, help="the benchmark's own options")


def run(args: argparse.Namespace) -> int:
    if args.bench is None or args.list_help:
        print("usage: agv bench NAME [--json] [options]   (agv bench NAME --help: its options)\n\nbenchmarks:")
        for name, (_, help_text) in BENCHES.items():
            print(f"  {name:10s} {help_text}")
        return 0 if args.list_help else 2
    module_name, help_text = BENCHES[args.bench]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"agv bench {args.bench}", description=help_text)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    module.add_arguments(parser)
    bench_args = parser.parse_args(args.bench_args)
    result = module.run(bench_args)
    if bench_args.json:
        print(json.dumps(result, indent=None, sort_keys=False))
    else:
        print(format_table(result))
    return 0


def format_table(result: dict, indent: str = "") -> str:
    lines = []
    for key, value in result.items():
        if isinstance(value, dict):
            lines.append(f"{indent}{key}:")
            lines.append(format_table(value, indent + "  "))
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            lines.append(f"{indent}{key}:")
            cols = list(value[0].keys())
            lines.append(indent + "  " + " | ".join(cols))
            for row in value:
                lines.append(indent + "  " + " | ".join(_fmt(row.get(c)) for c in cols))
        else:
            lines.append(f"{indent}{key}: {_fmt(value)}")
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
