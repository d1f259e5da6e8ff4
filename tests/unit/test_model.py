from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.core import (
    NX,
    POS,
    QUAT,
    RATE,
    VEL,
    VehicleParams,
    allocation_matrix,
    dynamics,
    hover_state,
    quat_from_rot,
    quat_to_rot,
    rk4_step,
)


def test_table1_fixture_matches_the_paper(params: VehicleParams) -> None:
    assert params.mass_kg == 0.772
    assert params.inertia_kgm2 == (2.5e-3, 2.1e-3, 4.3e-3)
    assert params.drag_n_per_mps == (0.1, 0.1, 0.1)
    assert params.motor_tau_s == 0.033
    assert params.arm_length_m == 0.08
    assert params.torque_constant_m == 0.016
    assert params.thrust_map == (1e-6, 8.0, 0.0)
    assert (params.motor_thrust_min_n, params.motor_thrust_max_n) == (0.0, 8.0)


def test_free_fall_follows_gravity() -> None:
    p = VehicleParams(drag_n_per_mps=(0.0, 0.0, 0.0))
    x = hover_state(np.array([0.0, 0.0, 10.0]))
    dt, t_end = 0.001, 1.0
    for _ in range(int(t_end / dt)):
        x = rk4_step(x, dt, 0.0, np.zeros(3), p)
    assert np.isclose(x[2], 10.0 - 0.5 * p.gravity_mps2 * t_end**2, atol=1e-9)
    assert np.isclose(x[5], -p.gravity_mps2 * t_end, atol=1e-9)


def test_drag_slows_a_falling_body(params: VehicleParams) -> None:
    x = hover_state(np.zeros(3))
    x[VEL] = [0.0, 0.0, -2.0]
    d = dynamics(x, 0.0, np.zeros(3), params)
    assert np.isclose(d[5], -params.gravity_mps2 + 0.1 * 2.0 / params.mass_kg)


def test_hover_thrust_is_an_equilibrium(params: VehicleParams) -> None:
    x = hover_state(np.array([1.0, 2.0, 3.0]), yaw_rad=0.7)
    d = dynamics(x, params.hover_thrust_n, np.zeros(3), params)
    assert np.allclose(d, 0.0, atol=1e-12)


def test_torque_gives_angular_acceleration_through_inertia(params: VehicleParams) -> None:
    x = hover_state(np.zeros(3))
    tau = np.array([1e-3, -2e-3, 5e-4])
    d = dynamics(x, params.hover_thrust_n, tau, params)
    assert np.allclose(d[RATE], tau / params.inertia)


def test_body_force_disturbance_is_rotated_to_world(params: VehicleParams) -> None:
    x = hover_state(np.zeros(3), yaw_rad=np.pi / 2)  # body x points along world y
    d = dynamics(x, params.hover_thrust_n, np.zeros(3), params, force_dist_b_n=np.array([0.772, 0.0, 0.0]))
    assert np.allclose(d[VEL], [0.0, 1.0, 0.0], atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-6.0, 6.0), min_size=3, max_size=3))
def test_torque_free_rotation_keeps_energy_and_world_angular_momentum(rates: list[float]) -> None:
    """With no torque, 1/2 w^T J w and the world-frame angular momentum R(q) J w are invariants of
    Euler's equations: a wrong gyroscopic term (w x J w), a wrong quaternion kinematics or a wrong
    R(q) breaks one of them. (The renormalized quaternion's unit norm guards nothing.)"""
    p = VehicleParams()
    x = hover_state(np.zeros(3))
    x[RATE] = rates
    j = p.inertia

    def invariants(s: np.ndarray) -> tuple[float, np.ndarray]:
        w = s[RATE]
        return 0.5 * float(w @ (j * w)), quat_to_rot(s[QUAT]) @ (j * w)

    e0, h0 = invariants(x)
    for _ in range(300):
        x = rk4_step(x, 0.001, p.hover_thrust_n, np.zeros(3), p)
    e1, h1 = invariants(x)
    assert abs(e1 - e0) <= 1e-6 * max(e0, 1e-9)
    assert np.allclose(h1, h0, atol=1e-7 * max(1.0, float(np.linalg.norm(h0))))
    assert x.shape == (NX,)


def test_rk4_matches_constant_rate_rotation(params: VehicleParams) -> None:
    x = hover_state(np.zeros(3))
    x[RATE] = [0.0, 0.0, 1.0]
    for _ in range(1000):
        x = rk4_step(x, 0.001, params.hover_thrust_n, np.zeros(3), params)
    assert np.allclose(x[QUAT], [np.cos(0.5), 0, 0, np.sin(0.5)], atol=1e-9)
    assert np.allclose(x[POS], 0.0, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_quaternion_rotation_round_trip(q: list[float]) -> None:
    qa = np.asarray(q) / np.linalg.norm(q)
    qa = qa if qa[0] >= 0 else -qa
    r = quat_to_rot(qa)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.allclose(quat_from_rot(r), qa, atol=1e-9) or np.isclose(abs(qa[0]), 0.0, atol=1e-9)


def test_allocation_quad_x_signs(params: VehicleParams) -> None:
    a = allocation_matrix(params)
    hover = a @ np.full(4, 2.0)
    assert np.allclose(hover, [8.0, 0.0, 0.0, 0.0])
    # more thrust on the left motors (2 rear-left, 3 front-left) rolls right-side down: +tau_x
    assert (a @ np.array([0.0, 1.0, 1.0, 0.0]))[1] > 0
    # more thrust on the front motors (1, 3) pitches nose up in FLU: -tau_y
    assert (a @ np.array([1.0, 0.0, 1.0, 0.0]))[2] < 0
    # CCW rotors (1, 2) yaw the body clockwise: -tau_z
    assert (a @ np.array([1.0, 1.0, 0.0, 0.0]))[3] < 0


@given(st.floats(0.0, 8.0))
def test_thrust_map_inverts(thrust: float) -> None:
    p = VehicleParams()
    assert np.isclose(p.thrust_from_command(p.command_from_thrust(thrust)), thrust, atol=1e-9)
