"""The pure TPDO feedback decoder replay uses reproduces the live controller's feedback exactly."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from agv_runtime.control.kinematics import wheel_odometry
from agv_runtime.drivers.cia402.feedback import FeedbackDecoder
from agv_runtime.runtime.device_settings import drive_settings
from tests.drive_rig import Rig


@pytest.mark.parametrize("profile", ["cia402", "zlac8015d"])
def test_redecoding_received_frames_gives_the_controllers_feedback_bit_for_bit(profile):
    async def body():
        async with Rig(profile, "drives.encoder_cpr=16384", mock_kw={"initial_position": 2**31 - 3000}) as rig:
            received = []
            ctl = rig.controller(on_frame=lambda d, m, t: received.append((d, m, t)))
            rig.ctl = ctl
            await rig.start()
            g = rig.cfg.drives.gear_ratio
            snapshots = []
            end = time.monotonic() + 15.0  # a deadline for a failing test; under load it takes longer
            while len(snapshots) < 12 or not (snapshots[-1][1].left_pos_rad > 0.5 and snapshots[-1][1].right_pos_rad < -0.2):
                assert time.monotonic() < end, "the wheels did not turn"
                ctl.command_wheels(300 * 2 * math.pi / 60 / g, -150 * 2 * math.pi / 60 / g)
                await asyncio.sleep(0.04)  # the control period
                n_rx = sum(1 for d, _, _ in received if d == "rx")
                snapshots.append((n_rx, ctl.feedback()))
            rx = [(m, t) for d, m, t in received if d == "rx"]
            assert all(t is not None for _, t in rx)
            dec = FeedbackDecoder.from_settings(drive_settings(rig.cfg.drives))
            done = 0
            for n_rx, fb in snapshots:
                for m, t in rx[done:n_rx]:
                    dec.on_frame(m.arbitration_id, bytes(m.data), t, extended=m.is_extended_id,
                                 remote=m.is_remote_frame, error=m.is_error_frame)
                done = n_rx
                w = dec.state()
                assert (w.stamp, w.left_rad_s, w.right_rad_s, w.left_pos_rad, w.right_pos_rad) == (
                    fb.stamp, fb.left_rad_s, fb.right_rad_s, fb.left_pos_rad, fb.right_pos_rad)
                r = rig.cfg.drives.wheel_radius
                assert dec.odometry(r) == wheel_odometry(fb.stamp, fb.left_pos_rad, fb.right_pos_rad, r)
            # The wheels did turn (the counters wrapped on the way) and the decoder saw TPDOs.
            assert dec.frames > 10 and snapshots[-1][1].left_pos_rad > 0.5 and snapshots[-1][1].right_pos_rad < -0.2

    asyncio.run(body())


def test_decoder_ignores_frames_that_are_not_its_tpdos():
    from agv_runtime.config import load_config

    dec = FeedbackDecoder.from_settings(drive_settings(load_config(None, ["drives.profile=cia402"]).drives))
    assert not dec.on_frame(0x701, b"\x05", 1.0)  # heartbeat
    assert not dec.on_frame(0x181, b"\x27\x06", 1.0)  # wrong length for TPDO1 (6 bytes)
    assert not dec.on_frame(0x181, b"\x27\x06\x00\x00\x00\x00", 1.0, error=True)
    assert dec.frames == 0 and dec.stamp == 0.0
    assert dec.on_frame(0x181, b"\x27\x06\x64\x00\x00\x00", 2.5)
    assert dec.stamp == 2.5 and dec.frames == 1 and dec.state().left_rad_s != 0.0
