"""Metrics: pure functions of the recorded FlightLog."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from harness.model import Array
from harness.runner import FlightLog


def position_error_m(log: FlightLog) -> Array:
    """Euclidean position error per control tick, (T,)."""
    return np.linalg.norm(log.pos_w_m - log.ref_pos_w_m, axis=1)


def mae_m(log: FlightLog) -> float:
    """Mean Euclidean position error over the run (the paper's MAE), metres."""
    e = position_error_m(log)
    return float(e.mean()) if e.size else float("nan")


def rmse_m(log: FlightLog) -> float:
    """Root mean square of the Euclidean position error, metres."""
    e = position_error_m(log)
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def error_std_m(log: FlightLog) -> float:
    e = position_error_m(log)
    return float(e.std()) if e.size else float("nan")


def max_error_m(log: FlightLog) -> float:
    e = position_error_m(log)
    return float(e.max()) if e.size else float("nan")


def step_ms_stats(log: FlightLog) -> dict[str, float]:
    """Controller step wall time: median, p99 and max, milliseconds."""
    s = log.step_ms
    if not s.size:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"median": float(np.median(s)), "p99": float(np.percentile(s, 99)), "max": float(s.max())}


def thrust_smoothness_n(log: FlightLog) -> float:
    """Mean absolute change of the commanded collective thrust per control step, N."""
    return float(np.mean(np.abs(np.diff(log.thrust_cmd_n)))) if log.thrust_cmd_n.size > 1 else 0.0


def motor_smoothness_n(log: FlightLog) -> float:
    """Mean absolute change of the motor thrusts per control step (over motors), N."""
    m = log.motor_thrusts_n
    return float(np.mean(np.abs(np.diff(m, axis=0)))) if len(m) > 1 else 0.0


@dataclass(frozen=True)
class Metrics:
    mae_m: float
    rmse_m: float
    error_std_m: float
    max_error_m: float
    crashed: bool
    exit_status: str
    flown_s: float
    step_ms: dict[str, float]
    thrust_smoothness_n: float
    motor_smoothness_n: float

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def compute_metrics(log: FlightLog) -> Metrics:
    return Metrics(
        mae_m=mae_m(log),
        rmse_m=rmse_m(log),
        error_std_m=error_std_m(log),
        max_error_m=max_error_m(log),
        crashed=log.exit_status.crashed,
        exit_status=log.exit_status.name.lower(),
        flown_s=log.exit_t_s,
        step_ms=step_ms_stats(log),
        thrust_smoothness_n=thrust_smoothness_n(log),
        motor_smoothness_n=motor_smoothness_n(log),
    )
