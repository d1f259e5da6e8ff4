"""The suite command's inputs, checked in the order that keeps bad input from running or
writing anything: the matrix, then the output folder, then the executor (a Ray address is
connected to here). The CLI parses and prints; this decides."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

from harness.suite.executors import Executor, LocalExecutor, RayExecutor
from harness.suite.matrix import RunSpec, SuiteInputError, expand, parse_names, parse_seed_list, parse_sweeps
from harness.suite.suite import check_out_dir, controller_types


@dataclass
class Prepared:
    specs: list[RunSpec]
    out_dir: Path
    executor: Executor


def default_out(root: str = "reports/suites") -> Path:
    return Path(root) / dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def check_jobs(jobs: int) -> None:
    if jobs < 1:
        raise SuiteInputError([f"--jobs: must be >= 1 (got {jobs})"])


def check_device(device: str) -> None:
    if not (device == "cpu" or device.startswith("cuda")):
        raise SuiteInputError([f"--device: must be cpu or cuda[:N] (got {device!r})"])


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
) -> Prepared:
    """Raises SuiteInputError naming the argument; nothing is run or written."""
    from controller.registry import CONTROLLERS
    from harness.plants import PLANTS

    check_jobs(jobs)
    check_device(device)
    if executor not in ("local", "ray"):
        raise SuiteInputError([f"--executor: must be local or ray (got {executor!r})"])
    if ray_address is not None and executor != "ray":
        raise SuiteInputError(["--ray-address: only with --executor ray"])
    if duration_s is not None and not duration_s > 0:
        raise SuiteInputError([f"--duration: must be > 0 (got {duration_s})"])
    specs = expand(
        paths,
        controllers=parse_names("--controllers", controllers, CONTROLLERS.names()),
        plants=parse_names("--plants", plants, PLANTS.names()),
        seeds=seeds,
        seed_list=parse_seed_list(seed_list) if seed_list is not None else None,
        sweeps=parse_sweeps(sweeps),
        duration_s=duration_s,
    )
    out = out_dir or default_out()
    check_out_dir(out, resume)
    warm = controller_types(specs)
    ex: Executor = (
        RayExecutor(ray_address, jobs, warm, device) if executor == "ray" else LocalExecutor(jobs, warm, device)
    )
    return Prepared(specs, out, ex)
