"""The stall clocks of the recovery manager stand still while the wheels are held for a cause
outside the planner (drives not up, a stale sensor, the e-stop): standing then is no stall."""

from __future__ import annotations

from agv_runtime.config import load_config
from agv_runtime.planning.recovery import Recovery, RecoveryManager


def _manager() -> RecoveryManager:
    cfg = load_config(None, []).planner.recovery
    m = RecoveryManager(cfg)
    m.reset(0.0, 10.0)
    return m


def test_no_progress_while_held_is_no_stall_and_the_clock_runs_again_after():
    m = _manager()
    stall = m.cfg.stall_time
    dt = 0.08
    t = 0.0
    while t < 3.0 * stall:  # held three stall times long, no metre gained: no recovery
        t += dt
        step = m.step(t, 10.0, yielding=False, held=True)
        assert step.active is Recovery.NONE and not step.started and not step.failed
    # Released, still standing: a recovery once stall_time has passed without progress.
    released = t
    started = None
    while started is None and t < released + 2.0 * stall:
        t += dt
        step = m.step(t, 10.0, yielding=False)
        if step.started:
            started = t
    assert started is not None and started - released >= stall - dt - 1e-9


def test_the_same_standstill_unheld_starts_a_recovery_within_the_stall_time():
    m = _manager()
    stall = m.cfg.stall_time
    t, started = 0.0, None
    while started is None and t < 3.0 * stall:
        t += 0.08
        if m.step(t, 10.0, yielding=False).started:
            started = t
    assert started is not None and started <= stall + 0.08 + 1e-9
