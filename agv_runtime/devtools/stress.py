"""Run the test suite (or part of it) N times beside K busy-loop processes; report each run.

``python -m agv_runtime.devtools.stress --runs 10 --busy 4`` from a checkout: K processes spin
on the CPU (each one ends by itself after ``--busy-seconds`` even if this script is killed, and
is terminated when the runs are done), then ``python -m pytest`` runs N times in a row. Each run
writes a JUnit XML report into a temporary directory; from it this prints one line per run:
pass/fail, wall time (s), test counts and the failing test ids, then a summary with the slowest
tests. ``--json`` prints the same as one JSON object instead; ``--out FILE`` also writes it to
FILE. Exit code 0 when every run passed, 1 when any failed, 2 on bad arguments.

This is what issue 13 section 4 asks as proof that no test depends on the machine's load. For
finding flaky tests quickly, pass a few files: ``--pytest-args "tests/test_drive_controller.py
-p no:randomly"``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

# Spins until its own deadline: bounded even when the parent dies without cleaning up.
# It also ends when its parent goes (the parent id changes).
_BUSY = ("import os, time\nparent = os.getppid()\nend = time.monotonic() + float({seconds})\n"
         "while time.monotonic() < end and os.getppid() == parent:\n    pass\n")


@dataclass
class TestResult:
    """One test case of a run: ``id`` as pytest's node id, ``seconds`` its duration."""

    id: str
    outcome: str  # "passed", "failed", "error", "skipped"
    seconds: float
    message: str = ""


@dataclass
class RunResult:
    """One suite run: ``ok`` when pytest exited 0; ``seconds`` wall time."""

    index: int
    ok: bool
    returncode: int
    seconds: float
    counts: dict[str, int]
    failed: list[str]
    tests: list[TestResult] = field(default_factory=list)


def node_id(case: ET.Element) -> str:
    """pytest's node id of a JUnit ``testcase`` (``classname`` is the dotted module path plus
    any class, ``name`` the function with its parameters)."""
    classname = case.get("classname", "")
    name = case.get("name", "")
    parts = classname.split(".")
    # The module part ends at the first component that starts with "Test" (a class), if any.
    for i, p in enumerate(parts):
        if p.startswith("Test") and i > 0:
            return "/".join(parts[:i]) + ".py::" + "::".join(parts[i:]) + "::" + name
    return "/".join(parts) + ".py::" + name if classname else name


def parse_junit(path: Path) -> list[TestResult]:
    """Every test case of a JUnit XML file as written by ``pytest --junitxml``."""
    root = ET.parse(path).getroot()
    out = []
    for case in root.iter("testcase"):
        outcome, message = "passed", ""
        for tag in ("failure", "error", "skipped"):
            el = case.find(tag)
            if el is not None:
                outcome = {"failure": "failed"}.get(tag, tag)
                message = (el.get("message") or "").splitlines()[0][:300] if el.get("message") else ""
                break
        out.append(TestResult(node_id(case), outcome, float(case.get("time") or 0.0), message))
    return out


def start_busy(k: int, seconds: float) -> list[subprocess.Popen]:
    code = _BUSY.format(seconds=seconds)
    return [subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL) for _ in range(k)]


