from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.core import CTBR, QUAT, RATE, Effect, VehicleParams, Wrench, hover_state, rk4_step
from harness.core.cbuild import NO_COMPILER, c_compiler
from harness.plants.px4_like import Mixer, PX4LikeConfig, PX4LikePlant, _rk4

needs_cc = pytest.mark.skipif(c_compiler() is None, reason="no C compiler on this machine")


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


def _mix_on_arrays(mixer: Mixer, thrust: float, torque: np.ndarray) -> np.ndarray:
    """The mixer's priorities on numpy arrays (the form the float path was written out from)."""
    lo, hi, inv = mixer.t_min, mixer.t_max, mixer.alloc_inv
    rp = inv[:, 1] * torque[0] + inv[:, 2] * torque[1]
    spread = rp.max() - rp.min()
    if spread > hi - lo:
        rp = rp * ((hi - lo) / spread)
    m = inv[:, 0] * thrust + rp
    if m.max() > hi:
        m = m - (m.max() - hi)
    if m.min() < lo:
        m = m + (lo - m.min())
    yaw = inv[:, 3] * torque[2]
    room = np.where(yaw > 0, np.maximum(hi - m, 0.0), np.maximum(m - lo, 0.0))
    scale = min([1.0, *(room[yaw != 0] / np.abs(yaw[yaw != 0]))])
    return np.clip(m + scale * yaw, lo, hi)


def test_the_float_paths_are_their_array_forms_bit_for_bit(params: VehicleParams) -> None:
    """The plant's 1 kHz path is written out on floats (mixer, rate PID, motors): each equals its
    numpy form to the last bit, saturated or not."""
    from harness.plants.px4_like import RateController, RateGains, _motors

    mixer = Mixer(params)
    rng = np.random.default_rng(3)
    saturated = 0
    for _ in range(3000):
        thrust = rng.uniform(-5.0, 45.0)
        torque = rng.normal(0.0, [0.6, 0.6, 0.3]) * rng.choice([0.01, 1.0, 5.0])
        got = mixer.mix(thrust, torque)
        want = _mix_on_arrays(mixer, thrust, torque)
        assert np.array_equal(got, want), (thrust, torque)
        saturated += bool(np.any(got == mixer.t_min) or np.any(got == mixer.t_max))
    assert saturated > 500  # the desaturation branches were taken
    alpha = 0.03
    cmd = rng.uniform(0.0, 1.0, 4)
    for _ in range(500):
        sp = rng.uniform(-2.0, 12.0, 4)
        new, thrusts = _motors(cmd.tolist(), sp.tolist(), alpha, (*params.thrust_map, params.motor_thrust_min_n,
                                                                   params.motor_thrust_max_n))  # fmt: skip
        want = cmd + alpha * (params.command_from_thrust(sp) - cmd)
        assert np.array_equal(new, want) and np.array_equal(thrusts, params.thrust_from_command(want))
        cmd = want
    gains = RateGains()
    ctrl = RateController(gains, params)
    integral, prev, dt = np.zeros(3), None, 1e-3
    for _ in range(500):
        sp, w = rng.normal(0.0, 3.0, 3), rng.normal(0.0, 3.0, 3)
        got3 = ctrl.update(sp, w, dt)
        err = sp - w
        rate_dot = np.zeros(3) if prev is None else (w - prev) / dt
        integral = np.clip(integral + np.asarray(gains.i) * err * dt, -np.asarray(gains.i_limit), gains.i_limit)
        want3 = params.inertia_kgm2 * (np.asarray(gains.p) * err + integral - np.asarray(gains.d) * rate_dot
                                        + np.asarray(gains.ff) * sp)  # fmt: skip
        assert np.array_equal(got3, want3)
        prev = w


def _random_state(rng: np.random.Generator) -> np.ndarray:
    x = hover_state(rng.normal(0.0, 1.0, 3))
    x[3:6] = rng.normal(0.0, 2.0, 3)
    q = rng.normal(0.0, 1.0, 4)
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rng.normal(0.0, 3.0, 3)
    return x


