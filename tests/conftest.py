"""Shared test configuration: hypothesis profiles and the real-data fixture.

Real CMU motion capture files are read from ``$GKPCA_DATA/cmu`` (``GKPCA_DATA`` defaults to
``../shared/data`` relative to the repository root). When they are missing the tests that
need them are skipped, unless ``GKPCA_REQUIRE_DATA=1`` (as in CI), where they fail.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

REPO = Path(__file__).resolve().parent.parent

settings.register_profile(
    "ci",
    max_examples=40,
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev", max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("GKPCA_HYPOTHESIS_PROFILE", "ci"))


def data_root() -> Path:
    """The folder named by ``GKPCA_DATA`` (default ``../shared/data`` from the repo root)."""
    env = os.environ.get("GKPCA_DATA")
    return Path(env) if env else (REPO.parent / "shared" / "data")


def require_data() -> bool:
    return os.environ.get("GKPCA_REQUIRE_DATA", "") not in ("", "0")


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    """Path to the CMU clips; skips (or fails under ``GKPCA_REQUIRE_DATA=1``) when absent."""
    d = data_root() / "cmu"
    if not (d.is_dir() and any(d.iterdir())):
        msg = f"CMU motion capture data not found at {d} (set GKPCA_DATA)"
        if require_data():
            pytest.fail(msg + " and GKPCA_REQUIRE_DATA=1")
        pytest.skip(msg)
    return d
