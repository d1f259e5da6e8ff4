"""`--executor ray --batch`: the driver plans the batches as the batch executor does, each batch is
one Ray task (num_gpus from --gpus-per-task) and the runs that cannot batch are ordinary Ray tasks;
the suite folder is the local batch executor's. Here on a local Ray instance without GPUs (the
num_gpus=0 path, device cpu: the same code otherwise). Skipped where ray is not installed."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

ray = pytest.importorskip("ray")

from cli import app  # noqa: E402
from harness.suite.executors import BatchExecutor, RayExecutor, check_gpus  # noqa: E402
from harness.suite.matrix import SuiteInputError, expand  # noqa: E402
from harness.suite.suite import controller_types, run_suite  # noqa: E402

CLEAN = """name: {name}
duration_s: 1.0
seed: 1
trajectory: {{type: circle, radius_m: {radius}, period_s: 5.0, altitude_m: 1.0, ramp_s: 1.0}}
controller: {{type: px4_pid}}
"""
TIMING = ("timing", "worker", "step_ms")  # a record's fields that differ between any two flights of it
SUMMARY_TIMING = ("step_ms", "deadlines", "batch")  # a summary's (batch: compared apart)
BATCH_SAME = ("vehicles", "device", "graph", "ticks", "chunk")


@pytest.fixture(scope="module")
def local_ray() -> Iterator[None]:
    ray.init(num_cpus=2, num_gpus=0, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _scenarios(tmp_path: Path, root: Path) -> list[Path]:
    """Two px4_pid circles (they batch: one group) and a hover on the `model` plant, which has no
    batched form (ordinary tasks)."""
    paths = []
    for name, radius in (("circle_r1", 1.0), ("circle_r15", 1.5)):
        p = tmp_path / f"{name}.yaml"
        p.write_text(CLEAN.format(name=name, radius=radius))
        paths.append(p)
    hover = tmp_path / "hover_model.yaml"
    hover.write_text("name: hover_model\nduration_s: 1.0\nseed: 1\ntrajectory: {type: hover}\n"
                     "plant: {type: model}\ncontroller: {type: px4_pid}\n")
    return [*paths, hover]


def _same(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in rec.items() if k not in TIMING}


def test_ray_batches_write_the_local_batch_executors_folder(root: Path, tmp_path: Path, local_ray: None) -> None:
    specs = expand(_scenarios(tmp_path, root), controllers=["px4_pid"], seeds=3, duration_s=1.0)
    assert len(specs) == 9
    warm = controller_types(specs)
    local_ex = BatchExecutor(2, warm, "cpu", max_vehicles=4)
    ray_ex = RayExecutor(None, 2, warm, "cpu", gpus_per_task=0.0, batch=True, max_vehicles=4)
    local = run_suite(specs, tmp_path / "local", local_ex, report=False)
    on_ray = run_suite(specs, tmp_path / "ray", ray_ex, report=False)
    assert local.ran == on_ray.ran == 9 and local.errors == on_ray.errors == 0
    # the plan: the six circles in batches of 4 and 2, the three hovers on the model plant one task each
    assert sorted(b["vehicles"] for b in ray_ex.batches) == sorted(b["vehicles"] for b in local_ex.batches) == [2, 4]
    assert ray_ex.notes == [
        "ray: 6 runs in 2 batches on cpu, one Ray task each with 0 GPUs",
        "ray: 3 runs fly as single Ray tasks instead: plant model has no batched form",
    ]
    recs_local = {r["run_id"]: r for r in local.records}
    recs_ray = {r["run_id"]: r for r in on_ray.records}
    assert set(recs_ray) == set(recs_local)
    for rid, r in recs_local.items():
        assert _same(recs_ray[rid]) == _same(r), rid
    maes = {r["mae_m"] for rid, r in recs_ray.items() if rid.startswith("circle")}
    assert len(maes) == 2  # the two radii fly apart (a vehicle's record is its own, not a neighbour's)
    driver = os.getpid()
    for rid in recs_local:
        a, b = tmp_path / "local" / "runs" / rid, tmp_path / "ray" / "runs" / rid
        assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes(), rid
        sa, sb = json.loads((a / "summary.json").read_text()), json.loads((b / "summary.json").read_text())
        assert {k: v for k, v in sa.items() if k not in SUMMARY_TIMING} == {
            k: v for k, v in sb.items() if k not in SUMMARY_TIMING
        }, rid
        if rid.startswith("circle"):  # flown in a batch task on a Ray worker, which says where
            assert {k: sb["batch"][k] for k in BATCH_SAME} == {k: sa["batch"][k] for k in BATCH_SAME}, rid
            assert sb["batch"]["ray"]["node_id"] and sb["batch"]["ray"]["gpu_ids"] == [], rid
            assert "ray" not in sa["batch"] and recs_ray[rid]["worker"]["pid"] != driver, rid
        else:
            assert "batch" not in sb and "batch" not in sa, rid
    for name in ("table.md", "table.csv"):
        assert (tmp_path / "ray" / name).read_text() == (tmp_path / "local" / name).read_text(), name
    assert json.loads((tmp_path / "ray" / "suite.json").read_text())["executor"] == "ray-batch"
    assert ray.is_initialized()  # the executor leaves a Ray instance it did not start


def _run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, list(args))
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["--executor", "ray", "--batch", "--gpus-per-task", "1", "--device", "cuda:0"],
         "error: --gpus-per-task 1: the Ray cluster has no GPU (it has 2 CPUs and 0 GPUs on 1 node)"),
        (["--executor", "batch", "--gpus-per-task", "1", "--device", "cuda:0"],
         "error: --gpus-per-task: only with --executor ray (the batch executor uses --device)"),
        (["--gpus-per-task", "1", "--device", "cuda:0"],
         "error: --gpus-per-task: only with --executor ray (the local executor uses --device)"),
        (["--executor", "batch", "--batch"],
         "error: --batch: only with --executor ray (--executor batch flies batches on this machine)"),
        (["--executor", "ray", "--batch", "--gpus-per-task", "1"],
         "error: --gpus-per-task 1: the flights run on --device cpu and would not use a GPU (give --device cuda:0)"),
        (["--executor", "ray", "--gpus-per-task", "1", "--device", "cuda:1"],
         "error: --device cuda:1: a Ray task sees only the GPUs it is given, as cuda:0 (Ray sets "
         "CUDA_VISIBLE_DEVICES; give --device cuda:0)"),
        (["--executor", "ray", "--gpus-per-task", "1.5", "--device", "cuda:0"],
         "error: --gpus-per-task: a fraction only below 1, as Ray asks (got 1.5)"),
        (["--executor", "ray", "--gpus-per-task", "-1", "--device", "cuda:0"],
         "error: --gpus-per-task: must be >= 0 (got -1)"),
        (["--executor", "ray", "--max-vehicles", "4"],
         "error: --max-vehicles: only with --executor batch or --executor ray --batch"),
        (["--executor", "batch", "--max-vehicles", "0"], "error: --max-vehicles: must be >= 1 (got 0)"),
    ],
)  # fmt: skip
def test_bad_placements_exit_2_with_one_line(
    root: Path, tmp_path: Path, local_ray: None, args: list[str], line: str
) -> None:
    out = tmp_path / "never"
    code, text = _run("suite", str(root / "scenarios" / "hover.yaml"), "--out", str(out), *args)
    assert code == 2, text
    assert text.strip() == line
    assert not out.exists()  # nothing written, nothing flown
    assert ray.is_initialized()  # a refused suite leaves the instance it found


def test_the_executor_refuses_gpus_the_cluster_lacks_before_any_task(local_ray: None) -> None:
    """(Unrefused, the tasks would wait for a GPU forever.)"""
    with pytest.raises(SuiteInputError) as e:
        RayExecutor(None, 2, (), "cuda:0", gpus_per_task=1, batch=True)
    assert e.value.messages == ["--gpus-per-task 1: the Ray cluster has no GPU (it has 2 CPUs and 0 GPUs on 1 node)"]
    assert ray.is_initialized()


def test_a_cluster_without_a_node_of_that_many_gpus_is_named() -> None:
    one_gpu = {"Alive": True, "Resources": {"CPU": 8.0, "GPU": 1.0}}
    nodes = [one_gpu, one_gpu, {"Alive": False, "Resources": {"CPU": 8.0, "GPU": 4.0}}]  # a dead node does not count
    totals = {"CPU": 16.0, "GPU": 2.0}
    assert check_gpus(1, totals, nodes) == "" and check_gpus(0.5, totals, nodes) == ""
    assert check_gpus(2, totals, nodes) == (
        "--gpus-per-task 2: no node of the Ray cluster has 2 GPUs (it has 2 GPUs on 2 nodes, at most 1 on one)"
    )
    assert check_gpus(1, {"CPU": 16.0}, nodes[:1]) == (
        "--gpus-per-task 1: the Ray cluster has no GPU (it has 16 CPUs and 0 GPUs on 1 node)"
    )
