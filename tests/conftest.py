"""Shared test set-up: the real-data location and a reproducible hypothesis profile for CI."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests/paper_reference.py and helpers

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` next to the repository; skips the test with the reason when absent."""
    if not DATA.is_dir():
        pytest.skip(f"real data not found at {DATA} (../shared/data relative to the repository root)")
    return DATA


@pytest.fixture
def procs():
    """The CLI processes a test starts (``fleet_helpers.Procs``); every one is killed at the end."""
    from fleet_helpers import Procs

    p = Procs()
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def domain(monkeypatch):
    """A DDS domain of this test's own, on loopback without multicast (``CYCLONEDDS_URI`` and
    ``ROS_DOMAIN_ID`` set for the test): the ROS 2 tests' one definition."""
    from ros2_helpers import LOOPBACK_URI, fresh_domain

    monkeypatch.setenv("CYCLONEDDS_URI", LOOPBACK_URI)
    d = fresh_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    return d