def stop_busy(procs: Sequence[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def failed_in_log(log: Path) -> list[str]:
    """Test ids pytest's ``-rfE`` summary names (``FAILED id - ...``, ``ERROR id``), for a run
    that ended without its JUnit report (timed out, killed)."""
    out = []
    if log.exists():
        for ln in log.read_text(errors="replace").splitlines():
            for tag in ("FAILED ", "ERROR "):
                if ln.startswith(tag):
                    out.append(ln[len(tag):].split(" - ")[0].strip())
    return out


def run_once(index: int, pytest_args: list[str], workdir: Path, timeout: Optional[float], cwd: Path,
             quiet: bool = True) -> RunResult:
    """One pytest run; its output goes to ``workdir/run-N.log`` (or the terminal if not
    ``quiet``), its JUnit report to ``workdir/run-N.xml``."""
    report = workdir / f"run-{index}.xml"
    log = workdir / f"run-{index}.log"
    cmd = [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rfE", f"--junitxml={report}", *pytest_args]
    t0 = time.monotonic()
    with open(log, "w") as out:
        sink = None if not quiet else out
        # A session of its own: on timeout the whole group (pytest and what it started) goes.
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=sink, stderr=sink, start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            rc = -1
        except BaseException:  # Ctrl-C: the run and what it started go too
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            raise
    seconds = time.monotonic() - t0
    tests = parse_junit(report) if report.exists() else []
    counts: dict[str, int] = {}
    for t in tests:
        counts[t.outcome] = counts.get(t.outcome, 0) + 1
    failed = [t.id for t in tests if t.outcome in ("failed", "error")] or failed_in_log(log)
    if rc == -1:
        failed.append(f"(run timed out after {timeout:.0f} s)")
    elif rc != 0 and not failed:
        failed.append(f"(pytest exited {rc} with no failing test case)")
    return RunResult(index, rc == 0, rc, round(seconds, 1), counts, failed, tests)


def line(r: RunResult) -> str:
    counts = " ".join(f"{k}={v}" for k, v in sorted(r.counts.items()))
    head = f"run {r.index}: {'PASS' if r.ok else 'FAIL'} {r.seconds:.1f} s {counts}"
    if r.failed:
        head += "\n" + "\n".join(f"  failed: {f}" for f in r.failed)
    return head


def summary(runs: list[RunResult], busy: int, pytest_args: list[str], top: int = 10) -> dict:
    passed = sum(r.ok for r in runs)
    durations: dict[str, list[float]] = {}
    failures: dict[str, int] = {}
    for r in runs:
        for t in r.tests:
            durations.setdefault(t.id, []).append(t.seconds)
        for f in r.failed:
            failures[f] = failures.get(f, 0) + 1
    slow = sorted(((max(v), k) for k, v in durations.items()), reverse=True)[:top]
    return {
        "runs": len(runs),
        "passed": passed,
        "failed": len(runs) - passed,
        "busy": busy,
        "pytest_args": pytest_args,
        "cpu_count": os.cpu_count(),
        "run_seconds": [r.seconds for r in runs],
        "failures": dict(sorted(failures.items(), key=lambda kv: -kv[1])),
        "slowest": [{"id": k, "max_seconds": round(s, 2)} for s, k in slow],
        "per_run": [{k: v for k, v in asdict(r).items() if k != "tests"} for r in runs],
    }


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m agv_runtime.devtools.stress", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="suite runs, one after the other (default 3)")
    ap.add_argument("--busy", type=int, default=4, help="busy-loop processes beside the runs (default 4)")
    ap.add_argument("--pytest-args", default="", help="arguments for pytest, one shell-quoted string (default: the whole suite)")
    ap.add_argument("--busy-seconds", type=float, default=None,
                    help="each busy loop ends by itself after this long (default: runs x --run-timeout)")
    ap.add_argument("--run-timeout", type=float, default=3600.0, help="a run taking longer than this fails (s, default 3600)")
    ap.add_argument("--cwd", default=".", help="directory to run pytest in (default: the current one)")
    ap.add_argument("--show-output", action="store_true", help="let pytest print to this terminal")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text lines")
    ap.add_argument("--out", default=None, help="also write the JSON summary to this file")
    ap.add_argument("--keep", default=None, help="keep each run's pytest log and JUnit XML in this directory")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.exit(2, f"{ap.prog}: error: --runs must be at least 1 (got {args.runs})\n")
    if args.busy < 0:
        ap.exit(2, f"{ap.prog}: error: --busy must be 0 or more (got {args.busy})\n")
    if args.run_timeout <= 0:
        ap.exit(2, f"{ap.prog}: error: --run-timeout must be positive (got {args.run_timeout})\n")
    try:
        args.pytest_list = shlex.split(args.pytest_args)
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: --pytest-args: {exc}\n")
    if not Path(args.cwd).is_dir():
        ap.exit(2, f"{ap.prog}: error: --cwd {args.cwd}: not a directory\n")
    return args


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    busy_seconds = args.busy_seconds if args.busy_seconds is not None else args.runs * args.run_timeout
    runs: list[RunResult] = []

    def on_term(signum, frame):  # as Ctrl-C: the run, then the busy loops, are stopped
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    procs = start_busy(args.busy, busy_seconds)
    try:
        with tempfile.TemporaryDirectory(prefix="agv-stress-") as tmp:
            workdir = Path(args.keep) if args.keep else Path(tmp)
            workdir.mkdir(parents=True, exist_ok=True)
            for i in range(1, args.runs + 1):
                r = run_once(i, args.pytest_list, workdir, args.run_timeout, Path(args.cwd), quiet=not args.show_output)
                runs.append(r)
                if not args.json:
                    print(line(r), flush=True)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    finally:
        stop_busy(procs)
        signal.signal(signal.SIGTERM, previous)
    result = summary(runs, args.busy, args.pytest_list)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{result['passed']} of {result['runs']} runs passed with {args.busy} busy loops "
              f"(run seconds: {', '.join(f'{s:.0f}' for s in result['run_seconds'])})")
        for k, n in result["failures"].items():
            print(f"  {n}x {k}")
        if result["slowest"]:
            print("slowest: " + ", ".join(f"{s['id']} {s['max_seconds']:.1f} s" for s in result["slowest"][:5]))
    return 0 if runs and all(r.ok for r in runs) and len(runs) == args.runs else 1


if __name__ == "__main__":
    sys.exit(main())
