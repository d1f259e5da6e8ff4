"""Metrics: pure functions of the recorded FlightLog."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from harness.core import Array, Constraints, ExitStatus, percentiles
from harness.flightlog import FlightLog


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
    return {k: float("nan") if v is None else v for k, v in percentiles(log.step_ms, (50, 99, 100)).items()}


def deadlines(log: FlightLog) -> dict[str, object]:
    """The control period against the controller's steps: how many took longer (missed), by how
    much the worst did (worst_lateness_ms, 0 when none), and in realtime flights how late the
    ticks started behind their wall-clock slots (worst_tick_late_ms); the flight times of the
    longest step and of the latest tick (worst_step_at_s, worst_tick_late_at_s), to find them in
    the recording."""
    period_ms = log.control_dt_s * 1e3
    steps = log.step_ms
    out: dict[str, object] = {
        "period_ms": period_ms,
        "ticks": int(steps.size),
        "missed": int(np.count_nonzero(steps > period_ms)),
        "worst_lateness_ms": float(max(0.0, steps.max() - period_ms)) if steps.size else 0.0,
        "worst_step_at_s": float(log.t_s[int(np.argmax(steps))]) if steps.size else None,
        "realtime": log.realtime,
    }
    if log.tick_late_ms is not None:
        late = log.tick_late_ms
        out["worst_tick_late_ms"] = float(late.max()) if late.size else 0.0
        out["worst_tick_late_at_s"] = float(log.t_s[int(np.argmax(late))]) if late.size else None
        out["ticks_late_over_period"] = int(np.count_nonzero(late > period_ms))
    return out


def thrust_smoothness_n(log: FlightLog) -> float:
    """Mean absolute change of the commanded collective thrust per control step, N."""
    return float(np.mean(np.abs(np.diff(log.thrust_cmd_n)))) if log.thrust_cmd_n.size > 1 else 0.0


def motor_smoothness_n(log: FlightLog) -> float:
    """Mean absolute change of the motor thrusts per control step (over motors), N."""
    m = log.motor_thrusts_n
    return float(np.mean(np.abs(np.diff(m, axis=0)))) if len(m) > 1 else 0.0


def seen_vs_truth(log: FlightLog, max_lag_s: float = 0.2, lag_step_s: float = 0.001) -> dict[str, object] | None:
    """What the controller read against the truth (None where it read the truth: the ideal rig):
    the error at the same tick (rms per part: position m, velocity m/s, attitude rad, body rates
    rad/s) and the delay measured from the log: the lag L (0..max_lag_s, in lag_step_s) that
    minimizes the mean squared distance between the position read at t and the true position at
    t - L (the truth linear between ticks)."""
    seen = log.seen_state
    if seen is None or len(log.t_s) < 3:
        return None
    x = log.state
    ok = np.all(np.isfinite(seen), axis=1) & np.all(np.isfinite(x), axis=1)
    if ok.sum() < 3:
        return None
    d = seen[ok] - x[ok]
    q_err = np.minimum(np.linalg.norm(seen[ok, 6:10] - x[ok, 6:10], axis=1),
                       np.linalg.norm(seen[ok, 6:10] + x[ok, 6:10], axis=1))  # fmt: skip
    t = log.t_s[ok]
    lags = np.arange(0.0, max_lag_s + 1e-12, lag_step_s)
    t_hi = t - max_lag_s >= t[0]  # ticks whose every lagged truth lies inside the log
    sse = []
    for lag in lags:
        shifted = np.stack([np.interp(t[t_hi] - lag, t, x[ok, c]) for c in range(3)], axis=1)
        sse.append(float(np.mean(np.sum((seen[ok][t_hi, :3] - shifted) ** 2, axis=1))))
    best = int(np.argmin(sse)) if t_hi.any() else 0
    parts = (("pos_m", slice(0, 3)), ("vel_mps", slice(3, 6)), ("rate_radps", slice(10, 13)))
    rms = {name: float(np.sqrt(np.mean(np.sum(d[:, sl] ** 2, axis=1)))) for name, sl in parts}
    rms["att_rad"] = float(np.sqrt(np.mean((2 * q_err) ** 2)))  # |dq| ~ angle / 2 for small angles
    return {"error_rms": rms, "delay_s": float(lags[best]) if t_hi.any() else None,
            "per_axis_std": {"pos_m": d[:, 0:3].std(axis=0).tolist(), "vel_mps": d[:, 3:6].std(axis=0).tolist(),
                             "rate_radps": d[:, 10:13].std(axis=0).tolist()}}  # fmt: skip


def violation_depths_m(log: FlightLog, constraints: Constraints) -> dict[str, Array]:
    """How far past each constraint given the true state was at each tick, (T,) >= 0, metres:
    floor: floor_m - z; tube: |p - p_ref| - tube_m; box: the distance from the position to the box.
    The constraints' own lines (the controllers' barriers start margin_m inside them); a
    non-finite state (a diverged flight, judged by its exit status) is no violation."""
    p = log.pos_w_m
    out: dict[str, Array] = {}
    if constraints.floor_m is not None:
        out["floor"] = constraints.floor_m - p[:, 2]
    if constraints.tube_m is not None:
        out["tube"] = np.linalg.norm(p - log.ref_pos_w_m, axis=1) - constraints.tube_m
    if constraints.box_m is not None:
        lo, hi = np.asarray(constraints.box_m[0]), np.asarray(constraints.box_m[1])
        out["box"] = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
    return {k: np.where(np.isfinite(d), np.maximum(d, 0.0), 0.0) for k, d in out.items()}


def violations(log: FlightLog, constraints: Constraints) -> dict[str, dict[str, float]]:
    """Per constraint given (floor, tube, box): time_s, the ticks past it times the control period;
    depth_max_m, how far past it at worst; depth_integral_m_s, the depth summed over those ticks
    times the control period (violation_depths_m)."""
    dt = log.control_dt_s
    return {
        name: {"time_s": float(np.count_nonzero(d > 0) * dt), "depth_max_m": float(d.max()) if d.size else 0.0,
               "depth_integral_m_s": float(d.sum() * dt)}
        for name, d in violation_depths_m(log, constraints).items()
    }  # fmt: skip


def violation_s(log: FlightLog, constraints: Constraints) -> float:
    """The time past any constraint (a tick past two counts once), s: what `violation_s_max` judges."""
    depths = list(violation_depths_m(log, constraints).values())
    if not depths:
        return 0.0
    return float(np.count_nonzero(np.any(np.stack(depths) > 0, axis=0)) * log.control_dt_s)


@dataclass(frozen=True)
class Metrics:
    mae_m: float
    rmse_m: float
    error_std_m: float
    max_error_m: float
    crashed: bool
    exit_status: ExitStatus
    flown_s: float
    planned_s: float
    step_ms: dict[str, float]
    thrust_smoothness_n: float
    motor_smoothness_n: float
    deadlines: dict[str, object]
    violations: dict[str, dict[str, float]]  # per constraint given (empty without constraints)
    violation_s: float  # the time past any constraint, s

    @property
    def whole_flight(self) -> bool:
        """The flight ran its whole planned duration."""
        return self.exit_status.completed

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["exit_status"] = self.exit_status.name.lower()
        return d


def compute_metrics(log: FlightLog) -> Metrics:
    """Every metric of the flight; the constraints judged are the log's (the scenario's)."""
    return Metrics(
        mae_m=mae_m(log),
        rmse_m=rmse_m(log),
        error_std_m=error_std_m(log),
        max_error_m=max_error_m(log),
        crashed=log.exit_status.crashed,
        exit_status=log.exit_status,
        flown_s=log.exit_t_s,
        planned_s=log.planned_s,
        step_ms=step_ms_stats(log),
        thrust_smoothness_n=thrust_smoothness_n(log),
        motor_smoothness_n=motor_smoothness_n(log),
        deadlines=deadlines(log),
        violations=violations(log, log.constraints),
        violation_s=violation_s(log, log.constraints),
    )
