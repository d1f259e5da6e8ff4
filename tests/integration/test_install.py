"""A non-editable install finds its fixtures: build the wheel, install it into a folder of its
own, and fly a scenario from outside the checkout with only that install of sampi on the path."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, root: Path) -> tuple[Path, str]:
    """The wheel and what its build printed on stderr."""
    wheels = tmp_path_factory.mktemp("wheels")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(root)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    (wheel,) = wheels.glob("sampi-*.whl")
    return wheel, build.stderr


def test_the_wheel_builds_without_warnings_and_holds_every_fixture(built: tuple[Path, str], root: Path) -> None:
    """setuptools warns (35 lines each) about every fixtures/ data folder it is not told is a
    package: `make demo` printed some 300 lines of them."""
    import zipfile

    wheel, stderr = built
    assert "sampi_fixtures" not in stderr and "Warning" not in stderr, stderr
    names = set(zipfile.ZipFile(wheel).namelist())
    files = [p for p in (root / "fixtures").rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    want = {"sampi_fixtures/" + p.relative_to(root / "fixtures").as_posix() for p in files}
    assert len(want) > 20 and want <= names, sorted(want - names)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory, built: tuple[Path, str]) -> Path:
    target = tmp_path_factory.mktemp("site")
    wheel, _ = built
    inst = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert inst.returncode == 0, inst.stderr
    return target


def test_the_wheel_carries_the_fixtures_and_flies(installed: Path, root: Path, tmp_path: Path) -> None:
    assert (installed / "sampi_fixtures" / "vehicles" / "table1.yaml").is_file()
    scenario = tmp_path / "s.yaml"
    scenario.write_text("name: s\nduration_s: 0.3\ntrajectory: {type: hover}\ncontroller: {type: px4_pid}\n")
    env = {**os.environ, "PYTHONPATH": str(installed)}
    env.pop("SAMPI_FIXTURES", None)
    code = (
        "import harness, sys; assert harness.__file__.startswith(sys.argv[1]), harness.__file__; "
        "from harness.scenario_io import fixtures_dir; assert str(fixtures_dir()).startswith(sys.argv[1]); "
        "import cli; sys.argv = ['sampi', 'run', sys.argv[2], '--out', sys.argv[3], '-q']; cli.app()"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(installed), str(scenario), str(tmp_path / "out")],
        capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "out" / "summary.json").is_file()
