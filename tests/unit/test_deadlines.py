"""The control deadlines in the metrics: steps longer than the control period, the worst
lateness, and in realtime flights how late ticks started."""

from __future__ import annotations

import numpy as np
import pytest

from harness.core import ExitStatus
from harness.flightlog import FlightLog
from harness.metrics import compute_metrics, deadlines


def make_log(step_ms: list[float], tick_late_ms: list[float] | None = None) -> FlightLog:
    n = len(step_ms)
    state = np.zeros((n, 13))
    state[:, 6] = 1.0
    return FlightLog(
        scenario="t", controller="c", plant="p", seed=0, control_dt_s=0.01, t_s=0.01 * np.arange(n), state=state,
        ref_pos_w_m=np.zeros((n, 3)), ref_vel_w_mps=np.zeros((n, 3)), thrust_cmd_n=np.full(n, 7.0),
        body_cmd=np.zeros((n, 3)), command_kind="ctbr", motor_thrusts_n=np.ones((n, 4)), step_ms=np.array(step_ms),
        exit_status=ExitStatus.COMPLETED, exit_t_s=0.01 * n, realtime=tick_late_ms is not None,
        tick_late_ms=None if tick_late_ms is None else np.array(tick_late_ms),
    )  # fmt: skip


def test_steps_over_the_period_are_counted_with_the_worst_lateness() -> None:
    log = make_log([1.0, 12.5, 3.0, 10.0])  # against a 10 ms period
    d = deadlines(log)
    assert d["period_ms"] == pytest.approx(10.0)
    assert d["missed"] == 1  # 10.0 ms is on time
    assert d["worst_lateness_ms"] == pytest.approx(2.5)
    assert d["worst_step_at_s"] == pytest.approx(0.01)  # the second tick
    assert d["realtime"] is False and "worst_tick_late_ms" not in d
    assert compute_metrics(log).deadlines == d


def test_a_flight_on_time_has_no_lateness_and_realtime_ticks_are_reported() -> None:
    log = make_log([1.0, 2.0, 3.0, 10.0], tick_late_ms=[0.1, 0.3, 11.0, 0.2])
    d = deadlines(log)
    assert d["missed"] == 0 and d["worst_lateness_ms"] == 0.0
    assert d["worst_tick_late_ms"] == pytest.approx(11.0)
    assert d["worst_tick_late_at_s"] == pytest.approx(0.02) and d["worst_step_at_s"] == pytest.approx(0.03)
    assert d["ticks_late_over_period"] == 1
