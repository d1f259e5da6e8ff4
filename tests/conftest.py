from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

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


def _udp_bound(port: int) -> bool | None:
    """Whether a socket of this machine is bound to UDP `port` (None: /proc/net/udp cannot be read)."""
    with contextlib.suppress(OSError), open("/proc/net/udp") as f:
        return any(line.split()[1].endswith(f":{port:04X}") for line in list(f)[1:])
    return None


def _serve_when_heard(sim: Any, port: int, timeout_s: float = 10.0) -> Any:
    """Start `sim` (a SimVehicle, built, not started) once its client listens on UDP `port` (the
    address it sends to, udpin://127.0.0.1:port): its first HEARTBEAT, sent as it starts, then
    reaches the client, which otherwise waits up to the 1 s period for the next (PX4's rate). The
    client comes first, as a ground station up before the vehicle boots; what either does after is
    unchanged. Without /proc/net/udp, or no client within timeout_s, it starts then. Returns sim,
    whose stop() also cancels a start still waiting."""
    lock, cancelled = threading.Lock(), threading.Event()

    def start() -> None:
        deadline = time.monotonic() + timeout_s
        while not cancelled.is_set() and time.monotonic() < deadline and _udp_bound(port) is False:
            time.sleep(0.002)
        with lock:
            if not cancelled.is_set():
                sim.start()

    waiter = threading.Thread(target=start, name="sim-vehicle-start", daemon=True)
    stop = sim.stop

    def stop_after_start() -> None:
        with lock:
            cancelled.set()
        waiter.join()
        stop()

    sim.stop = stop_after_start
    waiter.start()
    return sim


@pytest.fixture(scope="session")
def serve_when_heard() -> Callable[..., Any]:
    """_serve_when_heard(sim, port): a sim-vehicle serving from the moment its client listens."""
    return _serve_when_heard
