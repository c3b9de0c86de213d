"""Shared fixtures. Tests that read ../shared skip cleanly when it is absent (a user's clone has none)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REFERENCE = SHARED / "reference"


@pytest.fixture
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip("../shared/reference is absent (only developers' checkouts have it)")
    return REFERENCE
