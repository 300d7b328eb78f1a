"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

#: ../shared/data beside the repository (present on developer machines and in CI).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """Path to ../shared/data; skips the test with a reason when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real-data sample folder {SHARED_DATA} is absent (../shared not beside the repo)")
    return SHARED_DATA
