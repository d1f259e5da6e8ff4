"""The jsbsim plant: its frames (NED/FRD inside, ENU/FLU out), the aircraft file checks, the mismatch
written into the aircraft, wind through JSBSim's atmosphere and its seeded turbulence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.core import CTBR, Effect, VehicleParams, hover_state, quat_from_rot, quat_to_rot
from harness.plants import Mismatch, PlantBuildError, plant_params

pytest.importorskip("jsbsim")

from harness.plants.base import model_file
from harness.plants.jsbsim_plant import JSBSimConfig, JSBSimPlant


def _plant(vehicle: VehicleParams, **cfg: object) -> JSBSimPlant:
    return JSBSimPlant(vehicle, JSBSimConfig.model_validate({"type": "jsbsim", **cfg}))


def test_a_state_survives_the_frame_conversions(params: VehicleParams) -> None:
    """reset(x) then state == x for a tilted, yawed, moving, rotating state: ENU/FLU -> JSBSim's
    NED/FRD initial conditions -> back. A swapped axis or sign anywhere breaks it."""
    plant = _plant(params)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = hover_state(rng.uniform(-2, 2, 3) + np.array([0, 0, 3.0]))
        axis = rng.normal(size=3)
        angle = rng.uniform(0.1, 1.2)
        k = axis / np.linalg.norm(axis)
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        x[6:10] = quat_from_rot(np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx)
        x[3:6] = rng.uniform(-2, 2, 3)
        x[10:13] = rng.uniform(-1, 1, 3)
        plant.reset(x)
        y = plant.state
        assert np.allclose(y[0:6], x[0:6], atol=1e-6)
        assert np.allclose(quat_to_rot(y[6:10]), quat_to_rot(x[6:10]), atol=1e-9)
        assert np.allclose(y[10:13], x[10:13], atol=1e-9)


def test_a_roll_rate_command_rolls_right_wing_down_in_enu(params: VehicleParams) -> None:
    """A positive FLU roll rate (x forward) tilts the thrust towards -y (ENU): the vehicle moves to -y."""
    plant = _plant(params)
    plant.reset(hover_state(np.array([0.0, 0.0, 2.0])))
    for _ in range(150):
        plant.step(1e-3, CTBR(params.hover_thrust_n, np.array([1.0, 0.0, 0.0])), Effect())
    for _ in range(300):
        plant.step(1e-3, CTBR(params.hover_thrust_n, np.zeros(3)), Effect())
    assert plant.state[10] == pytest.approx(0.0, abs=0.2)
    assert plant.state[4] < -0.05 and abs(plant.state[3]) < 0.02


def test_wind_is_air_and_acts_through_the_body_drag(params: VehicleParams) -> None:
    """A 3 m/s wind accelerates the vehicle by D v_wind / m (Table I's drag). JSBSim integrates at
    the start of each run() with the forces of the one before: the wind acts from the second step
    (and Adams-Bashforth 2 starts up over it)."""
    plant = _plant(params)
    plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
    vel = []
    for _ in range(4):
        plant.step(1e-3, CTBR(params.hover_thrust_n, np.zeros(3)), Effect(air_vel_w_mps=np.array([3.0, -1.0, 0.0])))
        vel.append(plant.state[3:6])
    assert np.allclose(vel[0], 0.0, atol=1e-8)  # the one-step delay
    acc = (vel[3] - vel[2]) / 1e-3
    assert acc[:2] == pytest.approx(np.array([0.3, -0.1]) / params.mass_kg, rel=0.02)


def test_the_mismatch_is_written_into_the_aircraft(params: VehicleParams) -> None:
    m = Mismatch(mass=1.12, inertia=1.5)
    plant = JSBSimPlant(plant_params(params, m), JSBSimConfig(mismatch=m))
    plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
    slug_kg = 14.59390294
    assert plant.fdm["inertia/mass-slugs"] * slug_kg == pytest.approx(1.12 * params.mass_kg, rel=1e-6)
    ixx = plant.fdm["inertia/ixx-slugs_ft2"] * slug_kg * 0.3048**2
    assert ixx == pytest.approx(1.5 * params.inertia_kgm2[0], rel=1e-3)  # JSBSim's unit conversion
    assert plant.info()["written_to_aircraft"]["mass_kg"] == pytest.approx(1.12 * params.mass_kg)  # type: ignore[index]


def _turb_run(params: VehicleParams, seed: int | None) -> np.ndarray:
    cfg = {} if seed is None else {"turbulence": {"model": "tustin", "severity": "light", "seed": seed}}
    plant = _plant(params, **cfg)
    plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
    for _ in range(500):
        plant.step(1e-3, CTBR(params.hover_thrust_n, np.zeros(3)), Effect(air_vel_w_mps=np.array([3.0, 0.0, 0.0])))
    return plant.state


def test_jsbsim_turbulence_is_seeded(params: VehicleParams) -> None:
    a, b, c, still = (_turb_run(params, s) for s in (4, 4, 5, None))
    assert np.array_equal(a, b)
    assert not np.allclose(a[:6], c[:6], atol=1e-4)
    assert not np.allclose(a[:6], still[:6], atol=1e-4)


def _write(tmp_path: Path, text: str) -> str:
    f = tmp_path / "quad.xml"
    f.write_text(text)
    return str(f)


def test_a_malformed_aircraft_file_is_named_with_its_line(params: VehicleParams, tmp_path: Path) -> None:
    f = _write(tmp_path, "<fdm_config name='q'>\n  <metrics>\n</fdm_config>\n")
    with pytest.raises(PlantBuildError, match=r"quad.xml:3: plant.aircraft: not well-formed XML"):
        _plant(params, aircraft=f)


def test_an_aircraft_without_its_rotors_is_refused_naming_them(params: VehicleParams, tmp_path: Path) -> None:
    text = model_file("table1_quad", "jsbsim", ".xml").read_text()
    f = _write(tmp_path, text.replace('name="rotor3"', 'name="rotorX"'))
    with pytest.raises(PlantBuildError, match=r"lacks external_reactions/force\[@name='rotor3'\]"):
        _plant(params, aircraft=f)


def test_a_file_jsbsim_refuses_is_named(params: VehicleParams, tmp_path: Path) -> None:
    text = model_file("table1_quad", "jsbsim", ".xml").read_text()
    f = _write(tmp_path, text.replace("<metrics>", "<metricz>").replace("</metrics>", "</metricz>"))
    with pytest.raises(PlantBuildError, match="JSBSim refused the aircraft"):
        _plant(params, aircraft=f)


def test_turbulence_needs_a_severity_or_a_wind_speed() -> None:
    with pytest.raises(ValueError, match="severity"):
        JSBSimConfig.model_validate({"type": "jsbsim", "turbulence": {"model": "milspec"}})
