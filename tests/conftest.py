"""Shared test helpers: the optional ../shared fixtures and small synthetic meshes."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_FIXTURES = REPO.parent / "shared" / "fixtures"


@pytest.fixture
def shared_fixture():
    """Return a function mapping a fixture name to its path, skipping when ../shared is absent."""

    def get(name: str) -> Path:
        path = SHARED_FIXTURES / name
        if not path.is_file():
            pytest.skip(f"shared fixture {name} not available")
        return path

    return get
