"""`agv log-recover IN.mcap OUT.mcap`: rebuild a valid MCAP file from a truncated one."""

from __future__ import annotations

import argparse

from agv_runtime.cli import CliError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN.mcap", help="the damaged or truncated recording")
    parser.add_argument("output", metavar="OUT.mcap", help="where to write the rebuilt file (overwritten)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")


def run(args: argparse.Namespace) -> int:
    from agv_runtime.recorder.recover import RecoverError, recover

    try:
        report = recover(args.input, args.output, compression=args.compression)
    except RecoverError as exc:
        raise CliError(str(exc)) from None
    print(f"{args.output}: {report.summary()}")
    return 0
