"""Shared fixtures.  The real drone-sky data lives outside the repository in
../shared; tests that need it skip cleanly when it is absent."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_SKY = REPO.parent / "shared" / "datasets" / "drone-sky"
SHARED_CCSN = REPO.parent / "shared" / "datasets" / "ccsn"


@pytest.fixture
def shared_sky() -> Path:
    if not (SHARED_SKY / "frames").is_dir():
        pytest.skip("../shared/datasets/drone-sky is not present on this machine")
    return SHARED_SKY


@pytest.fixture
def shared_ccsn() -> Path:
    if not (SHARED_CCSN / "Cu").is_dir():
        pytest.skip("../shared/datasets/ccsn is not present on this machine")
    return SHARED_CCSN


@pytest.fixture
def samples_dir() -> Path:
    return REPO / "soarguide" / "data" / "samples"
