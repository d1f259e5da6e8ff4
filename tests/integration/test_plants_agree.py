"""The three plants agree where their physics is the same, and differ where it is not.

With the aerodynamic extras off (rotorpy `aero: rotor_drag`: only the rotor drag, tuned to Table
I's linear drag at hover; jsbsim: Table I's linear drag), px4_like, rotorpy and jsbsim fly the
same open-loop command sequences and the same closed-loop px4_pid hover and circle to within the
tolerances below. What remains different is stated physics: RotorPy lags the rotor speed (thrust
~ w^2) where px4_like lags the motor command, and its rotor drag scales with rotor speed and sees
omega x r at the hubs; JSBSim integrates with its own schemes and applies each step's forces one
1 ms step later. With RotorPy's full aerodynamics the differences are measured (README, "Plants").

Tolerances (measured values at the time of writing in brackets):
- open loop, 0.6 s of rate and thrust commands: position 10 mm (rotorpy 4.3, jsbsim 0.8),
  attitude 0.01 rad (rotorpy 0.005, jsbsim 0.0002);
- closed loop, px4_pid, 6 s in a 3 m/s wind, along the whole flight: position 10 mm, attitude
  0.01 rad (hover: rotorpy 0.1 mm / 0.0000 rad, jsbsim 0.1 mm / 0.0001 rad; 1 m circle in 5 s:
  rotorpy 2.4 mm / 0.0017 rad, jsbsim 0.2 mm / 0.0005 rad). With RotorPy's full aerodynamics
  the same flights differ by 33 mm / 0.012 rad (hover) and 64 mm / 0.012 rad (circle).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from harness.core import CTBR, Effect, VehicleParams, Wrench, hover_state, quat_to_rot
from harness.flightlog import FlightLog
from harness.plants import PLANTS, PlantBuildError, make_plant
from harness.runner import run_scenario
from harness.scenario_io import load_scenario

EXTRAS_OFF = {"px4_like": {}, "rotorpy": {"aero": "rotor_drag"}, "jsbsim": {}}


def _angle(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """The rotation angle between two attitudes, rad."""
    r = quat_to_rot(q_a).T @ quat_to_rot(q_b)
    return float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))


def _build(name: str, params: VehicleParams, cfg: dict[str, object]):  # type: ignore[no-untyped-def]
    try:
        return make_plant(PLANTS[name].config.model_validate({"type": name, **cfg}), params)
    except PlantBuildError as e:
        pytest.skip(str(e))


SEQUENCES = {
    "rates_and_thrust": [CTBR(8.0, np.array([1.0, -0.5, 0.8]))] * 300 + [CTBR(7.57, np.zeros(3))] * 300,
    "wrench": [Wrench(7.9, np.array([0.002, -0.001, 0.001]))] * 400,
    "wind_and_force": [CTBR(7.57, np.zeros(3))] * 500,
}
EFFECTS = {
    "rates_and_thrust": Effect(),
    "wrench": Effect(),
    "wind_and_force": Effect(
        force_b_n=np.array([0.3, -0.2, 0.1]), torque_b_nm=np.array([0.001, 0.002, -0.001]),
        air_vel_w_mps=np.array([3.0, -1.0, 0.5]),
    ),
}  # fmt: skip


@pytest.mark.parametrize("plant", ["rotorpy", "jsbsim"])
@pytest.mark.parametrize("seq", sorted(SEQUENCES))
def test_open_loop_sequences_agree_with_the_extras_off(plant: str, seq: str, params: VehicleParams) -> None:
    x0 = hover_state(np.array([0.5, -0.2, 1.0]), 0.3)
    final = {}
    for name in ("px4_like", plant):
        p = _build(name, params, EXTRAS_OFF[name])
        p.reset(x0)
        for cmd in SEQUENCES[seq]:
            p.step(1e-3, cmd, EFFECTS[seq])
        final[name] = p.state
    a, b = final["px4_like"], final[plant]
    assert np.linalg.norm(a[:3] - x0[:3]) > 0.02  # the sequence moves the vehicle: the check is not idle
    assert np.linalg.norm(a[:3] - b[:3]) < 0.010
    assert _angle(a[6:10], b[6:10]) < 0.01


def _fly(tmp_path: Path, plant: dict[str, object], trajectory: dict[str, object], duration_s: float) -> FlightLog:
    scn = {
        "name": "agree", "duration_s": duration_s, "seed": 3, "plant": plant, "trajectory": trajectory,
        "disturbances": [{"type": "wind", "vel_w_mps": [3.0, 0.0, 0.0]}], "controller": {"type": "px4_pid"},
    }  # fmt: skip
    f = tmp_path / f"{plant['type']}.yaml"
    f.write_text(yaml.safe_dump(scn))
    return run_scenario(load_scenario(f))


@pytest.mark.parametrize("plant", ["rotorpy", "jsbsim"])
@pytest.mark.parametrize(
    "trajectory",
    [
        {"type": "hover", "altitude_m": 1.0},
        {"type": "circle", "radius_m": 1.0, "period_s": 5.0, "altitude_m": 1.0, "ramp_s": 1.0},
    ],
    ids=["hover", "circle"],
)
def test_closed_loop_flights_agree_with_the_extras_off(
    plant: str, trajectory: dict[str, object], tmp_path: Path, params: VehicleParams
) -> None:
    _build(plant, params, EXTRAS_OFF[plant])  # skips without the extra
    ref = _fly(tmp_path, {"type": "px4_like"}, trajectory, 6.0)
    log = _fly(tmp_path, {"type": plant, **EXTRAS_OFF[plant]}, trajectory, 6.0)
    assert ref.exit_status.completed and log.exit_status.completed
    assert len(ref.t_s) == len(log.t_s)
    pos_err = np.linalg.norm(ref.pos_w_m - log.pos_w_m, axis=1).max()
    att_err = max(_angle(a, b) for a, b in zip(ref.state[:, 6:10], log.state[:, 6:10], strict=True))
    assert pos_err < 0.01, pos_err
    assert att_err < 0.01, att_err


def test_rotorpys_full_aerodynamics_make_a_measurable_difference(tmp_path: Path, params: VehicleParams) -> None:
    """The extras on: the same circle flown on full RotorPy aerodynamics differs from px4_like by
    more than the agreement tolerance (it is not silently the same model)."""
    _build("rotorpy", params, {})
    traj = {"type": "circle", "radius_m": 1.0, "period_s": 5.0, "altitude_m": 1.0, "ramp_s": 1.0}
    ref = _fly(tmp_path, {"type": "px4_like"}, traj, 6.0)
    log = _fly(tmp_path, {"type": "rotorpy"}, traj, 6.0)
    assert np.linalg.norm(ref.pos_w_m - log.pos_w_m, axis=1).max() > 0.02
