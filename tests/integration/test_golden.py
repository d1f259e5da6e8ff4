"""Behaviour pinned across refactors: these flights give the trajectory.csv recorded before the
layers change (fixtures/golden/, written by `sampi run SCENARIO --duration D` on the code before
it), to the CSV's printed precision (6 significant digits). The mppi and sa_mppi files were
regenerated once, deliberately, when Eq. (6) moved to the spread-normalized cost (the fidelity
issue: with the raw cost lambda = 1e-4 made the weights a hard argmin), and the sa_mppi file once
more when SA-MPPI's default gamma went from 0.02 to 0 (the Fig. 7 sweep, reports/paper); both once
more when the MPPI family's step key moved from seed + t to a hash of (seed, t) (consecutive seeds
had drawn the same samples a control period apart: controller/mppi_kernels.py)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

CASES = [
    ("hover", "hover", 2, None),
    ("circle_wind", "circle_wind", 3, None),
    ("star_composite", "star_composite", 2, None),
    ("star_composite_sa_mppi", "star_composite_sa_mppi", 2, None),
    ("mppi", "star_composite", 1, "mppi"),
]


Runs = dict[str, tuple["subprocess.Popen[bytes]", Path]]


@pytest.fixture(scope="module")
def flown(root: Path, tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest) -> Iterator[Runs]:
    """The selected cases' `sampi run`s, started at once (simulated time: a flight does not depend
    on the machine's load), each in its own folder, its output in output.txt beside it: golden ->
    (its process, its folder)."""
    selected = {item.callspec.params["golden"] for item in request.session.items
                if item.module is request.module and hasattr(item, "callspec")}  # fmt: skip
    runs: Runs = {}
    for golden, scenario, duration, controller in CASES:
        if golden not in selected:
            continue
        out = tmp_path_factory.mktemp(golden) / "run"
        cmd = [sys.executable, "-m", "cli", "run", str(root / "scenarios" / f"{scenario}.yaml"), "--duration",
               str(duration), "--out", str(out), "-q"]  # fmt: skip
        if controller:
            cmd += ["--controller", controller]
        with (out.parent / "output.txt").open("w") as f:
            runs[golden] = (subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=root), out)
    yield runs
    for proc, _ in runs.values():
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize(("golden", "scenario", "duration", "controller"), CASES)
def test_the_flight_is_the_recorded_one(
    root: Path, flown: Runs, golden: str, scenario: str, duration: int, controller: str | None
) -> None:
    proc, out = flown[golden]
    proc.wait(timeout=300)
    assert proc.returncode in (0, 1), (out.parent / "output.txt").read_text()  # the gates are for the whole flight
    want = np.genfromtxt(root / "fixtures" / "golden" / f"{golden}.csv", delimiter=",", names=True)
    got = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    assert want.dtype.names and got.dtype.names and set(want.dtype.names) <= set(got.dtype.names)  # columns by name
    assert got.shape == want.shape
    for name in want.dtype.names:  # the columns the goldens were recorded with (later ones are appended)
        # 6 significant digits: one unit in the last printed place of values up to 10
        assert np.allclose(got[name], want[name], rtol=2e-5, atol=2e-4), (name, np.abs(got[name] - want[name]).max())
