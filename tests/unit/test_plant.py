from __future__ import annotations

import numpy as np

from harness.core import CTBR, RATE, Effect, VehicleParams, Wrench, hover_state
from harness.plants.px4_like import Mixer, PX4LikePlant


def test_motor_lag_step_response_has_the_table1_time_constant(params: VehicleParams) -> None:
    plant = PX4LikePlant(params)
    plant.reset(hover_state(np.array([0.0, 0.0, 5.0])))
    t0 = plant.motor_thrusts_n[0]
    target = 12.0  # collective; 3 N per motor
    dt = 0.001
    thrusts = []
    for _ in range(200):
        plant.step(dt, Wrench(target, np.zeros(3)), Effect())
        thrusts.append(plant.motor_thrusts_n[0])
    thrusts_arr = np.array(thrusts)
    frac = (thrusts_arr - t0) / (target / 4 - t0)
    i_tau = round(params.motor_tau_s / dt) - 1  # sample at t = tau
    assert abs(frac[i_tau] - (1 - np.exp(-1))) < 0.01
    assert abs(frac[3 * round(params.motor_tau_s / dt) - 1] - (1 - np.exp(-3))) < 0.01
    assert np.all(np.diff(thrusts_arr) >= 0)


def test_rate_loop_tracks_a_roll_rate_step(params: VehicleParams) -> None:
    plant = PX4LikePlant(params)
    plant.reset(hover_state(np.array([0.0, 0.0, 5.0])))
    sp = np.array([2.0, 0.0, 0.0])
    rates = []
    for _ in range(600):
        plant.step(0.001, CTBR(params.hover_thrust_n, sp), Effect())
        rates.append(plant.state[RATE].copy())
    r = np.array(rates)
    assert abs(r[299, 0] - 2.0) < 0.2  # within 10% after 0.3 s
    assert abs(r[-1, 0] - 2.0) < 0.1  # within 5% after 0.6 s
    assert r[:, 0].max() < 2.0 * 1.15  # overshoot below 15%
    assert np.abs(r[:, 1:]).max() < 0.2  # little cross-coupling
    t_90 = np.argmax(r[:, 0] > 1.8) * 0.001
    assert 0.02 < t_90 < 0.2


def test_rate_loop_rejects_a_torque_disturbance(params: VehicleParams) -> None:
    plant = PX4LikePlant(params)
    plant.reset(hover_state(np.array([0.0, 0.0, 5.0])))
    for _ in range(2000):
        plant.step(0.001, CTBR(params.hover_thrust_n, np.zeros(3)), Effect(torque_b_nm=np.array([0.01, 0, 0])))
    assert abs(plant.state[RATE][0]) < 0.03  # the integrator removes the offset (0.01 N m gives 4 rad/s^2)


def test_mixer_reproduces_an_unsaturated_wrench(params: VehicleParams) -> None:
    mixer = Mixer(params)
    wrench = np.array([8.0, 0.02, -0.03, 0.01])
    m = mixer.mix(wrench[0], wrench[1:])
    assert np.allclose(mixer.wrench(m), wrench, atol=1e-12)


def test_mixer_keeps_motors_in_range_and_prioritizes_roll_pitch(params: VehicleParams) -> None:
    mixer = Mixer(params)
    rng = np.random.default_rng(0)
    for _ in range(200):
        thrust = rng.uniform(0, 40)
        torque = rng.normal(0, [0.5, 0.5, 0.2])
        m = mixer.mix(thrust, torque)
        assert m.min() >= 0.0 and m.max() <= 8.0
    # at full collective, a roll command survives (collective gives way) and yaw gives way first
    m = mixer.mix(32.0, np.array([0.1, 0.0, 0.3]))
    w = mixer.wrench(m)
    assert np.isclose(w[1], 0.1, atol=1e-9)
    assert w[0] < 32.0
