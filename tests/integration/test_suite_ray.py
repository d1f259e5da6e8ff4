"""`--executor ray`: the same suite on a local Ray instance gives the same results, bit for bit,
as the local pool (a run is a pure function of scenario, seed and code), and the same files.
Skipped where ray (the `cluster` extra) is not installed."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from harness.suite.executors import LocalExecutor, RayExecutor  # noqa: E402
from harness.suite.matrix import expand, parse_sweeps  # noqa: E402
from harness.suite.suite import controller_types, run_suite  # noqa: E402

SAME = ("run_id", "scenario", "controller", "plant", "seed", "sweep", "verdict", "exit_status", "crashed", "mae_m",
        "rmse_m", "max_error_m", "error_std_m", "flown_s", "thrust_smoothness_n", "motor_smoothness_n")  # fmt: skip


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_and_local_give_identical_results(root: Path, tmp_path: Path, local_ray: None) -> None:
    specs = expand([root / "scenarios" / "hover.yaml", root / "scenarios" / "paper" / "star_wind.yaml"],
                   controllers=["px4_pid"], seed_list=[4, 5], duration_s=1.0,
                   sweeps=parse_sweeps(["trajectory.altitude_m=1.0,1.5"]))  # fmt: skip
    assert len(specs) == 8
    warm = controller_types(specs)
    local = run_suite(specs, tmp_path / "local", LocalExecutor(2, warm), report=False)
    on_ray = run_suite(specs, tmp_path / "ray", RayExecutor(None, 2, warm), report=False)
    assert local.ran == on_ray.ran == 8 and on_ray.errors == 0

    def by_id(o: object) -> dict[str, dict[str, object]]:
        return {r["run_id"]: {k: r.get(k) for k in SAME} for r in o.records}  # type: ignore[attr-defined]

    assert by_id(on_ray) == by_id(local)
    ray_pids = {r["worker"]["pid"] for r in on_ray.records}
    assert len(ray_pids) <= 2  # Ray reuses its worker processes
    for rid in by_id(local):  # the run folders came back with the results
        a = (tmp_path / "local" / "runs" / rid / "trajectory.csv").read_bytes()
        b = (tmp_path / "ray" / "runs" / rid / "trajectory.csv").read_bytes()
        assert a == b, rid
    assert (tmp_path / "ray" / "table.md").read_text() == (tmp_path / "local" / "table.md").read_text()
    assert json.loads((tmp_path / "ray" / "suite.json").read_text())["executor"] == "ray"
