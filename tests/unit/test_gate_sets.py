"""Gates per controller: `gates: {default: ..., sa_mppi: ...}` beside the flat form (the default
set); a controller's set is the default's with the fields it names replaced; the set of the
controller that flies (after --controller) judges, and the verdict names it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.core import ExitStatus
from harness.flightlog import FlightLog
from harness.gates import judge
from harness.metrics import compute_metrics
from harness.scenario import Gates, GateSet
from harness.scenario_io import ScenarioError, apply_overrides, load_scenario

HEAD = "name: g\nduration_s: 1.0\ntrajectory: {type: hover}\ncontroller: {type: px4_pid}\n"


def scenario(tmp_path: Path, gates: str) -> Path:
    f = tmp_path / "g.yaml"
    f.write_text(HEAD + gates)
    return f


def flight_with_error(err_m: float) -> FlightLog:
    n = 4
    state = np.zeros((n, 13))
    state[:, 6] = 1.0
    state[:, 0] = err_m
    return FlightLog(
        scenario="g", controller="c", plant="p", seed=0, control_dt_s=0.01, t_s=0.01 * np.arange(n), state=state,
        ref_pos_w_m=np.zeros((n, 3)), ref_vel_w_mps=np.zeros((n, 3)), thrust_cmd_n=np.full(n, 7.5),
        body_cmd=np.zeros((n, 3)), command_kind="ctbr", motor_thrusts_n=np.ones((n, 4)), step_ms=np.ones(n),
        exit_status=ExitStatus.COMPLETED, exit_t_s=0.01 * n,
    )  # fmt: skip


def test_the_flat_form_is_the_default_set_for_every_controller(tmp_path: Path) -> None:
    scn = load_scenario(scenario(tmp_path, "gates: {mae_m_max: 0.01, crash: allowed}\n")).scenario
    for ctrl in ("px4_pid", "sa_mppi", None):
        assert scn.gates_for(ctrl) == GateSet("default", Gates(mae_m_max=0.01, crash="allowed"))
    assert load_scenario(scenario(tmp_path, "")).scenario.gates_for() == GateSet("default", Gates())


def test_a_controllers_set_replaces_only_the_fields_it_names(tmp_path: Path) -> None:
    f = scenario(tmp_path, "gates:\n  default: {mae_m_max: 0.002, rmse_m_max: 0.003, crash: allowed}\n"
                           "  sa_mppi: {mae_m_max: 0.006}\n  mppi: {rmse_m_max: null}\n")  # fmt: skip
    scn = load_scenario(f).scenario
    assert scn.gates_for("sa_mppi") == GateSet("sa_mppi", Gates(mae_m_max=0.006, rmse_m_max=0.003, crash="allowed"))
    assert scn.gates_for("mppi") == GateSet("mppi", Gates(mae_m_max=0.002, crash="allowed"))  # null drops a limit
    assert scn.gates_for("l1_mpc").name == "default" and scn.gates_for().name == "default"  # the file's px4_pid
    again, _ = apply_overrides(load_scenario(f), controller="sa_mppi", seed=3)  # re-validated from its dump
    assert again.scenario.gates_for() == scn.gates_for("sa_mppi")
    assert again.scenario.gates == scn.gates


def test_the_flying_controllers_set_judges_and_the_verdict_names_it(tmp_path: Path) -> None:
    f = scenario(tmp_path, "gates:\n  default: {mae_m_max: 0.002}\n  sa_mppi: {mae_m_max: 0.006}\n")
    metrics = compute_metrics(flight_with_error(0.004))  # between the two limits
    pid = load_scenario(f)
    sa, _ = apply_overrides(pid, controller="sa_mppi")
    v = judge(metrics, pid.scenario.gates_for())
    assert not v.passed and v.gate_set == "default" and v.gates[0].limit == 0.002
    v = judge(metrics, sa.scenario.gates_for())
    assert v.passed and v.gate_set == "sa_mppi" and v.gates[0].limit == 0.006
    assert judge(metrics, Gates(mae_m_max=0.006)).gate_set == "default"  # a bare set is the default


@pytest.mark.parametrize(
    ("gates", "line", "field", "words"),
    [
        ("gates:\n  default: {}\n  sa_mpi: {mae_m_max: 1}\n", 5, "gates", "'sa_mpi' is not a controller type"),
        ("gates:\n  sa_mppi: {mae_m_max: 1}\n", 5, "gates", "need a `default:` set"),
        ("gates:\n  default: {}\n  mae_m_max: 1\n", 5, "gates", "not both: put mae_m_max under `default:`"),
        ("gates:\n  default: {}\n  sa_mppi:\n    mae_m_max: -1\n", 8, "gates.sa_mppi.mae_m_max", "greater than 0"),
        ("gates:\n  mae_max: 1\n", 6, "gates.mae_max", "unknown field"),  # the flat form: no `default` in the path
    ],
)
def test_bad_gate_sets_are_located(tmp_path: Path, gates: str, line: int, field: str, words: str) -> None:
    f = scenario(tmp_path, gates)
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    msg = info.value.messages[0]
    assert msg.startswith(f"{f}:{line}: {field}:"), msg
    assert words in msg, msg
