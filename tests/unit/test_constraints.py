"""The scenario's constraints (harness.core.constraints): the violations counted from the true
state of a log with known crossings, the gate on their time, and the scenario checks (a
constraint the reference itself breaks is refused naming it; one it comes within margin_m of is
a warning; a gate on constraints that are not there judges nothing and is refused)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from harness.core import Constraints, ExitStatus
from harness.flightlog import FlightLog
from harness.gates import judge
from harness.metrics import compute_metrics, violation_s, violations
from harness.scenario import Gates
from harness.scenario_io import ScenarioError, load_scenario

DT = 0.01
FLOOR = Constraints(floor_m=0.27, tube_m=0.10, box_m=((-3.0, -3.0, 0.0), (3.0, 3.0, 3.0)))


def _log(pos: list[tuple[float, float, float]], ref: list[tuple[float, float, float]], c: Constraints) -> FlightLog:
    n = len(pos)
    state = np.zeros((n, 13))
    state[:, 6] = 1.0
    state[:, :3] = pos
    return FlightLog(
        scenario="t", controller="c", plant="p", seed=0, control_dt_s=DT, t_s=DT * np.arange(n), state=state,
        ref_pos_w_m=np.asarray(ref, dtype=float), ref_vel_w_mps=np.zeros((n, 3)), thrust_cmd_n=np.full(n, 7.5),
        body_cmd=np.zeros((n, 3)), command_kind="ctbr", motor_thrusts_n=np.ones((n, 4)), step_ms=np.ones(n),
        exit_status=ExitStatus.COMPLETED, exit_t_s=DT * n, constraints=c,
    )  # fmt: skip


def _crossings() -> FlightLog:
    """Ten ticks at the reference (0, 0, 1) but: ticks 2-4 below the floor by 0.01, 0.03, 0.02 m
    (z 0.26, 0.24, 0.25; the reference there is at z 0.3, within the tube), tick 5 exactly on the
    floor (no violation), ticks 7 and 8 beyond the tube by 0.05 and 0.12 m, tick 8 also outside
    the box (x 3.05, y 3.12: a corner, 0.13 m from the box)."""
    pos = [(0.0, 0.0, 1.0)] * 10
    ref = [(0.0, 0.0, 1.0)] * 10
    for k, z in ((2, 0.26), (3, 0.24), (4, 0.25), (5, 0.27)):
        pos[k], ref[k] = (0.0, 0.0, z), (0.0, 0.0, 0.3)
    pos[7] = (0.15, 0.0, 1.0)
    pos[8], ref[8] = (3.05, 3.12, 1.0), (3.05 - 0.22 * 0.6, 3.12 - 0.22 * 0.8, 1.0)  # 0.22 m from the reference
    return _log(pos, ref, FLOOR)


def test_violations_are_counted_from_a_trajectory_with_known_crossings() -> None:
    v = violations(_crossings(), FLOOR)
    assert set(v) == {"floor", "tube", "box"}
    assert v["floor"]["time_s"] == pytest.approx(3 * DT)
    assert v["floor"]["depth_max_m"] == pytest.approx(0.03)
    assert v["floor"]["depth_integral_m_s"] == pytest.approx((0.01 + 0.03 + 0.02) * DT)
    assert v["tube"]["time_s"] == pytest.approx(2 * DT)
    assert v["tube"]["depth_max_m"] == pytest.approx(0.12)
    assert v["tube"]["depth_integral_m_s"] == pytest.approx((0.05 + 0.12) * DT)
    assert v["box"]["time_s"] == pytest.approx(DT)
    assert v["box"]["depth_max_m"] == pytest.approx(0.13)  # hypot(0.05, 0.12): the distance to the box's edge
    assert v["box"]["depth_integral_m_s"] == pytest.approx(0.13 * DT)
    # any constraint: ticks 2, 3, 4, 7, 8 (tick 8 past two counts once)
    assert violation_s(_crossings(), FLOOR) == pytest.approx(5 * DT)


def test_only_the_constraints_given_are_counted() -> None:
    log = _crossings()
    assert violations(log, Constraints()) == {} and violation_s(log, Constraints()) == 0.0
    only_floor = Constraints(floor_m=0.27)
    assert set(violations(log, only_floor)) == {"floor"}
    assert violation_s(log, only_floor) == pytest.approx(3 * DT)


def test_the_metrics_judge_the_logs_constraints_and_the_gate_their_time() -> None:
    m = compute_metrics(_crossings())
    assert m.violations == violations(_crossings(), FLOOR) and m.violation_s == pytest.approx(5 * DT)
    fail = judge(m, Gates(violation_s_max=0.04))
    assert not fail.passed and [g.name for g in fail.gates if not g.passed] == ["violation_s"]
    assert judge(m, Gates(violation_s_max=0.05)).passed
    assert "violation_s" not in [g.name for g in judge(m, Gates()).gates]  # a gate left out is not judged


@pytest.mark.parametrize(
    ("fields", "field"),
    [({"tube_m": 0.02}, "tube_m"), ({"tube_m": 0.1, "margin_m": 0.1}, "tube_m"),
     ({"box_m": ((0, 0, 0), (1, 0.03, 1))}, "box_m"), ({"margin_m": 0.0}, "margin_m")],
)  # fmt: skip
def test_a_barrier_that_would_start_past_its_constraint_is_refused(fields: dict[str, object], field: str) -> None:
    with pytest.raises(ValidationError) as e:
        Constraints.model_validate(fields)
    assert [err["loc"] for err in e.value.errors()] == [(field,)]


def _load(tmp_path: Path, text: str) -> tuple[list[str], tuple[str, ...]]:
    f = tmp_path / "s.yaml"
    f.write_text(text)
    try:
        return [], load_scenario(f).warnings
    except ScenarioError as e:
        return e.messages, ()


HOVER = "name: h\nduration_s: 2\ntrajectory: {type: hover, altitude_m: 0.3}\n"
CIRCLE = "name: c\nduration_s: 8\ntrajectory: {type: circle, radius_m: 1.0}\n"  # x from -1 to 1 at z 1


@pytest.mark.parametrize(
    ("text", "error"),
    [(HOVER + "constraints: {floor_m: 0.3}\n", ":4: constraints.floor_m: at or above the reference's lowest point"),
     (HOVER + "constraints: {floor_m: 0.31, tube_m: 0.1}\n", ":4: constraints.floor_m: "),
     (CIRCLE + "constraints: {box_m: [[-0.9, -3, 0], [3, 3, 3]]}\n", ":4: constraints.box_m: the reference leaves"),
     (CIRCLE + "constraints: {box_m: [[-3, -3, 0], [3, 3, 1.0]]}\n", ":4: constraints.box_m: the reference leaves"),
     (HOVER + "gates: {violation_s_max: 0.1}\n", ":4: gates.violation_s_max: judges nothing"),
     (HOVER + "gates: {default: {mae_m_max: 1}, sa_mppi: {violation_s_max: 0}}\n",
      ":4: gates.sa_mppi.violation_s_max: judges nothing")],
)  # fmt: skip
def test_a_constraint_the_reference_breaks_is_refused_naming_it(tmp_path: Path, text: str, error: str) -> None:
    errors, _ = _load(tmp_path, text)
    assert len(errors) == 1 and error in errors[0], errors


@pytest.mark.parametrize(
    ("text", "warning"),
    [(HOVER + "constraints: {floor_m: 0.29}\n", ":4: constraints.floor_m: within margin_m (0.02 m)"),
     (CIRCLE + "constraints: {box_m: [[-1.01, -3, 0], [3, 3, 3]]}\n", ":4: constraints.box_m: the reference comes "
      "within margin_m")],
)  # fmt: skip
def test_a_reference_within_the_margin_is_a_warning(tmp_path: Path, text: str, warning: str) -> None:
    errors, warnings = _load(tmp_path, text)
    assert errors == [] and len(warnings) == 1 and warning in warnings[0], warnings


def test_constraints_the_reference_keeps_load_with_nothing_to_say(tmp_path: Path) -> None:
    text = CIRCLE + ("constraints: {floor_m: 0.9, tube_m: 0.1, box_m: [[-1.5, -1.5, 0.5], [1.5, 1.5, 1.5]], "
                     "margin_m: 0.03}\ngates: {violation_s_max: 0.0}\n")  # fmt: skip
    assert _load(tmp_path, text) == ([], ())
    c = load_scenario(tmp_path / "s.yaml").scenario.constraints
    assert c.given == ("floor", "tube", "box") and c.margin_m == 0.03
    assert c.box_m == ((-1.5, -1.5, 0.5), (1.5, 1.5, 1.5))
