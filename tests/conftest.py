"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def pytest_sessionstart(session: pytest.Session) -> None:
    """Load (on a fresh clone: compile) the planner's numba kernels once, before any test runs.

    As `agv run` does before its devices come up: otherwise whichever test first runs the robust
    planner pays the compile (1-3 min on a busy 2-core machine) inside its own time-out."""
    from agv_runtime.config import load_config
    from agv_runtime.runtime.warm import warm_up

    warm_up(load_config(None))


@pytest.fixture
def repo_root() -> Path:
    return REPO
