from __future__ import annotations

import math

import numpy as np
import pytest

from harness.core import ExitStatus
from harness.flightlog import FlightLog
from harness.gates import judge
from harness.metrics import compute_metrics, mae_m, max_error_m, rmse_m, step_ms_stats, thrust_smoothness_n
from harness.scenario import Gates


def make_log(errors_xyz: list[tuple[float, float, float]], status: ExitStatus = ExitStatus.COMPLETED) -> FlightLog:
    n = len(errors_xyz)
    state = np.zeros((n, 13))
    state[:, 6] = 1.0
    ref = np.zeros((n, 3))
    state[:, :3] = np.asarray(errors_xyz, dtype=float).reshape(n, 3)
    return FlightLog(
        scenario="t", controller="c", plant="p", seed=0, control_dt_s=0.01,
        t_s=0.01 * np.arange(n), state=state, ref_pos_w_m=ref, ref_vel_w_mps=np.zeros((n, 3)),
        thrust_cmd_n=np.array([7.0, 8.0, 7.5, 7.5])[:n], body_cmd=np.zeros((n, 3)), command_kind="ctbr",
        motor_thrusts_n=np.ones((n, 4)), step_ms=np.array([1.0, 2.0, 3.0, 10.0])[:n], exit_status=status,
        exit_t_s=0.01 * n,
    )  # fmt: skip


def test_error_metrics_match_hand_computation() -> None:
    # Euclidean errors 5, 0, 13, 2
    log = make_log([(3, 4, 0), (0, 0, 0), (5, 0, 12), (0, 0, 2)])
    assert mae_m(log) == pytest.approx(5.0)
    assert rmse_m(log) == pytest.approx(math.sqrt((25 + 0 + 169 + 4) / 4))
    assert max_error_m(log) == 13.0
    assert compute_metrics(log).error_std_m == pytest.approx(np.std([5, 0, 13, 2]))
    assert thrust_smoothness_n(log) == pytest.approx((1.0 + 0.5 + 0.0) / 3)
    stats = step_ms_stats(log)
    assert stats["median"] == 2.5 and stats["max"] == 10.0
    assert stats["p99"] == pytest.approx(np.percentile([1, 2, 3, 10], 99))


def test_gates_pass_and_fail_on_their_limits() -> None:
    m = compute_metrics(make_log([(0.1, 0, 0)] * 4))
    v = judge(m, Gates(mae_m_max=0.2, rmse_m_max=0.2))
    assert v.passed and v.exit_code == 0
    assert [g.name for g in v.gates] == ["mae_m", "rmse_m", "crash"]
    v = judge(m, Gates(mae_m_max=0.05))
    assert not v.passed and v.exit_code == 1
    assert v.gates[0].value == pytest.approx(0.1) and v.gates[0].limit == 0.05


def test_crash_gate_modes() -> None:
    crashed = compute_metrics(make_log([(0, 0, 0)] * 4, ExitStatus.GROUND))
    fine = compute_metrics(make_log([(0, 0, 0)] * 4))
    assert crashed.crashed and not fine.crashed
    assert not judge(crashed, Gates(crash="must_not")).passed
    assert judge(crashed, Gates(crash="expected")).passed
    assert not judge(fine, Gates(crash="expected")).passed
    # allowed: the crash is no failure, but a flight that ends early passes only under `expected`
    v = judge(crashed, Gates(crash="allowed"))
    assert not v.passed and {g.name: g.passed for g in v.gates} == {"crash": True, "whole_flight": False}
    assert judge(fine, Gates(crash="allowed")).passed


@pytest.mark.parametrize(
    ("status", "code", "word"),
    [
        (ExitStatus.COMPLETED, 0, "PASS"),
        (ExitStatus.DIVERGED, 1, "DIVERGED"),
        (ExitStatus.CONTROLLER_ERROR, 1, "CONTROLLER ERROR"),
        (ExitStatus.INTERRUPTED, 130, "INTERRUPTED"),
        (ExitStatus.TERMINATED, 143, "TERMINATED"),
    ],
)
def test_every_way_a_flight_ends_has_its_exit_code(status: ExitStatus, code: int, word: str) -> None:
    v = judge(compute_metrics(make_log([(0, 0, 0)] * 4, status)), Gates(crash="allowed"))
    assert (v.exit_code, v.word) == (code, word)
    assert v.passed is (status is ExitStatus.COMPLETED)


def test_an_interrupted_flight_never_passes() -> None:
    m = compute_metrics(make_log([(0, 0, 0)] * 4, ExitStatus.INTERRUPTED))
    assert not m.crashed
    assert not judge(m, Gates(crash="allowed")).passed


def test_empty_log_gives_nan_not_an_error() -> None:
    m = compute_metrics(make_log([]))
    assert math.isnan(m.mae_m)
    assert not judge(m, Gates(mae_m_max=1.0)).passed
