"""`agv bench NAME [--json]`: dispatch to one benchmark module in :mod:`tools.bench`.

Each benchmark module exposes ``add_arguments(parser)`` and ``run(args) -> dict`` (the figures);
this wrapper prints them as a table, or as one JSON object with ``--json``.
"""

from __future__ import annotations

import argparse
import importlib
import json

BENCHES: dict[str, tuple[str, str]] = {
    "plan": ("tools.bench.plan", "risk map and safe A* on generated warehouse maps"),
    "drives": ("tools.bench.drives", "per-period CAN drive path: command -> RPDO bytes, TPDO decode"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", metavar="NAME", required=True)
    for name, (module, help_text) in BENCHES.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--json", action="store_true", help="print one JSON object")
        importlib.import_module(module).add_arguments(p)


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(BENCHES[args.bench][0])
    result = module.run(args)
    if args.json:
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
