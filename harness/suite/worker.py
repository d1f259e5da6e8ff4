"""One run of a suite, in a worker process: build, fly, judge, record; return the record and the
run folder's files as bytes (so that a remote Ray worker needs no shared file system).

Workers are long-lived: `warm()` (the pool initializer, or the first task of a Ray worker)
imports Warp and CasADi and flies each controller type of the suite for two control ticks, so
that the Warp kernel modules are loaded once per process, not once per run.
"""

from __future__ import annotations

import os
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

RUN_FILES = ("summary.json", "trajectory.csv", "step_ms.npy")

_STATE: dict[str, Any] = {"warm": None, "init_s": 0.0, "runs": 0}


@dataclass(frozen=True)
class Job:
    """What a worker needs: the scenario as it flies (validated in the driver) and its meta."""

    run_id: str
    loaded: Any  # LoadedScenario (pickled with the job)
    meta: dict[str, Any]
    device: str = "cpu"
    provenance: dict[str, Any] = field(default_factory=dict)
    overrides: list[dict[str, Any]] = field(default_factory=list)


def proc_status_mib() -> dict[str, float]:
    """This process's resident memory now and at its peak (VmRSS, VmHWM), MiB; empty off Linux."""
    out: dict[str, float] = {}
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    key, kib = line.split()[:2]
                    out["rss_mib" if key == "VmRSS:" else "peak_rss_mib"] = int(kib) / 1024
    except OSError:
        pass
    return out


def warm(controllers: tuple[str, ...] = (), device: str = "cpu") -> None:
    """Load what the suite's controllers need, once per process (idempotent)."""
    if _STATE["warm"] is not None:
        return
    t0 = time.perf_counter()
    from harness.flight import build
    from harness.runner import fly
    from harness.scenario import Scenario
    from harness.scenario_io import resolve

    for name in controllers:
        try:
            scn = Scenario.model_validate(
                {"name": "warmup", "duration_s": 0.02, "trajectory": {"type": "hover"}, "controller": {"type": name}}
            )
            loaded = resolve(Path("warmup.yaml"), None, scn)
            fly(build(loaded, device=device))
        except Exception:  # the run itself reports what is missing
            pass
    _STATE["warm"] = tuple(controllers)
    _STATE["init_s"] = time.perf_counter() - t0


def pool_init(controllers: tuple[str, ...], device: str) -> None:
    """The local pool's initializer: Ctrl-C reaches the whole process group, and the driver ends
    the workers itself, so they ignore it; then warm up."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warm(controllers, device)


def _record(job: Job, summary: dict[str, Any], timing: dict[str, float]) -> dict[str, Any]:
    keys = (
        "verdict", "gate_set", "passed", "completed", "crashed", "exit_status", "exit_message", "mae_m", "rmse_m",
        "error_std_m", "max_error_m", "flown_s", "step_ms", "thrust_smoothness_n", "motor_smoothness_n",
    )  # fmt: skip
    rec = {**job.meta, "status": "ok", **{k: summary.get(k) for k in keys}}
    rec["failed_gates"] = [{k: g.get(k) for k in ("name", "value", "limit", "note")}
                           for g in summary.get("gates") or [] if not g.get("passed")]  # fmt: skip
    if summary.get("guidance"):
        g = summary["guidance"]
        rec["guidance_stats"] = {k: g.get(k) for k in ("solves", "failures", "solve_ms")}
    rec["error"] = ""
    rec["timing"] = timing
    rec["worker"] = _worker_info()
    return rec


def _worker_info() -> dict[str, Any]:
    return {"pid": os.getpid(), "init_s": _STATE["init_s"], "runs": _STATE["runs"], **proc_status_mib()}


def error_record(job: Job, error: str) -> dict[str, Any]:
    """The record of a run that raised (outside the flight) or whose worker died."""
    return {
        **job.meta, "status": "error", "verdict": "ERROR", "passed": False, "completed": False, "crashed": False,
        "exit_status": "error", "exit_message": error, "mae_m": None, "rmse_m": None, "error_std_m": None,
        "max_error_m": None, "flown_s": 0.0, "step_ms": None, "error": error, "timing": {}, "worker": _worker_info(),
    }  # fmt: skip


def run_job(job: Job, warm_controllers: tuple[str, ...] = ()) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Fly one run; (record, {file name: bytes}). Never raises: a run that raises is an error
    record (a crash or a controller error inside the flight is the flight's own exit status)."""
    if warm_controllers:
        warm(warm_controllers, job.device)
    _STATE["runs"] += 1
    try:
        return _run(job)
    except Exception as e:
        tb = traceback.format_exception_only(type(e), e)[-1].strip()
        return error_record(job, tb), {}


def _run(job: Job) -> tuple[dict[str, Any], dict[str, bytes]]:
    from harness.flight import build
    from harness.runner import fly

    t0 = time.perf_counter()
    flight = build(job.loaded, device=job.device)
    t1 = time.perf_counter()
    log = fly(flight)
    t2 = time.perf_counter()
    return record_flight(job, log, {"build_s": t1 - t0, "fly_s": t2 - t1})


def record_flight(job: Job, log: Any, timing: dict[str, float], extra: dict[str, Any] | None = None
                  ) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Judge and record a flown FlightLog as the run `job`: (record, {file name: bytes}). The one
    tail of every executor's run (the batch's vehicles too)."""
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.record import summary_dict, write_csv, write_summary

    t2 = time.perf_counter()
    scn = job.loaded.scenario
    metrics = compute_metrics(log)
    verdict = judge(metrics, scn.gates_for())
    extra = {
        "scenario_file": job.meta.get("scenario_file"), "device": job.device, "run_id": job.run_id,
        "sweep": job.meta.get("sweep", {}), "provenance": {**job.provenance, "overrides": job.overrides},
        **(extra or {}),
    }  # fmt: skip
    summary = summary_dict(log, metrics, verdict, scn.duration_s, extra=extra)
    files: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix="sampi-run-") as tmp:
        d = Path(tmp)
        write_summary(d / "summary.json", summary)
        write_csv(d / "trajectory.csv", log)
        np.save(d / "step_ms.npy", log.step_ms.astype(np.float32))
        for name in RUN_FILES:
            files[name] = (d / name).read_bytes()
    t3 = time.perf_counter()
    timing = {**timing, "record_s": t3 - t2}
    timing["wall_s"] = sum(v for k, v in timing.items() if k in ("build_s", "fly_s", "record_s"))
    rec = _record(job, summary, timing)
    if log.error:
        rec["error"] = log.error
    return rec, files
