from __future__ import annotations

from pathlib import Path

from harness import one_blas_thread

one_blas_thread()  # before numpy loads, as cli.py: the flights here are the CLI's

import pytest  # noqa: E402

from harness.core import VehicleParams  # noqa: E402
from harness.scenario_io import load_vehicle  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """tests/unit/* are marked `unit`, tests/integration/* `integration` (make test-fast runs unit)."""
    for item in items:
        parts = Path(str(item.fspath)).parts
        if "unit" in parts:
            item.add_marker(pytest.mark.unit)
        elif "integration" in parts:
            item.add_marker(pytest.mark.integration)


@pytest.fixture(params=["cpu", "cuda:0"])
def device(request: pytest.FixtureRequest) -> str:
    """The Warp device of a test that takes `device`: "cpu" (what CI runs), then "cuda:0", skipped
    ("no CUDA device") where Warp finds none; `-k cuda` picks the CUDA cases. A test that
    parametrizes `device` itself keeps its own values. A cuda:0 case builds nothing on Warp's CPU
    device (a GPU machine may have no Warp CPU compiler): its references are the single-vehicle
    code's float64 on the host, or the same device's."""
    name: str = request.param
    if name != "cpu":
        wp = pytest.importorskip("warp")
        if not wp.is_cuda_available():
            pytest.skip("no CUDA device")
    return name


@pytest.fixture(scope="session")
def params() -> VehicleParams:
    return load_vehicle("table1")


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT
