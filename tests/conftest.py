"""Fixtures shared by the physical tests: the paper's plant calibrated in each mode (built once)."""

import pytest

from auvmj.calibration import build_model


@pytest.fixture(scope="session")
def ideal():
    return build_model(mode="ideal")


@pytest.fixture(scope="session")
def realistic():
    return build_model(mode="realistic")
