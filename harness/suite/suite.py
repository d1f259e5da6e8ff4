"""A suite: the matrix's runs on an executor, written into one folder as they finish.

    DIR/suite.json        the plan (every run's meta), the command, provenance, timing
    DIR/results.jsonl     one record per finished run, appended as it finishes
    DIR/runs/<run_id>/    summary.json, trajectory.csv, step_ms.npy of each run
    DIR/table.md, .csv    MAE mean +- std over seeds, 95 % CI, RMSE, crashes (harness.suite.table)
    DIR/report.md, .html  the tables and the figures in DIR/figures/ (harness.suite.report)

A run that crashes, fails a gate or raises is recorded as such and the suite goes on. Ctrl-C and
SIGTERM stop the workers, keep every finished run and still write the tables.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.runner import Terminated, sigterm_raises
from harness.suite import results
from harness.suite.executors import Executor
from harness.suite.matrix import RunSpec, SuiteInputError
from harness.suite.worker import Job


@dataclass
class Progress:
    """What the progress bar shows after each finished run."""

    done: int
    failed: int
    total: int
    skipped: int
    elapsed_s: float
    record: dict[str, Any]

    @property
    def eta_s(self) -> float | None:
        """Seconds left at the mean pace of the runs so far (None before the first)."""
        ran = self.done - self.skipped
        if ran <= 0:
            return None
        return self.elapsed_s / ran * (self.total - self.done)


@dataclass
class Outcome:
    total: int
    skipped: int
    ran: int = 0
    failed: int = 0
    errors: int = 0
    stopped: str = ""  # "", "interrupted" or "terminated"
    wall_s: float = 0.0
    records: list[dict[str, Any]] = field(default_factory=list)
    out_dir: Path = Path()

    @property
    def passed(self) -> bool:
        return not self.stopped and all(r.get("passed") for r in self.records)

    def verdict_lines(self, shown: int = 10) -> list[str]:
        """Why the suite exits as it does: every run passed, or which did not and why (the first
        `shown` of them; report.md lists all). Nothing when the suite was stopped."""
        if self.stopped:
            return []
        bad = [r for r in self.records if not r.get("passed")]
        if not bad:
            return [f"verdict: PASS (all {len(self.records)} runs passed)"]
        earlier = len(bad) - self.failed
        head = f"verdict: FAIL: {len(bad)} of {len(self.records)} runs did not pass"
        if earlier and self.skipped:
            head += f" ({earlier} of them finished before this --resume)"
        lines = [head + ":"] + [f"  {r['run_id']}: {results.why_not_passed(r)}" for r in bad[:shown]]
        if len(bad) > shown:
            lines.append(f"  ... and {len(bad) - shown} more (report.md: Runs that did not pass)")
        return lines


def check_out_dir(out_dir: Path, resume: bool) -> None:
    """Refuse an output folder before anything runs (SuiteInputError); nothing is created."""
    if out_dir.exists() and not out_dir.is_dir():
        raise SuiteInputError([f"--out {out_dir}: exists and is not a folder"])
    if out_dir.is_dir() and any(out_dir.iterdir()) and not resume:
        raise SuiteInputError([f"--out {out_dir}: the folder is not empty; pass --resume to go on with it"])
    if resume and out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / "results.jsonl").is_file():
        raise SuiteInputError([f"--out {out_dir}: --resume needs a suite folder (no results.jsonl in it)"])
    existing = next((p for p in (out_dir, *out_dir.parents) if p.exists()), Path("."))
    if not existing.is_dir():
        raise SuiteInputError([f"--out {out_dir}: {existing} is a file, not a folder"])
    try:
        fd, probe = tempfile.mkstemp(prefix=".sampi-probe-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise SuiteInputError([f"--out {out_dir}: cannot write in {existing}: {e.strerror or e}"]) from None


def controller_types(specs: list[RunSpec]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(s.controller for s in specs))


def write_run(out_dir: Path, run_id: str, files: dict[str, bytes]) -> str:
    d = out_dir / "runs" / run_id
    d.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (d / name).write_bytes(data)
    return str(d.relative_to(out_dir))


def run_suite(
    specs: list[RunSpec],
    out_dir: Path,
    executor: Executor,
    resume: bool = False,
    device: str = "cpu",
    provenance: dict[str, Any] | None = None,
    on_progress: Callable[[Progress], None] | None = None,
    report: bool = True,
    arguments: dict[str, Any] | None = None,
) -> Outcome:
    """`arguments`: what makes the matrix (harness.suite.commands.matrix_arguments), kept in
    suite.json for --resume to compare."""
    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    res_path = out_dir / "results.jsonl"
    before = results.read(res_path) if resume else []
    done_ids = results.finished(before)
    todo = [s for s in specs if s.run_id not in done_ids]
    outcome = Outcome(total=len(specs), skipped=len(specs) - len(todo), out_dir=out_dir)
    prov = provenance or {}
    _write_plan(out_dir, specs, executor.name, prov, resume, arguments)
    jobs = [Job(s.run_id, s.loaded, s.meta(), device, prov, s.overrides) for s in todo]
    done = outcome.skipped
    try:
        with sigterm_raises():
            try:
                for job, rec, files in executor.run(jobs):
                    if rec.get("exit_status") in results.UNFINISHED:
                        continue  # stopped by a signal: not finished, --resume flies it again
                    if files:
                        rec["run_dir"] = write_run(out_dir, job.run_id, files)
                    results.append(res_path, rec)
                    done += 1
                    outcome.ran += 1
                    outcome.failed += not rec.get("passed")
                    outcome.errors += rec.get("status") == "error"
                    if on_progress is not None:
                        on_progress(
                            Progress(done, outcome.failed, len(specs), outcome.skipped, time.perf_counter() - t0, rec)
                        )
            except KeyboardInterrupt:
                outcome.stopped = "interrupted"
                executor.stop()
            except Terminated:
                outcome.stopped = "terminated"
                executor.stop()
    finally:
        if not outcome.stopped:
            executor.close()
    run_wall = time.perf_counter() - t0
    order = {s.run_id: i for i, s in enumerate(specs)}  # the tables in the plan's order, not the finishing order
    mine = [r for r in results.read(res_path) if r["run_id"] in order]
    outcome.records = sorted(mine, key=lambda r: order[r["run_id"]])
    t1 = time.perf_counter()
    from harness.suite.table import write_tables

    write_tables(out_dir, outcome.records)
    if report:
        from harness.suite.report import write_report

        write_report(out_dir, outcome.records, stopped=outcome.stopped)
    outcome.wall_s = time.perf_counter() - t0
    _write_timing(out_dir, outcome, run_wall, time.perf_counter() - t1)
    return outcome


def _write_plan(
    out_dir: Path, specs: list[RunSpec], executor: str, prov: dict[str, Any], resume: bool,
    arguments: dict[str, Any] | None = None,
) -> None:  # fmt: skip
    path = out_dir / "suite.json"
    plan: dict[str, Any] = json.loads(path.read_text()) if resume and path.is_file() else {}
    plan.update({"executor": executor, "provenance": prov, "runs": [s.meta() for s in specs]})
    if arguments is not None:
        plan["arguments"] = arguments
    if resume:
        plan["resumed"] = [*plan.get("resumed", []), prov.get("utc", "")]
    path.write_text(json.dumps(plan, indent=2, default=str) + "\n")


def _write_timing(out_dir: Path, outcome: Outcome, run_wall_s: float, tables_s: float) -> None:
    """The suite's cost around the runs (what BENCHMARKS.md reports)."""
    path = out_dir / "suite.json"
    plan = json.loads(path.read_text())
    ran = [r for r in outcome.records if r.get("timing")]
    workers: dict[int, dict[str, Any]] = {}
    for r in ran:
        w = r.get("worker") or {}
        if "pid" in w:
            workers[w["pid"]] = w
    plan["timing"] = {
        "wall_s": outcome.wall_s,
        "runs_phase_s": run_wall_s,
        "tables_report_s": tables_s,
        "run_wall_s_sum": sum(r["timing"]["wall_s"] for r in ran),
        "fly_s_sum": sum(r["timing"]["fly_s"] for r in ran),
        "workers": len(workers),
        "worker_init_s": [w.get("init_s") for w in workers.values()],
        "worker_peak_rss_mib": [w.get("peak_rss_mib") for w in workers.values()],
    }
    plan["outcome"] = {"total": outcome.total, "skipped": outcome.skipped, "ran": outcome.ran,
                       "failed": outcome.failed, "errors": outcome.errors, "stopped": outcome.stopped}  # fmt: skip
    path.write_text(json.dumps(plan, indent=2, default=str) + "\n")
