"""Helpers of the fault tests (issue 15 §3): tick sampling and reading the run's MCAP log."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.reader import make_reader

GOAL = ["mission.goal=[14.0, 8.0]"]


@pytest.fixture
def driver_logs():
    """The drivers' log lines reach /log whatever ran before in this process (`agv drive-jog`
    raises ``agv_runtime.drivers.cia402`` to CRITICAL for its own output and leaves it so)."""
    lg = logging.getLogger("agv_runtime.drivers.cia402")
    before = lg.level
    lg.setLevel(logging.NOTSET)
    yield
    lg.setLevel(before)


class SampledReports(list):
    """``AppRig.reports`` that also samples ``probe()`` right after each tick (on the loop
    thread, in the observer): what a device looked like when the tick's command went out."""

    def __init__(self, probe: Callable[[], object]):
        super().__init__()
        self.probe = probe
        self.samples: list = []

    def append(self, report) -> None:  # the observer
        self.samples.append(self.probe())
        super().append(report)


def topic(log_dir: Path, name: str) -> list[dict]:
    """Every message on ``name`` in the run's MCAP files (oldest file first), as JSON."""
    out = []
    for path in sorted(Path(log_dir).glob("*.mcap")):
        with open(path, "rb") as f:
            out.extend(json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == name)
    return out


def log_lines(log_dir: Path) -> list[str]:
    return [m["message"] for m in topic(log_dir, "/log")]


def moving(report) -> bool:
    return report.output.wheels != (0.0, 0.0)
