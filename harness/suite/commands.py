"""The suite command's inputs, checked in the order that keeps bad input from running or
writing anything: the matrix, then the output folder, then the executor (a Ray address is
connected to here). The CLI parses and prints; this decides."""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.suite.executors import BatchExecutor, Executor, LocalExecutor, RayExecutor
from harness.suite.matrix import RunSpec, SuiteInputError, expand, parse_names, parse_seed_list, parse_sweeps
from harness.suite.suite import check_out_dir, controller_types

MAX_VEHICLES = 1024  # a batch's vehicles when --max-vehicles is not given


@dataclass
class Prepared:
    specs: list[RunSpec]
    out_dir: Path
    executor: Executor
    arguments: dict[str, Any]  # what makes the matrix (suite.json's `arguments`; --resume compares them)


def matrix_arguments(
    paths: list[Path],
    controllers: list[str] | None,
    plants: list[str] | None,
    seeds: int | None,
    seed_list: list[int] | None,
    sweeps: list[tuple[str, list[Any]]],
    duration_s: float | None,
    device: str,
) -> dict[str, Any]:
    """The arguments that decide what a suite flies, parsed (JSON values, paths absolute). The
    rest (--jobs, --executor, --ray-address, --batch, --gpus-per-task, --max-vehicles, --quiet) only
    decide where and how it is flown."""
    return {
        "PATH": [str(p.resolve()) for p in paths], "--controllers": controllers, "--plants": plants,
        "--seeds": seeds, "--seed-list": seed_list, "--sweep": [f"{k}={','.join(map(str, v))}" for k, v in sweeps],
        "--duration": duration_s, "--device": device,
    }  # fmt: skip


def _shown(key: str, value: Any) -> str:
    if value is None or value == []:
        return "(not given)"
    if isinstance(value, list):
        return (" " if key in ("PATH", "--sweep") else ",").join(map(str, value))
    return str(value)


def check_resume(out_dir: Path, arguments: dict[str, Any], specs: list[RunSpec]) -> None:
    """A resumed suite must be the suite in out_dir: the same matrix arguments (each one that
    differs is named, was -> now) and the same runs (a scenario file edited since changes them).
    Raises SuiteInputError; nothing is written."""
    path = out_dir / "suite.json"
    if not path.is_file():
        return
    try:
        plan = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SuiteInputError([f"--resume: cannot read {path}: {e}"]) from None
    was = plan.get("arguments")
    if isinstance(was, dict):
        differ = [k for k in arguments if was.get(k) != arguments[k]]
        if differ:
            raise SuiteInputError(
                [f"--resume: {k}: was {_shown(k, was.get(k))}, now {_shown(k, arguments[k])} (the suite in "
                 f"{out_dir} was made with other arguments: give the same ones, or another --out)" for k in differ]
            )  # fmt: skip
    ignored = ("scenario_file",)  # as written on the command line; PATH compares the files
    before = {r["run_id"]: {k: v for k, v in r.items() if k not in ignored} for r in plan.get("runs", [])}
    now = {s.run_id: {k: v for k, v in json.loads(json.dumps(s.meta(), default=str)).items() if k not in ignored}
           for s in specs}  # fmt: skip
    if before != now:
        gone, new = sorted(set(before) - set(now)), sorted(set(now) - set(before))
        changed = sorted(k for k in set(before) & set(now) if before[k] != now[k])
        parts = [f"{len(x)} {what} ({', '.join(x[:3])}{', ...' if len(x) > 3 else ''})"
                 for x, what in ((gone, "of its runs are not in this matrix"), (new, "runs are new"),
                                 (changed, "runs changed"))
                 if x]  # fmt: skip
        raise SuiteInputError(
            [f"--resume: the runs differ from the suite's in {out_dir}: {'; '.join(parts)} (a scenario file edited "
             "since? give the same arguments and files, or another --out)"]
        )  # fmt: skip


def default_out(root: str = "reports/suites") -> Path:
    return Path(root) / dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def check_jobs(jobs: int) -> None:
    if jobs < 1:
        raise SuiteInputError([f"--jobs: must be >= 1 (got {jobs})"])


def check_device(device: str, here: bool = False) -> None:
    """cpu or cuda[:N]; `here`: and on this machine (the batch executor flies in this process)."""
    if not (device == "cpu" or device.startswith("cuda")):
        raise SuiteInputError([f"--device: must be cpu or cuda[:N] (got {device!r})"])
    if here:
        from harness.bench import device_problem

        problem = device_problem(device)
        if problem:
            raise SuiteInputError([f"--device {device}: {problem}"])


