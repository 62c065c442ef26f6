"""`agv mock-drive`: the mock drive(s) as a process on any supported bus.

Prints one "ready" line when listening, then runs until SIGTERM, Ctrl-C or ``--seconds``.
Node ids, encoder CPR and velocity scales come from ``drives.*`` (``--config`` / ``--set``).
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import threading

from agv_runtime.cli import CliError, add_config_arguments, config_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument("--profile", choices=("cia402", "zlac8015d"), help="drive profile (default: drives.profile)")
    parser.add_argument("--interface", choices=("socketcan", "slcan", "virtual", "remote"), help="default: can.interface")
    parser.add_argument("--channel", help="default: can.channel")
    parser.add_argument("--seconds", type=float, default=None, metavar="S", help="exit after S seconds (default: run until stopped)")
    parser.add_argument("--tau", type=float, default=0.05, metavar="S", help="motor speed first-order lag (s)")


def run(args: argparse.Namespace) -> int:
    from agv_runtime.devtools.mock_drive.drive import MockDrive
    from agv_runtime.drivers.cia402.bus import BusOpenError, open_bus
    from agv_runtime.runtime.device_settings import bus_settings

    cfg = config_from_args(args)
    can_cfg = cfg.can
    if args.interface or args.channel:
        can_cfg = dataclasses.replace(can_cfg, interface=args.interface or can_cfg.interface, channel=args.channel or can_cfg.channel)
        can_cfg.validate()
    drives = dataclasses.replace(cfg.drives, profile=args.profile) if args.profile else cfg.drives
    try:
        bus = open_bus(bus_settings(can_cfg))
    except BusOpenError as exc:
        raise CliError(str(exc)) from None
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    mock = MockDrive.from_config(bus, drives, tau=args.tau, own_bus=True)
    mock.start()
    ids = ",".join(str(n) for n in mock.nodes)
    print(f"mock-drive: {drives.profile} node(s) {ids} on {can_cfg.interface}:{can_cfg.channel} ready", flush=True)
    try:
        done.wait(args.seconds)
    except KeyboardInterrupt:
        pass
    finally:
        mock.stop()
    return 0
