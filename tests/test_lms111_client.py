"""Lms111Client against the mock LMS111 over real TCP on 127.0.0.1: start-up, streaming, faults, reconnect."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np
import pytest

from agv_runtime.config.sections.lidar import LidarConfig
from agv_runtime.devtools.mock_lidar import MockFaults, MockLms111, fixed_profile, replay_capture
from agv_runtime.drivers.lms111.client import Lms111Client
from agv_runtime.drivers.lms111.errors import LidarError, ReplyTimeout, SopasError, StartupError
from agv_runtime.drivers.lms111.scandata import decode_scandata
from agv_runtime.drivers.lms111.settings import Lms111Settings
from agv_runtime.runtime.device_settings import lidar_settings
from tests.waiting import DEADLINE

SAMPLES = Path(__file__).parent / "data" / "lms111_samples"
DIALECTS = ["cola-a", "cola-b"]


def lidar_cfg(port: int, dialect: str, **kw) -> Lms111Settings:
    # Timeouts that are not what a test is about stay well above a stall of this loaded process
    # (the stall, timeout and wrong-dialect tests pass their own short ones).
    base = dict(host="127.0.0.1", port=port, dialect=dialect, reply_timeout=2.0, connect_timeout=2.0,
                startup_timeout=5.0, status_poll_interval=0.05, stream_timeout=2.0, backoff_initial=0.05,
                backoff_max=0.2, shutdown_timeout=0.5)
    base.update(kw)
    cfg = LidarConfig(**base)
    cfg.validate()
    return lidar_settings(cfg)


class Harness:
    """A client task with recorded frames and events."""

    def __init__(self, cfg: Lms111Settings):
        self.frames = []
        self.events = []
        self.client = Lms111Client(cfg, self.frames.append, self.events.append)
        self.task: asyncio.Task | None = None

    def start(self, once: bool = False) -> Harness:
        self.task = asyncio.ensure_future(self.client.run_once() if once else self.client.run())
        return self

    def kinds(self) -> list[str]:
        return [e.kind for e in self.events]

    async def wait(self, pred, timeout: float = DEADLINE) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if self.task is not None and self.task.done():
                self.task.result()
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out; events: {self.kinds()}, stats: {self.client.stats}")
            await asyncio.sleep(0.01)

    async def stop(self) -> None:
        self.task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await self.task


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


@pytest.mark.parametrize("dialect", DIALECTS)
def test_startup_applies_scan_config_and_streams(dialect):
    async def main():
        async with MockLms111(dialect=dialect, frequency=25, resolution=0.25) as mock:
            h = Harness(lidar_cfg(mock.port, dialect, frequency=50, resolution=0.5)).start()
            await h.wait(lambda: len(h.frames) >= 8)
            assert h.client.connected
            assert (mock.scan_config.frequency, mock.scan_config.resolution) == (5000, 5000)
            f = h.frames[-6:]
            assert all(x.scan.count == 541 and x.frequency_hz == 50.0 for x in f)
            sc = np.diff([x.scan_counter for x in f]) % 65536
            tc = np.diff([x.telegram_counter for x in f]) % 65536
            dt = np.diff([x.device_time_us for x in f]) % 2**32
            # One telegram per scan sent; a scan the mock could not send in time (a loaded
            # machine) is skipped but counted, as the scanner does.
            assert (sc >= 1).all() and (tc == 1).all()
            # device timestamps step by whole 20 ms periods (one per counted scan)
            np.testing.assert_allclose(dt, sc * 20000, atol=2)
            assert f[-1].scan.angle_min == pytest.approx(np.deg2rad(-135))
            assert all(x.scan.stamp <= x.received_at for x in f)
            assert decode_scandata(f[-1].raw, dialect).scan_counter == f[-1].scan_counter
            await h.stop()
            assert not h.client.connected
            assert h.kinds()[:2] == ["connecting", "started"] and h.kinds()[-1] == "stopped"
            # clean shutdown: subscription dropped, measurement stopped, connection closed
            await h.wait(lambda: not mock.measuring and mock.connections == 0)
            n = mock.stats.scans_sent
            await asyncio.sleep(0.1)  # a negative check: nothing may follow (a slow machine only weakens it)
            assert mock.stats.scans_sent == n

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_stall_gives_stale_then_reconnect(dialect):
    async def main():
        async with MockLms111(dialect=dialect) as mock:
            h = Harness(lidar_cfg(mock.port, dialect, stream_timeout=0.4)).start()
            await h.wait(lambda: len(h.frames) >= 3)
            mock.faults.stall_stream = True
            await h.wait(lambda: "stale" in h.kinds())
            await h.wait(lambda: "disconnected" in h.kinds())
            assert "no scan for 0.4 s" in next(e.message for e in h.events if e.kind == "disconnected")
            mock.faults.stall_stream = False
            await h.wait(lambda: h.client.stats.connections >= 2 and h.client.connected)
            n = len(h.frames)
            await h.wait(lambda: len(h.frames) >= n + 3)
            assert h.client.stats.stale_events >= 1
            await h.stop()

    run(main())


def test_short_stall_resumes_without_reconnect():
    async def main():
        async with MockLms111(dialect="cola-b") as mock:
            h = Harness(lidar_cfg(mock.port, "cola-b", stream_timeout=2.0)).start()
            await h.wait(lambda: len(h.frames) >= 3)
            mock.faults.stall_stream = True
            await h.wait(lambda: "stale" in h.kinds())
            mock.faults.stall_stream = False
            await h.wait(lambda: "resumed" in h.kinds())
            assert h.client.stats.connections == 1 and "disconnected" not in h.kinds()
            await h.stop()

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_dropped_connection_reconnects_and_restarts(dialect):
    async def main():
        async with MockLms111(dialect=dialect) as mock:
            h = Harness(lidar_cfg(mock.port, dialect)).start()
            await h.wait(lambda: len(h.frames) >= 3)
            mock.drop_connections()
            await h.wait(lambda: "disconnected" in h.kinds())
            await h.wait(lambda: h.client.stats.connections == 2 and h.client.connected)
            mock.faults.drop_after_scans = 2  # the device drops the link mid-stream
            await h.wait(lambda: h.client.stats.connections >= 4)
            mock.faults.drop_after_scans = 0
            n = len(h.frames)
            await h.wait(lambda: len(h.frames) >= n + 3)
            assert mock.stats.connections >= 4
            await h.stop()

    run(main())


def test_reconnects_when_device_comes_back():
    async def main():
        mock = await MockLms111(dialect="cola-a").start()
        port = mock.port
        h = Harness(lidar_cfg(port, "cola-a")).start()
        await h.wait(lambda: len(h.frames) >= 2)
        await mock.stop()  # power off
        await h.wait(lambda: sum(k == "disconnected" for k in h.kinds()) >= 2)  # lost, then refused
        assert any("cannot reach" in e.message for e in h.events if e.kind == "disconnected")
        mock2 = await MockLms111(port=port, dialect="cola-a").start()
        try:
            n = len(h.frames)
            await h.wait(lambda: len(h.frames) >= n + 3)
            assert h.client.stats.connections == 2
            await h.stop()
        finally:
            await mock2.stop()

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_garbage_and_split_telegrams(dialect):
    async def main():
        faults = MockFaults(garbage_bytes=40, split_telegrams=True)
        async with MockLms111(dialect=dialect, faults=faults, seed=7) as mock:
            h = Harness(lidar_cfg(mock.port, dialect, stream_timeout=2.0)).start()
            await h.wait(lambda: len(h.frames) >= 10)
            st = h.client.stats
            assert st.framing.junk_bytes > 0
            assert h.client.stats.connections == 1
            # every scan that got through is whole and correct
            assert all(f.scan.count == 541 for f in h.frames)
            await h.stop()

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_corrupt_telegrams_dropped_counted_stream_continues(dialect):
    async def main():
        async with MockLms111(dialect=dialect, faults=MockFaults(corrupt_every=3)) as mock:
            h = Harness(lidar_cfg(mock.port, dialect, stream_timeout=2.0)).start()
            await h.wait(lambda: len(h.frames) >= 8)
            st = h.client.stats
            if dialect == "cola-b":
                assert st.framing.bad_checksums >= 2
            else:
                assert st.bad_telegrams >= 2
            assert st.dropped >= 2 and st.connections == 1
            # the gaps show in the scan counter, nothing else is lost
            sc = [f.scan_counter for f in h.frames]
            assert max(np.diff(sc)) >= 2
            await h.stop()

    run(main())


def test_slow_startup_waits_for_ready():
    async def main():
        async with MockLms111(dialect="cola-a", faults=MockFaults(startup_delay=0.5)) as mock:
            h = Harness(lidar_cfg(mock.port, "cola-a", startup_timeout=2.0)).start()
            t0 = time.monotonic()
            await h.wait(lambda: h.client.connected)
            assert time.monotonic() - t0 >= 0.45
            await h.wait(lambda: len(h.frames) >= 2)
            await h.stop()

    run(main())


def test_slow_startup_beyond_timeout_is_a_clear_error():
    async def main():
        async with MockLms111(dialect="cola-b", faults=MockFaults(startup_delay=5.0)) as mock:
            h = Harness(lidar_cfg(mock.port, "cola-b", startup_timeout=0.3)).start(once=True)
            with pytest.raises(StartupError, match=r"STlms = 5 \(in preparation\)"):
                await h.task

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_sfa_errors_have_meaning_and_replies_match_among_scans(dialect):
    async def main():
        async with MockLms111(dialect=dialect) as mock:
            h = Harness(lidar_cfg(mock.port, dialect)).start()
            await h.wait(lambda: len(h.frames) >= 2)
            with pytest.raises(SopasError) as exc:
                await h.client.request("sRN", "NoSuchVariable")
            assert exc.value.code == 3 and "VARIABLE_UNKNOWNINDEX" in str(exc.value) and "sRN NoSuchVariable" in str(exc.value)
            with pytest.raises(SopasError) as exc:
                await h.client.request("sMN", "LMCstopmeas")  # Run logged us out
            assert exc.value.code == 1 and "access denied" in str(exc.value)
            tel = await h.client.request("sRN", "LMPscancfg")
            assert tel.kind == "sRA" and tel.reader().u32() == 5000
            n = len(h.frames)
            await h.wait(lambda: len(h.frames) > n)  # the stream went on meanwhile
            await h.stop()

    run(main())


def test_wrong_dialect_is_silence_and_a_reply_timeout():
    async def main():
        async with MockLms111(dialect="cola-b") as mock:
            h = Harness(lidar_cfg(mock.port, "cola-a", reply_timeout=0.5)).start(once=True)
            with pytest.raises(ReplyTimeout, match="SetAccessMode.*lidar.dialect=cola-a"):
                await h.task
            assert mock.stats.commands == 0

    run(main())


def test_unreachable_device():
    async def main():
        mock = await MockLms111().start()
        port = mock.port
        await mock.stop()
        h = Harness(lidar_cfg(port, "cola-a")).start(once=True)
        with pytest.raises(LidarError, match=f"cannot reach 127.0.0.1:{port}"):
            await h.task

    run(main())


@pytest.mark.parametrize("dialect", DIALECTS)
def test_intensities_and_replayed_capture(dialect):
    async def main():
        sample = SAMPLES / "lms111_colab_lmdscandata_steady_a.bin"
        expected = decode_scandata(sample.read_bytes(), "cola-b").channel("DIST1").data / 1000.0
        async with MockLms111(dialect=dialect, source=replay_capture([sample])) as mock:
            h = Harness(lidar_cfg(mock.port, dialect, intensities=True)).start()
            await h.wait(lambda: len(h.frames) >= 2)
            s = h.frames[-1].scan
            np.testing.assert_allclose(s.ranges, expected, atol=1e-9)
            assert s.intensities is not None and s.intensities.size == 541 and (s.intensities > 0).all()
            await h.stop()

    run(main())


def test_fixed_profile_source_and_no_return():
    async def main():
        r = np.full(541, 3.0)
        r[:100] = np.nan
        async with MockLms111(dialect="cola-b", source=fixed_profile(r)) as mock:
            h = Harness(lidar_cfg(mock.port, "cola-b")).start()
            await h.wait(lambda: len(h.frames) >= 1)
            s = h.frames[-1].scan
            assert not s.valid[:100].any() and s.valid[100:].all()
            np.testing.assert_allclose(s.ranges[100:], 3.0)
            await h.stop()

    run(main())
