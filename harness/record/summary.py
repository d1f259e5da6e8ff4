"""summary.json: the run's metrics, verdict, configuration and provenance."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from harness.flightlog import FlightLog
from harness.gates import Verdict
from harness.metrics import Metrics, seen_vs_truth


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    return x


def summary_dict(
    log: FlightLog, metrics: Metrics, verdict: Verdict, duration_s: float, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "scenario": log.scenario,
        "controller": log.controller,
        "controller_info": log.controller_info,
        "plant": log.plant,
        "seed": log.seed,
        "duration_s": duration_s,
        "flown_s": metrics.flown_s,
        "mae_m": metrics.mae_m,
        "rmse_m": metrics.rmse_m,
        "error_std_m": metrics.error_std_m,
        "max_error_m": metrics.max_error_m,
        "crashed": metrics.crashed,
        "completed": verdict.completed,
        "exit_status": metrics.exit_status.name.lower(),
        "exit_message": _exit_message(log),
        "step_ms": metrics.step_ms,
        "deadlines": metrics.deadlines,
        "thrust_smoothness_n": metrics.thrust_smoothness_n,
        "motor_smoothness_n": metrics.motor_smoothness_n,
        "gate_set": verdict.gate_set,
        "gates": verdict.as_list(),
        "passed": verdict.passed,
        "verdict": verdict.word,
        "plant_info": log.plant_info,
    }
    if log.constraints:  # the scenario's constraints and how the flight kept them (harness.metrics.violations)
        out["constraints"] = log.constraints.model_dump(exclude_none=True)
        out["violations"] = metrics.violations
        out["violation_s"] = metrics.violation_s
    if log.rig_info:
        out["rig"] = log.rig_info
    seen = seen_vs_truth(log)
    if seen is not None:  # what the controller read against the truth: the estimate's error, the delay
        out["seen_vs_truth"] = seen
    guidance = log.controller_info.get("guidance")
    if isinstance(guidance, dict) and guidance.get("active"):
        out["guidance"] = guidance  # rate_hz, solve_ms, age_ms, failures, restarts, events
    if extra:
        out.update(extra)
    return _finite_or_none(out)


def _exit_message(log: FlightLog) -> str:
    msg = log.exit_status.value
    if not log.exit_status.completed:
        msg += f" at t = {log.exit_t_s:.2f} s"
    if log.error:
        msg += f" ({log.error})"
    return msg


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    path.write_text(json.dumps(summary, indent=2) + "\n")
