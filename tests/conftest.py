"""Shared fixtures. Real datasets are found at ``../shared/datasets`` from the project root."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

PROJECT_ROOT = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("LOC2D_DATASETS", PROJECT_ROOT.parent / "shared" / "datasets"))
TEST_DATA = Path(__file__).resolve().parent / "data"

# No per-example deadline (the first example of a test may JIT-compile numba kernels); under CI the
# examples are derandomized so a run is repeatable.
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("ci", parent=settings.get_profile("dev"), derandomize=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session")
def datasets_dir() -> Path:
    """The shared real datasets; tests that need them skip with a reason where absent."""
    if not DATASETS.is_dir():
        pytest.skip(f"real datasets not found at {DATASETS} (set LOC2D_DATASETS)")
    return DATASETS


@pytest.fixture(scope="session")
def test_data_dir() -> Path:
    """Small fixtures committed under tests/data."""
    return TEST_DATA