def test_the_float_rk4_is_the_core_models(params: VehicleParams) -> None:
    """The plant integrates harness.core's dynamics written out on floats: the same operations,
    but for the quaternion's norm: the plant sums its squares in a fixed order, the core's
    np.linalg.norm takes BLAS's dot, whose kernel depends on the CPU (an AVX-512 one with fused
    multiply-adds sums otherwise). One ulp apart in the norm's square is at most a few in the
    normalized quaternion (2 measured on such a CPU, 2026-12-21); everything else within one."""
    plant = PX4LikePlant(params, PX4LikeConfig(compiled=False))
    rng = np.random.default_rng(5)
    for _ in range(2000):
        x = _random_state(rng)
        thrust, tau = rng.uniform(0.0, 30.0), rng.normal(0.0, 0.2, 3)
        f, td, air = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.05, 3), rng.normal(0.0, 3.0, 3)
        want = rk4_step(x, 1e-3, thrust, tau, params, f, td, air)
        got = np.array(
            _rk4(x.tolist(), 1e-3, thrust, *tau.tolist(), plant._model, f.tolist(), td.tolist(), air.tolist())
        )
        np.testing.assert_array_max_ulp(np.delete(got, QUAT), np.delete(want, QUAT), maxulp=1)
        np.testing.assert_array_max_ulp(got[QUAT], want[QUAT], maxulp=4)


def _random_walk(plant_a: PX4LikePlant, plant_b: PX4LikePlant, params: VehicleParams, seed: int) -> int:
    """Both plants through the same random commands and effects; the steps taken."""
    rng = np.random.default_rng(seed)
    steps = 0
    for _ in range(12):
        x0 = _random_state(rng)
        plant_a.reset(x0)
        plant_b.reset(x0)
        for _ in range(250):
            thrust = rng.uniform(-5.0, 45.0)
            body = rng.normal(0.0, 1.0, 3) * rng.choice([0.1, 3.0, 20.0])
            cmd = CTBR(thrust, body) if rng.random() < 0.7 else Wrench(thrust, 0.05 * body)
            effect = Effect(rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.05, 3), rng.normal(0.0, 4.0, 3))
            dt = 1e-3 if rng.random() < 0.9 else 2e-3  # the motor lag's alpha changes with dt
            plant_a.step(dt, cmd, effect)
            plant_b.step(dt, cmd, effect)
            steps += 1
            assert np.array_equal(plant_a.state, plant_b.state), steps
            assert np.array_equal(plant_a.motor_thrusts_n, plant_b.motor_thrusts_n), steps
    return steps


@needs_cc
def test_the_c_step_is_the_python_step_bit_for_bit(
    params: VehicleParams, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Saturated and not, CTBR and wrench commands, resets, a dt that changes: every state and
    every motor thrust the same to the last bit."""
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(tmp_path))
    c, py = PX4LikePlant(params), PX4LikePlant(params, PX4LikeConfig(compiled=False))
    assert c.info()["step"] == "c" and py.info()["step"] == "python (compiled: false)"
    assert len(list((tmp_path / "plants").glob("px4_like_step_*.so"))) == 1
    assert _random_walk(c, py, params, seed=11) == 3000


def test_without_a_compiler_the_plant_steps_in_python_and_says_why(
    params: VehicleParams, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SAMPI_CACHE_DIR", str(tmp_path))
    compiled = PX4LikePlant(params)  # where this machine has a compiler, the C step to compare with
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    plant = PX4LikePlant(params)
    assert plant.info()["step"] == f"python ({NO_COMPILER})"
    if compiled.info()["step"] == "c":
        assert _random_walk(plant, compiled, params, seed=2) == 3000


def test_the_written_out_clip_min_and_max_are_the_builtins_nan_included() -> None:
    from harness.plants.px4_like import _clip, _max4, _min4

    nan, inf = float("nan"), float("inf")
    values = [nan, -inf, -1.0, -0.0, 0.0, 0.5, 1.0, 2.0, inf]
    for x in values:
        for lo, hi in ((0.0, 1.0), (-1.0, 1.0), (-0.0, 0.0)):
            want = min(max(x, lo), hi)
            got = _clip(x, lo, hi)
            assert repr(got) == repr(want), (x, lo, hi)  # repr: NaN and the sign of zero too
    rng = np.random.default_rng(4)
    for _ in range(3000):
        four = [float(v) for v in rng.choice(values, 4)]
        assert repr(_max4(*four)) == repr(max(four)) and repr(_min4(*four)) == repr(min(four)), four
