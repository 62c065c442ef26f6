"""Loop timing maths with an injected clock: no drift, overruns and skips, phase lock, stats."""

from __future__ import annotations

import asyncio
import time

import pytest

from agv_runtime.runtime.loop_timing import TickScheduler, TimingStats, sleep_until

T = 0.08


def test_deadlines_do_not_drift_with_late_wakeups():
    sched = TickScheduler(T, start=10.0)
    for k in range(1000):
        assert sched.deadline == pytest.approx(10.0 + k * T, abs=1e-9)
        woke = sched.deadline + 0.003  # always 3 ms late
        timing = sched.complete(woke, woke + 0.002)
        assert timing.jitter == pytest.approx(0.003)
        assert timing.compute == pytest.approx(0.002)
        assert not timing.overrun and timing.skipped == 0
    assert sched.deadline == pytest.approx(10.0 + 1000 * T, abs=1e-9)


def test_overrun_skips_missed_deadlines_and_counts_streak():
    sched = TickScheduler(T, start=0.0)
    t1 = sched.complete(0.0, 0.01)
    assert not t1.overrun and sched.deadline == pytest.approx(T)
    # Tick 1 takes 0.2 s, ending at 0.28: 2T (0.16) is skipped, 3T (0.24) is due at once.
    t2 = sched.complete(T, T + 0.2)
    assert t2.overrun and t2.skipped == 1 and t2.overrun_streak == 1
    assert sched.deadline == pytest.approx(3 * T)
    t3 = sched.complete(T + 0.2, 4 * T + 0.001)
    assert t3.jitter == pytest.approx(0.04)
    assert t3.overrun and t3.skipped == 0 and t3.overrun_streak == 2
    assert sched.deadline == pytest.approx(4 * T)
    t4 = sched.complete(4 * T + 0.001, 4 * T + 0.002)
    assert not t4.overrun and t4.overrun_streak == 0
    assert sched.overruns == 2 and sched.skipped == 1


def test_finishing_exactly_on_the_next_deadline_is_not_an_overrun():
    sched = TickScheduler(0.125, start=0.0)
    timing = sched.complete(0.0, 0.125)
    assert not timing.overrun and timing.skipped == 0


def test_bad_period_refused():
    with pytest.raises(ValueError):
        TickScheduler(0.0, 0.0)


def test_phase_lock_converges_to_lag_after_scan_arrivals():
    """Scans arrive every 20 ms at phase 7 ms; ticks (80 ms) settle 2 ms after an arrival."""
    scan_period, lag = 0.02, 0.002
    sched = TickScheduler(T, start=0.0)

    def arrivals(t: float) -> float:  # the newest arrival <= t
        return 0.007 + scan_period * ((t - 0.007) // scan_period)

    for _ in range(200):
        d = sched.deadline
        sched.complete(d, d + 0.001)
        sched.phase_lock(arrivals(sched.deadline), scan_period, lag)
    d = sched.deadline
    age = d - arrivals(d)
    assert age == pytest.approx(lag, abs=1e-4)
    # Once locked, corrections are tiny and the grid keeps its period.
    d0 = sched.deadline
    sched.complete(d0, d0 + 0.001)
    shift = sched.phase_lock(arrivals(sched.deadline), scan_period, lag)
    assert abs(shift) < 1e-4
    assert sched.deadline == pytest.approx(d0 + T + shift)


def test_phase_lock_step_is_bounded():
    sched = TickScheduler(T, start=0.0)
    shift = sched.phase_lock(scan_arrival=-0.009, scan_period=0.02, lag=0.0, max_step=0.001)
    assert abs(shift) == pytest.approx(0.001)


def test_stats_percentiles_and_counters():
    stats = TimingStats(capacity=100)
    sched = TickScheduler(T, start=0.0)
    for k in range(300):
        d = sched.deadline
        jitter = 0.001 * (k % 10)  # 0..9 ms
        woke = d + jitter
        stats.add(sched.complete(woke, woke + 0.0005), scan_age=0.004)
    s = stats.summary()
    assert s["ticks"] == 300 and s["overruns"] == 0
    assert s["jitter_ms"]["max"] == pytest.approx(9.0)
    assert s["jitter_ms"]["p50"] == pytest.approx(4.5)
    assert s["compute_ms"]["p99"] == pytest.approx(0.5)
    assert s["scan_age_ms"]["p50"] == pytest.approx(4.0)


def test_stats_empty_window():
    s = TimingStats().summary()
    assert s["ticks"] == 0 and s["jitter_ms"]["p99"] is None


def test_sleep_until_uses_the_given_clock():
    now = [100.0]

    async def main():
        await sleep_until(99.0, lambda: now[0])  # past: returns at once
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await sleep_until(100.02, lambda: now[0])
        return loop.time() - t0

    elapsed = asyncio.run(main())
    assert elapsed >= 0.015


def test_precise_sleep_never_returns_before_the_deadline():
    # The asyncio part ends `precise` early, time.sleep does the rest: clock() >= deadline on return.
    async def main():
        late = []
        for k in range(5):
            deadline = time.monotonic() + 0.003 + 0.002 * k
            await sleep_until(deadline, time.monotonic, precise=0.001)
            late.append(time.monotonic() - deadline)
        return late

    assert all(x >= 0.0 for x in asyncio.run(main()))


def test_precise_sleep_with_a_stopped_clock_is_bounded():
    # A simulated clock that does not move: the blocking part sleeps at most `precise` s.
    async def main():
        t0 = time.monotonic()
        await sleep_until(100.0005, lambda: 100.0, precise=0.001)
        return time.monotonic() - t0

    assert asyncio.run(main()) < 0.5
