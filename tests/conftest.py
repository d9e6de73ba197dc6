"""Shared fixtures: the real data folder and the cache for generated inputs."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    return Path(os.environ.get("ORCHARD_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real data of ../shared/data (or $ORCHARD_DATA); skips when absent."""
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"real data not found at {path} (set ORCHARD_DATA)")
    return path


def require_file(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data file missing: {path}")
    return path


@pytest.fixture(scope="session")
def cache_dir() -> Path:
    """Generated inputs (simulated bags) live outside the repository."""
    path = Path(os.environ.get("ORCHARD_CACHE", Path.home() / ".cache" / "orchard-slam")) / "tests"
    path.mkdir(parents=True, exist_ok=True)
    return path
