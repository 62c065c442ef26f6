"""`agv bench soak`, 2 minutes: a smoke test of the sampling only (the samples exist and are
sane), not of performance; the figures come from the benchmark itself (README)."""

from __future__ import annotations

import argparse
import json

import pytest

pytest.importorskip("can_remote", reason="python-can-remote is not installed")


@pytest.mark.timeout(420)
def test_two_minute_soak_samples_the_service_every_10_s(tmp_path):
    from agv_runtime.devtools.bench import soak

    args = argparse.Namespace(minutes=2.0, sample_seconds=10.0, rotate_seconds=None, period=0.08, config=None,
                              keep_logs=str(tmp_path))
    out = soak.run(args)
    json.dumps(out)  # the --json output is plain JSON
    samples = out["samples"]
    assert 11 <= len(samples) <= 13
    assert out["exit_code"] == 0 and out["service_errors"] == 0
    ts = [s["t_s"] for s in samples]
    # On a 10 s grid: sample k is taken at k x 10 s or later, never a whole period late (a goal
    # send blocks the sampler for at most its 3 s timeout; a late sample is followed by an early
    # one because the grid, not the last sample, sets the next due time).
    assert ts == sorted(ts)
    assert all(10.0 * k - 0.01 <= t < 10.0 * (k + 1) for k, t in enumerate(ts, start=1)), ts
    for s in samples:
        assert 20.0 < s["rss_mb"] < 4000.0
        assert 0.0 < s["cpu_pct"] < 200.0  # one process: at most both cores
        assert 5 <= s["threads"] < 200 and 5 <= s["fds"] < 1000
        assert s["compute_ticks"] > 50  # state at 12.5 Hz: ~125 per 10 s
        assert s["compute_p99_ms"] is not None and 0.0 < s["compute_p99_ms"] < 1000.0
        assert s["recorder_state"] == "recording" and s["recorder_queued"] is not None
        assert s["bytes_per_s"] is not None and s["bytes_per_s"] > 0
    files = [s["log_files"] for s in samples]
    assert files == sorted(files) and out["summary"]["rotations"] >= 2  # rotation 30 s for a 2-min run
    assert out["rotate_seconds"] == 30.0
    assert out["arrivals"] >= 1 and out["goals_refused"] == 0  # it drove there and got the next goal
    assert set(out["targets_met"]) == {"rotations_ge_2", "rss_slope_le_5mb_per_h", "threads_no_growth",
                                       "fds_no_growth", "cpu_le_10pct"}
    assert out["summary"]["rss_mb"]["slope_mb_per_h_after_first_rotation"] is not None
    assert out["summary"]["log_rate"]["mb_per_hour"] > 0
    # The folder holds what the last sample counted, plus at most the file a rotation after it
    # (or at shutdown) started: the sample grid and the rotation grid are not in phase.
    assert files[-1] <= len(list((tmp_path / "logs").glob("*.mcap"))) <= files[-1] + 1
