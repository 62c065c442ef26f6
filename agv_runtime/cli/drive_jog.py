"""`agv drive-jog`: the bench test a field engineer runs first on the wheel drives.

Brings the drives up on the configured bus, runs each wheel at the given speed (wheel rpm,
+ = the wheel rolls the robot forward, so +/+ drives straight ahead), prints feedback every
100 ms, then zeroes and disables the drives. Exit code 2 with one line when a drive does not
answer or faults.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math

from agv_runtime.cli import CliError, add_config_arguments, config_from_args

PRINT_PERIOD = 0.1  # s, the CLI contract


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser)
    parser.add_argument("--left", type=float, required=True, metavar="RPM", help="left wheel speed (rpm, + = forward)")
    parser.add_argument("--right", type=float, required=True, metavar="RPM", help="right wheel speed (rpm, + = forward)")
    parser.add_argument("--seconds", type=float, required=True, metavar="S", help="how long to run (s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per line")


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if not args.seconds > 0 or not math.isfinite(args.seconds):
        raise CliError(f"--seconds must be a positive number, got {args.seconds}")
    limit = cfg.drives.max_motor_rpm / cfg.drives.gear_ratio
    for name, rpm in (("--left", args.left), ("--right", args.right)):
        if not math.isfinite(rpm) or abs(rpm) > limit:
            raise CliError(f"{name} {rpm} rpm exceeds the wheel limit {limit:g} rpm (drives.max_motor_rpm / drives.gear_ratio)")
    return asyncio.run(_jog(cfg, args))


def _line(t: float, fb, as_json: bool) -> str:
    k = 60.0 / (2.0 * math.pi)
    row = {
        "t": round(t, 3),
        "left_rpm": round(fb.left_rad_s * k, 2) + 0.0,  # + 0.0: no "-0.0"
        "right_rpm": round(fb.right_rad_s * k, 2) + 0.0,
        "left_pos": round(fb.left_pos_rad, 4) + 0.0,
        "right_pos": round(fb.right_pos_rad, 4) + 0.0,
        "state": fb.state,
    }
    if as_json:
        return json.dumps(row)
    return (f"t={row['t']:7.3f} s  left {row['left_rpm']:8.2f} rpm {row['left_pos']:10.4f} rad  "
            f"right {row['right_rpm']:8.2f} rpm {row['right_pos']:10.4f} rad  {row['state']}")


async def _jog(cfg, args) -> int:
    # One line to the user, no library log noise (canopen logs every client-side SDO abort);
    # the levels are put back afterwards (the command may run inside a longer-lived process).
    with contextlib.ExitStack() as quiet:
        for name in ("canopen", "agv_runtime.drivers.cia402"):
            lg = logging.getLogger(name)
            quiet.callback(lg.setLevel, lg.level)
            lg.setLevel(logging.CRITICAL)
        return await _drive(cfg, args)


async def _drive(cfg, args) -> int:
    from agv_runtime.drivers.cia402 import DriveController, DriveError
    from agv_runtime.runtime.device_settings import bus_settings, drive_settings

    ctl = DriveController(bus_settings(cfg.can), drive_settings(cfg.drives))
    to_rad_s = 2.0 * math.pi / 60.0
    supervisor = None
    try:
        await ctl.start()
    except DriveError as exc:
        ctl.close()
        raise CliError(str(exc)) from None
    failed = True
    try:
        supervisor = asyncio.create_task(ctl.run())
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        step = min(PRINT_PERIOD / 2, cfg.drives.command_timeout / 3)
        next_print = 0.0
        while True:
            t = loop.time() - t0
            if ctl.fault is not None:
                raise CliError(f"drive fault: {ctl.fault.message}")
            if supervisor.done():
                supervisor.result()
            if t >= args.seconds:
                break
            ctl.command_wheels(args.left * to_rad_s, args.right * to_rad_s)
            if t >= next_print:
                print(_line(t, ctl.feedback(), args.json), flush=True)
                next_print += PRINT_PERIOD
            await asyncio.sleep(min(step, max(0.0, next_print - (loop.time() - t0))) or 0.001)
        print(_line(loop.time() - t0, ctl.feedback(), args.json), flush=True)
        failed = False
    finally:
        if supervisor is not None:
            supervisor.cancel()
            try:
                await supervisor
            except (asyncio.CancelledError, Exception):
                pass
        try:
            await ctl.stop()
        except DriveError as exc:
            if not failed:  # an earlier error is the one to report
                raise CliError(f"stop failed: {exc}") from None
        finally:
            ctl.close()
    return 0
