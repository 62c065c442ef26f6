"""The `agv` command line: one console script with subcommands.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; modules are imported only when their command runs, so ``agv --help``
stays fast and a missing optional dependency of one command does not break the others.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import re
import sys
from collections.abc import Sequence

from agv_runtime import __version__

# name -> (module, one-line help). Keep names stable: they are a CLI contract.
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("agv_runtime.cli.plan", "plan a safe global path with key points on a map"),
    "bench": ("agv_runtime.devtools.bench.cli", "run a benchmark and print its figures (JSON with --json)"),
    "lidar-dump": ("agv_runtime.cli.lidar_dump", "connect to a SICK LMS111 (real or mock) and print its scans"),
    "mock-lidar": ("agv_runtime.devtools.mock_lidar.cli", "run a mock SICK LMS111 TCP server (CoLa A/B) on 127.0.0.1"),
    "monitor": ("agv_runtime.devtools.monitor.monitor_cli", "live view over Zenoh of the robots: pose, speed, mode, health, alarms"),
    "goal": ("agv_runtime.devtools.monitor.goal_cli", "send a navigation goal X,Y to a robot over Zenoh"),
    "stop": ("agv_runtime.devtools.monitor.stop_cli", "latched e-stop of a robot over Zenoh (until agv release)"),
    "release": ("agv_runtime.devtools.monitor.release_cli", "release a robot's latched e-stop over Zenoh"),
    "replay": ("agv_runtime.devtools.replay.cli", "re-run decoders and planner on a recorded MCAP log; check every command bit for bit"),
    "log-recover": ("agv_runtime.cli.log_recover", "rebuild a valid MCAP file from a truncated one"),
    "logs": ("agv_runtime.cli.logs", "list the recorder's log folder (files, spans, sizes, state) or apply retention by hand"),
    "drive-jog": ("agv_runtime.cli.drive_jog", "bring the wheel drives up, run them at given wheel rpm, print feedback, stop"),
    "mock-drive": ("agv_runtime.devtools.mock_drive.cli", "run a mock CANopen wheel drive (cia402 or zlac8015d) on a CAN bus"),
    "sim": ("agv_runtime.devtools.sim.cli",
            "run a scenario in the simulated world (real-time HIL, or --fast lockstep) and print the summary"),
    "bench-nav": ("agv_runtime.devtools.bench.nav", "navigation benchmark in fast mode, hybrid planner vs two "
                  "baselines: the scenario suite, or generated worlds (--family)"),
    "run": ("agv_runtime.cli.run", "run the onboard runtime: LiDAR, drives, planner, safety, MCAP, Zenoh (systemd service)"),
    "config": ("agv_runtime.cli.config", "where the shipped configs, maps and scenarios are; the merged config as YAML"),
    "vda5050": ("agv_runtime.fleet.vda5050.cli", "a small VDA 5050 master over MQTT: send-order FILE.yaml, watch"),
}


class CliError(Exception):
    """A user-facing failure: printed as one line, exit code ``code`` (default 2)."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="agv", description="agv-runtime: onboard AGV software")
    parser.add_argument("--version", action="version", version=f"agv-runtime {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        # Only the chosen command's module is imported (see module docstring).
        p.set_defaults(_needs_args=True)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from agv_runtime.config import ConfigError

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # The command is the first word; everything after it belongs to the command's own parser
    # (so `agv bench NAME --help` reaches the benchmark's parser).
    if not argv or argv[0].startswith("-"):
        parser.parse_args(argv)  # handles --help / --version / bad options
        parser.print_help()
        return 2
    command = argv[0]
    if command not in COMMANDS:
        parser.parse_args(argv)  # prints "invalid choice" and exits 2
        return 2
    module = importlib.import_module(COMMANDS[command][0])
    sub_parser = argparse.ArgumentParser(
        prog=f"agv {command}",
        description=COMMANDS[command][1],
        add_help=getattr(module, "ADD_HELP", True),
    )
    module.add_arguments(sub_parser)
    args = sub_parser.parse_args(_glue_negative_values(argv[1:]))
    try:
        return int(module.run(args) or 0)
    except ConfigError as exc:
        print(f"agv {command}: config error: {exc}", file=sys.stderr)
        return 2
    except CliError as exc:
        print(f"agv {command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130


# Commands whose process ends with os._exit once they returned: `agv run` must be gone within 2 s
# of SIGTERM, and the interpreter's own teardown after a run (numba/llvmlite's compiled code
# above all) took 0.9-1.4 s on the development VM. Everything of the run is closed by then.
_FAST_EXIT = frozenset({"run"})


def entry() -> None:
    """The console script and ``python -m agv_runtime``: :func:`main`, then exit."""
    argv = sys.argv[1:]
    code = main(argv)
    if argv and argv[0] in _FAST_EXIT:
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    raise SystemExit(code)


_NEGATIVE_VALUE = re.compile(r"^-\d[\d.eE+-]*(,-?[\d.eE+-]+)*$")


def _glue_negative_values(argv: list[str]) -> list[str]:
    """Turn ``--start -5,2`` into ``--start=-5,2``: argparse would take "-5,2" for an option."""
    out: list[str] = []
    for token in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and _NEGATIVE_VALUE.match(token):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def add_config_arguments(parser: argparse.ArgumentParser, default: str = "built-in defaults") -> None:
    """`--config FILE` and repeatable `--set dotted.key=value` (the commands the README lists);
    ``default`` says what is used without --config."""
    parser.add_argument("--config", metavar="FILE", help=f"YAML config file (default: {default})")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config key; the value is parsed as YAML (repeatable)",
    )


def config_from_args(args: argparse.Namespace):
    from agv_runtime.config import load_config

    return load_config(args.config, args.overrides)