def check_placement(
    executor: str, device: str, batch: bool, gpus_per_task: float | None, max_vehicles: int | None
) -> None:
    """--batch, --gpus-per-task and --max-vehicles against --executor and --device (SuiteInputError)."""
    import math

    if batch and executor != "ray":
        raise SuiteInputError(["--batch: only with --executor ray (--executor batch flies batches on this machine)"])
    if max_vehicles is not None:
        if executor != "batch" and not (executor == "ray" and batch):
            raise SuiteInputError(["--max-vehicles: only with --executor batch or --executor ray --batch"])
        if max_vehicles < 1:
            raise SuiteInputError([f"--max-vehicles: must be >= 1 (got {max_vehicles})"])
    if gpus_per_task is None:
        return
    g = gpus_per_task
    if executor != "ray":
        raise SuiteInputError([f"--gpus-per-task: only with --executor ray (the {executor} executor uses --device)"])
    if not math.isfinite(g) or g < 0:
        raise SuiteInputError([f"--gpus-per-task: must be >= 0 (got {g:g})"])
    if g > 1 and g != int(g):
        raise SuiteInputError([f"--gpus-per-task: a fraction only below 1, as Ray asks (got {g:g})"])
    if g > 0 and device == "cpu":
        raise SuiteInputError([f"--gpus-per-task {g:g}: the flights run on --device cpu and would not use a GPU "
                               "(give --device cuda:0)"])  # fmt: skip
    tail = device.partition(":")[2]
    index = int(tail) if tail.isdigit() else 0
    if g > 0 and index >= math.ceil(g):
        seen = "cuda:0" if math.ceil(g) == 1 else f"cuda:0 to cuda:{math.ceil(g) - 1}"
        raise SuiteInputError([f"--device {device}: a Ray task sees only the GPUs it is given, as {seen} (Ray sets "
                               "CUDA_VISIBLE_DEVICES; give --device cuda:0)"])  # fmt: skip


def prepare(
    paths: list[Path],
    controllers: str | None,
    plants: str | None,
    seeds: int | None,
    seed_list: str | None,
    sweeps: list[str] | None,
    duration_s: float | None,
    jobs: int,
    executor: str,
    ray_address: str | None,
    out_dir: Path | None,
    resume: bool,
    device: str,
    batch: bool = False,
    gpus_per_task: float | None = None,
    max_vehicles: int | None = None,
) -> Prepared:
    """Raises SuiteInputError naming the argument; nothing is run or written. `batch` (with the
    ray executor): a Ray task per batch; `gpus_per_task`: the GPUs Ray gives every task;
    `max_vehicles`: the most vehicles a batch (default 1024)."""
    from controller.registry import CONTROLLERS
    from harness.plants import PLANTS

    check_jobs(jobs)
    check_device(device)
    if executor not in ("local", "ray", "batch"):
        raise SuiteInputError([f"--executor: must be local, ray or batch (got {executor!r})"])
    if ray_address is not None and executor != "ray":
        raise SuiteInputError(["--ray-address: only with --executor ray"])
    check_placement(executor, device, batch, gpus_per_task, max_vehicles)
    check_device(device, here=executor == "batch")  # the batch flies in this process: its device is here
    if duration_s is not None and not duration_s > 0:
        raise SuiteInputError([f"--duration: must be > 0 (got {duration_s})"])
    ctrl_names = parse_names("--controllers", controllers, CONTROLLERS.names())
    plant_names = parse_names("--plants", plants, PLANTS.names())
    seed_values = parse_seed_list(seed_list) if seed_list is not None else None
    sweep_values = parse_sweeps(sweeps)
    specs = expand(paths, controllers=ctrl_names, plants=plant_names, seeds=seeds, seed_list=seed_values,
                   sweeps=sweep_values, duration_s=duration_s)  # fmt: skip
    arguments = matrix_arguments(paths, ctrl_names, plant_names, seeds, seed_values, sweep_values, duration_s, device)
    out = out_dir or default_out()
    check_out_dir(out, resume)
    if resume:
        check_resume(out, arguments, specs)
    warm = controller_types(specs)
    ex: Executor
    vehicles = max_vehicles or MAX_VEHICLES
    if executor == "ray":
        ex = RayExecutor(ray_address, jobs, warm, device, gpus_per_task or 0.0, batch, vehicles)
    elif executor == "batch":
        ex = BatchExecutor(jobs, warm, device, vehicles)
    else:
        ex = LocalExecutor(jobs, warm, device)
    return Prepared(specs, out, ex, arguments)
