"""`agv bench recorder`: what recording and telemetry cost the control loop per tick.

Per tick (like the loop): --can-frames raw CAN frames (default 18: two CiA 402 drives' TPDOs at
20 ms, ~230 frames/s at T = 80 ms, alternately rx and tx 9:1 as on the bus) + scan (541 beams) +
pose/tf + command + health (with the safety fields' reading) + diagnostics + tracked obstacles
(--tracks, default 5, on /tracks), and a /safety/fields scene every --fields-every ticks (the
runtime: on change and once a second), into the MCAP recorder, one writer kick per tick as the
runtime does (``wake_per_message=False``), and one state put on Zenoh (loopback, free port, no
subscriber) with those tracks in it. Figures are the caller-side time per tick (what the loop pays; the writer thread's
JSON and compression run beside it), the writer thread's CPU per tick (from /proc) and its
totals. Ticks are paced at --period so the writer keeps up as it would on the robot; use
--period 0 for a flat-out burst (then drops are expected).
"""

from __future__ import annotations

import argparse
import asyncio
import tempfile
import time

import numpy as np

from agv_runtime.devtools.loopback import free_port


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=1000)
    parser.add_argument("--period", type=float, default=0.01, help="pacing between ticks (s)")
    parser.add_argument("--can-frames", type=int, default=18, help="raw CAN frames recorded per tick")
    parser.add_argument("--fields-every", type=int, default=12,
                        help="a /safety/fields scene every N ticks (default 12: once a second at 80 ms; 0 = none)")
    parser.add_argument("--tracks", type=int, default=5, help="tracked obstacles recorded and published per tick")


def run(args: argparse.Namespace) -> dict:
    import can

    from agv_runtime.config.sections.recorder import RecorderConfig
    from agv_runtime.config.sections.safety import SafetyConfig
    from agv_runtime.config.sections.telemetry import TelemetryConfig, ZenohSessionConfig
    from agv_runtime.control.fields import FieldSet
    from agv_runtime.control.safety import SafetyInputs, SafetySupervisor
    from agv_runtime.perception import Track
    from agv_runtime.recorder import McapRecorder
    from agv_runtime.telemetry import Telemetry, payloads
    from agv_runtime.types import Pose2D, Scan, VelocityCommand

    ranges = np.linspace(0.5, 15.0, 541)
    fields = FieldSet(SafetyConfig().fields, 0.25, 0.5, 0.05)
    sup = SafetySupervisor(SafetyConfig(), fields)

    async def main() -> dict:
        with tempfile.TemporaryDirectory() as d:
            rec = McapRecorder(RecorderConfig(fsync=False, min_free_bytes=0), d, wake_per_message=False)
            rec.start()
            # The writer thread's own CPU clock (ns resolution; /proc ticks are 10 ms).
            thread = rec._thread
            assert thread is not None and thread.ident is not None  # start() started it
            writer_clock = time.pthread_getcpuclockid(thread.ident)
            writer_cpu0 = time.clock_gettime(writer_clock)
            frames = [can.Message(arbitration_id=0x181 + (i % 4), data=bytes([i, 0, 0x37, 6, 0, 0, 1, 2]),
                                  is_extended_id=False) for i in range(max(0, args.can_frames))]
            rx_seq = tx_seq = 0
            zcfg = ZenohSessionConfig(listen=[f"tcp/127.0.0.1:{free_port()}"])
            rec_ms, tel_ms = [], []
            with Telemetry(TelemetryConfig(robot_id="bench", zenoh=zcfg)) as tel:
                t0 = time.monotonic()
                for k in range(args.ticks):
                    now = time.monotonic()
                    scan = Scan.from_ranges(now, -2.356194490192345, np.deg2rad(0.5), ranges)
                    pose = Pose2D(0.01 * k, 0.0, 0.0)
                    cmd = VelocityCommand(0.3, 0.0)
                    dec = sup.step(SafetyInputs(now, now, 0.02, now, False, True, 0, 2.0, points_xy=scan.points(),
                                                command=cmd, measured=cmd))
                    # The tick's tracks exist before recording starts (the core made them).
                    tracks = tuple(Track(i + 1, 5.0 + i, 2.0 + 0.01 * k, 0.8, -0.2, 0.25, i % 2 == 0, True, 0.08 * k,
                                         k, 0, now, 0.03, 0.2, (9e-4, 0.0, 9e-4)) for i in range(args.tracks))
                    a = time.perf_counter()
                    for i, msg in enumerate(frames):
                        if i % 10 == 9:
                            rec.record_can_frame("tx", msg, now, seq=tx_seq)
                            tx_seq += 1
                        else:
                            rec.record_can_frame("rx", msg, now, seq=rx_seq)
                            rx_seq += 1
                    rec.record_scan(scan)
                    rec.record_pose(pose, now)
                    rec.record_command(cmd, now, planner_cmd=cmd, wheels=(3.5, 3.5), allowed=dec.allowed)
                    rec.record_health(dec, now)
                    rec.record_diagnostics({"status": "tracking", "subgoal_index": 2, "r_win": 1.2}, now)
                    rec.record_tracks(tracks, now, 0.24)
                    if args.fields_every > 0 and k % args.fields_every == 0 and dec.fields is not None:
                        rec.record_fields(fields.drawn(dec.fields), now)
                    b = time.perf_counter()
                    rec.kick()
                    tel.publish_state(payloads.state_payload("bench", now, time.time(), pose, cmd, "tracking",
                                                             payloads.health_fields(dec), subgoal=2,
                                                             extra={"tracks": payloads.tracks_field(tracks)}))
                    tel.publish_scan(scan)
                    c = time.perf_counter()
                    rec_ms.append((b - a) * 1e3)
                    tel_ms.append((c - b) * 1e3)
                    if args.period > 0:
                        await asyncio.sleep(max(0.0, t0 + (k + 1) * args.period - time.monotonic()))
                wall = time.monotonic() - t0
            # The writer's CPU up to the end of its last drain (read while the thread still exists;
            # the file's summary written by close() is not per-tick work).
            rec.kick()
            end = time.monotonic() + 10.0
            while rec.status.queued and time.monotonic() < end:
                await asyncio.sleep(0.01)
            await asyncio.sleep(0.05)
            writer_cpu = time.clock_gettime(writer_clock) - writer_cpu0
            a = time.perf_counter()
            status = rec.close(timeout=10.0)
            close_ms = (time.perf_counter() - a) * 1e3
            size = sum(p.stat().st_size for p in rec.files)
        r, t = np.array(rec_ms), np.array(tel_ms)
        return {
            "ticks": args.ticks,
            "recorder_enqueue_ms": {"p50": float(np.median(r)), "p99": float(np.percentile(r, 99)), "max": float(r.max())},
            "telemetry_publish_ms": {"p50": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max())},
            "can_frames_per_tick": len(frames), "tracks_per_tick": args.tracks,
            "writer_cpu_ms_per_tick": round(1e3 * writer_cpu / max(1, args.ticks), 4),
            "writer_cpu_pct": round(100.0 * writer_cpu / max(1e-9, wall), 2),
            "messages": status.messages, "dropped": status.dropped, "file_bytes": size,
            "bytes_per_tick": size / max(1, args.ticks), "close_ms": close_ms,
        }

    return asyncio.run(main())
