"""agv_runtime.devtools.stress: runs pytest N times beside busy loops and reports each run."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

from agv_runtime.devtools import stress


def _suite(d: Path) -> Path:
    (d / "test_sample.py").write_text(textwrap.dedent("""
        import os

        def test_passes():
            assert True

        def test_fails_when_asked():
            assert os.environ.get("STRESS_SAMPLE_FAIL") != "1", "asked to fail"

        class TestGroup:
            def test_in_a_class(self):
                pass
    """))
    return d


def test_runs_report_pass_fail_ids_and_durations(tmp_path: Path, monkeypatch, capsys):
    _suite(tmp_path)
    out = tmp_path / "summary.json"
    monkeypatch.setenv("STRESS_SAMPLE_FAIL", "1")
    # No busy loop here (test_busy_loops_... covers them): the suite this runs in is not slowed.
    rc = stress.main(["--runs", "2", "--busy", "0", "--cwd", str(tmp_path),
                      "--pytest-args", "test_sample.py -p no:randomly", "--out", str(out)])
    assert rc == 1
    text = capsys.readouterr().out
    assert "run 1: FAIL" in text and "run 2: FAIL" in text and "0 of 2 runs passed with 0 busy loops" in text
    assert "  failed: test_sample.py::test_fails_when_asked" in text
    summary = json.loads(out.read_text())
    assert summary["runs"] == 2 and summary["passed"] == 0 and summary["busy"] == 0
    assert summary["failures"] == {"test_sample.py::test_fails_when_asked": 2}
    assert summary["per_run"][0]["counts"] == {"passed": 2, "failed": 1}
    assert summary["per_run"][1]["failed"] == ["test_sample.py::test_fails_when_asked"]
    ids = {s["id"] for s in summary["slowest"]}
    assert ids == {"test_sample.py::test_passes", "test_sample.py::test_fails_when_asked",
                   "test_sample.py::TestGroup::test_in_a_class"}

    monkeypatch.delenv("STRESS_SAMPLE_FAIL")
    rc = stress.main(["--runs", "1", "--busy", "0", "--cwd", str(tmp_path), "--json",
                      "--pytest-args", "test_sample.py -p no:randomly"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["passed"] == 1 and summary["failures"] == {} and summary["per_run"][0]["ok"] is True


def test_a_run_over_its_timeout_fails_and_names_the_timeout(tmp_path: Path, capsys):
    (tmp_path / "test_slow.py").write_text("import time\n\ndef test_slow():\n    time.sleep(60)\n")
    rc = stress.main(["--runs", "1", "--busy", "0", "--cwd", str(tmp_path), "--run-timeout", "3",
                      "--pytest-args", "test_slow.py -p no:randomly"])
    assert rc == 1
    assert "(run timed out after 3 s)" in capsys.readouterr().out


def test_busy_loops_end_by_themselves_and_are_stopped():
    procs = stress.start_busy(2, seconds=30.0)
    try:
        assert all(p.poll() is None for p in procs)
    finally:
        stress.stop_busy(procs)
    assert all(p.poll() is not None for p in procs)
    short = stress.start_busy(1, seconds=0.2)
    assert short[0].wait(30.0) == 0  # the deadline is inside the loop itself


def test_bad_arguments_are_one_line_exit_2(capsys):
    for argv in (["--runs", "0"], ["--busy", "-1"], ["--pytest-args", "'unclosed"], ["--cwd", "/no/such/dir"]):
        try:
            stress.main(argv)
        except SystemExit as exc:
            assert exc.code == 2
        else:
            raise AssertionError(f"{argv} accepted")
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error:" in err[0], err
