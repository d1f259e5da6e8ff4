from __future__ import annotations

from pathlib import Path

import pytest

from harness.model import VehicleParams, load_vehicle

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def params() -> VehicleParams:
    return load_vehicle("table1")


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT
