"""Shared fixtures: the repository root, the shipped scenarios and ../shared when present."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SCENARIOS = REPO / "scenarios"


def pytest_configure(config: pytest.Config) -> None:
    """The Ctrl-C tests send SIGINT to the CLI in a child process. A suite started from a
    background job (``nohup``, ``cmd &`` in a script) inherits SIGINT ignored, and a child
    would then ignore it too and exit 0: give the suite Python's own handler, which a child
    resets to the default on exec."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def shared() -> Path:
    if not (SHARED / "reference" / "paper-openfoam").is_dir():
        pytest.skip("../shared is not present")
    return SHARED
