"""The rotorpy plant: RotorPy's parameters from the vehicle, its derivative, the mismatch, bad params."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.core import CTBR, Effect, VehicleParams, allocation_matrix, hover_state
from harness.plants import Mismatch, PlantBuildError, plant_params

pytest.importorskip("rotorpy")

from harness.plants.rotorpy_plant import RotorPyConfig, RotorPyPlant


def _plant(vehicle: VehicleParams, **cfg: object) -> RotorPyPlant:
    return RotorPyPlant(vehicle, RotorPyConfig.model_validate({"type": "rotorpy", **cfg}))


def test_rotor_geometry_and_spin_give_the_core_allocation(params: VehicleParams) -> None:
    """RotorPy's own allocation (rotor positions, directions, k_m / k_eta) is the core's quad-X
    matrix: a swapped rotor or an inverted spin would break it."""
    plant = _plant(params)
    assert np.allclose(plant.vehicle.f_to_TM, allocation_matrix(params), atol=1e-12)


def test_the_thrust_coefficient_maps_max_thrust_to_max_rotor_speed(params: VehicleParams) -> None:
    plant = _plant(params)
    assert plant.k_eta * plant.w_max**2 == pytest.approx(params.motor_thrust_max_n)
    assert 4 * plant.k_eta * plant.w_hover**2 == pytest.approx(params.hover_thrust_n)


def test_the_derivative_is_rotorpys(params: VehicleParams) -> None:
    """RotorPyPlant.derivative (rigid body written out) equals RotorPy's _s_dot_fn on random states."""
    plant = _plant(params)
    rng = np.random.default_rng(3)
    for _ in range(50):
        s = rng.normal(size=20)
        s[16:20] = rng.uniform(0.0, 2500.0, 4)
        w_cmd = rng.uniform(0.0, 2500.0, 4)
        assert np.allclose(plant.derivative(s, w_cmd), plant.vehicle._s_dot_fn(0.0, s, w_cmd), rtol=1e-10, atol=1e-9)


def test_rotor_drag_at_hover_is_table1s_linear_drag(params: VehicleParams) -> None:
    """With `aero: rotor_drag` the four rotors' H-force at hover speed is -D v_rel (Table I)."""
    plant = _plant(params, aero="rotor_drag")
    v = plant.vehicle
    f_b, _ = v.compute_body_wrench(np.zeros(3), np.full(4, plant.w_hover), np.array([-3.0, 1.0, 0.5]))
    assert f_b[:2] == pytest.approx([0.3, -0.1], rel=1e-9)
    assert f_b[2] == pytest.approx(params.hover_thrust_n - 0.05, rel=1e-9)


def test_full_aero_adds_parasitic_drag_and_translational_lift(params: VehicleParams) -> None:
    full, lin = _plant(params), _plant(params, aero="rotor_drag")
    w = np.full(4, full.w_hover)
    air = np.array([-3.0, 0.0, 0.0])
    f_full, _ = full.vehicle.compute_body_wrench(np.zeros(3), w, air)
    f_lin, _ = lin.vehicle.compute_body_wrench(np.zeros(3), w, air)
    assert f_full[0] - f_lin[0] == pytest.approx(0.005 * 9.0)  # c_Dx |v| v
    assert f_full[2] - f_lin[2] == pytest.approx(4 * 5.2e-3 * 9.0)  # 4 k_h v^2


def test_wind_is_air_the_plant_drifts_downwind(params: VehicleParams) -> None:
    plant = _plant(params)
    plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
    for _ in range(200):
        plant.step(1e-3, CTBR(params.hover_thrust_n, np.zeros(3)), Effect(air_vel_w_mps=np.array([0.0, 3.0, 0.0])))
    assert plant.state[4] > 0.05 and abs(plant.state[3]) < 0.01


def test_the_mismatch_reaches_rotorpy(params: VehicleParams) -> None:
    m = Mismatch(mass=1.12, inertia=1.2, drag=2.0, motor_tau=1.3, thrust=1.1)
    base, plant = _plant(params), RotorPyPlant(plant_params(params, m), RotorPyConfig(mismatch=m))
    q0, q1 = base.quad_params, plant.quad_params
    assert q1["mass"] == pytest.approx(1.12 * q0["mass"]) and q1["Ixx"] == pytest.approx(1.2 * q0["Ixx"])
    assert q1["tau_m"] == pytest.approx(1.3 * q0["tau_m"]) and q1["k_eta"] == pytest.approx(1.1 * q0["k_eta"])
    assert q1["c_Dx"] == pytest.approx(2.0 * q0["c_Dx"])
    # derived rotor drag: 4 k_d w_hover = the plant's (doubled) drag at its own hover speed
    assert 4 * q1["k_d"] * plant.w_hover == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("line", "needle"),
    [
        ("k_h: -1.0", "k_h"),
        ("rotor_speed_min_radps: 3000.0", "rotor_speed_min_radps (3000.0) must be below rotor_speed_max_radps"),
        ("c_d_n_per_mps2: [0.1, -0.1, 0.0]", "c_d_n_per_mps2"),
        ("k_eta: 1.0e-6", "k_eta: Extra inputs are not permitted"),
    ],
)
def test_non_physical_params_name_the_file_line_and_field(
    params: VehicleParams, tmp_path: Path, line: str, needle: str
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(f"rotor_speed_max_radps: 2500.0\n{line}\n")
    with pytest.raises(PlantBuildError) as e:
        _plant(params, params=str(f))
    assert str(f) in str(e.value) and needle in str(e.value)
    if "below" not in needle:
        assert f"{f}:2:" in str(e.value)  # the line of the offending field


def test_a_vehicle_that_cannot_hover_is_refused(params: VehicleParams) -> None:
    heavy = params.model_copy(update={"mass_kg": 4.0})
    with pytest.raises(PlantBuildError, match="cannot hover"):
        _plant(heavy)
