"""Shared fixtures.  The real drone-sky data lives outside the repository in
../shared; tests that need it skip cleanly when it is absent."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_SKY = REPO.parent / "shared" / "datasets" / "drone-sky"


@pytest.fixture
def shared_sky() -> Path:
    if not (SHARED_SKY / "frames").is_dir():
        pytest.skip("../shared/datasets/drone-sky is not present on this machine")
    return SHARED_SKY


@pytest.fixture
def samples_dir() -> Path:
    return REPO / "soarguide" / "data" / "samples"
