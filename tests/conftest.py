"""Shared fixtures: the repository root, the shipped scenarios and ../shared when present."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SCENARIOS = REPO / "scenarios"


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def shared() -> Path:
    if not (SHARED / "reference" / "paper-openfoam").is_dir():
        pytest.skip("../shared is not present")
    return SHARED
