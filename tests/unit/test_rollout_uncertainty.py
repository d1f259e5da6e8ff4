"""The nested rollouts' variance S end to end (the engine's own step and buffers) against what the
model predicts for it, on hover states: the additive force disturbance w (Sigma_w in acceleration
units, drawn once for every sample: common random numbers) against 4 e^T Q Sigma_delta Q e +
2 tr((Q Sigma)^2); the model uncertainty that makes S depend on the control (a thrust gain, a mass
factor: two samples of the same tracking error and different thrust get different S, where the
additive w gives them the same); the input delay around the last command; and the rate-tracking
disturbance's attitude spread at 1 s. Each prediction is derived from the discrete model
(mppi_kernels.step_model: v_{i+1} = v_i + h (a_i - (d / m) v_i), p by the trapezoid rule), not fit;
each band from the sampling error of L rollouts."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from controller.mppi import SAMPPIConfig, build_engine  # noqa: E402
from controller.mppi_engine import MPPIEngine  # noqa: E402
from harness.core import VehicleParams, hover_state  # noqa: E402

CUDA = pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device")
DEVICES = ["cpu", pytest.param("cuda:0", marks=CUDA)]
L = 1000  # nested rollouts: the sample variance of a Gaussian J is off by sqrt(2 / L) = 4.5 % (one std)
NO_W = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
# the cost on the position alone (the velocity, rate and input terms off; the attitude stays level)
POSITION_COST = {"q_vel": (0.0, 0.0, 0.0), "q_rate": (0.0, 0.0, 0.0), "r": (0.0, 0.0, 0.0, 0.0)}


def _pva(p0: np.ndarray, n: int, dt: float, acc_z: float = 0.0) -> np.ndarray:
    """Reference rows at t = 0, dt, ..., (n - 1) dt from p0 at rest, accelerating acc_z upwards."""
    t = np.arange(n) * dt
    pos = np.tile(p0, (n, 1))
    pos[:, 2] += 0.5 * acc_z * t**2
    vel = np.zeros((n, 3))
    vel[:, 2] = acc_z * t
    return MPPIEngine.pva(pos, vel, np.tile([0.0, 0.0, acc_z], (n, 1)), np.zeros(n))


def _steps_var(e: MPPIEngine, x: np.ndarray, ref: np.ndarray, aux: np.ndarray, steps: int) -> np.ndarray:
    """S of sample 0 (the guided sample: U_aux itself, no noise) over `steps` engine steps from the
    same state (the seed advances a step: fresh draws each)."""
    out = []
    for _ in range(steps):
        e.step(x, ref, np.zeros(6), aux)
        out.append(float(e.var.numpy()[0]))
    return np.asarray(out)


def _impulse_response(n: int, h: float, drag_per_kg: float) -> np.ndarray:
    """A (N, N): the position after horizon step i (row) per unit acceleration held over step j
    (column) in the discrete model (v_{i+1} = v_i + h (a_i - drag_per_kg v_i), p_{i+1} = p_i +
    h / 2 (v_i + v_{i+1}))."""
    a = np.zeros((n, n))
    for j in range(n):
        p = v = 0.0
        for i in range(n):
            nv = v + h * ((1.0 if i == j else 0.0) - drag_per_kg * v)
            p, v = p + 0.5 * h * (v + nv), nv
            a[i, j] = p
    return a


@pytest.mark.parametrize("device", DEVICES)
def test_the_rollout_variance_is_the_linear_prediction_on_a_hover_state(device: str) -> None:
    """A hover state offset e from a hover reference, the sample's inputs hover, only the force
    part of Sigma_w on: S = 4 e^T Q Sigma_delta Q e + 2 tr((Q Sigma)^2) per axis, Sigma_delta the
    covariance of the cost-weighted displacement sum_i c_i delta_i over the horizon (c_i = 1, the
    last 1 + terminal), delta = A w with A the discrete model's response (drag included) to the
    acceleration w (Sigma_w's units: m/s^2, each horizon step's own draw). Within 10 %: five steps
    of L = 1000 rollouts give a 2 % sampling error (one std); reading Sigma_w in N instead (1 / m =
    1.3 times the std) is off by 68 %, and a w drawn per sample breaks the equal costs below."""
    params = VehicleParams()
    sw = (0.1, 0.0, 0.0, 0.0, 0.05, 0.2)  # [dfz, dtx, dty, dtz, dfx, dfy], (m/s^2)^2
    cfg = SAMPPIConfig(samples=2, rollouts=L, guidance="off", sigma_w=sw, **POSITION_COST)  # type: ignore[arg-type]
    e = build_engine(cfg, params, device, seed=11, control_dt_s=0.01)
    n, dt = cfg.horizon_steps, cfg.horizon_s / cfg.horizon_steps
    p_ref = np.array([0.0, 0.0, 1.0])
    err = np.array([0.1, -0.08, 0.12])  # e, m
    x = hover_state(p_ref + err)
    aux = np.tile([params.hover_thrust_n, 0.0, 0.0, 0.0], (n, 1))
    ref = _pva(p_ref, n + 1, dt)
    var = _steps_var(e, x, ref, aux, 1)
    costs = e.costs.numpy().reshape(2, L)
    # common random numbers: sample 1 (the nominal, hover on the first step) sees every w^l that
    # sample 0 sees, so their L costs are equal, bit for bit
    np.testing.assert_array_equal(costs[0], costs[1])
    assert np.ptp(costs[0]) > 0
    var = np.concatenate([var, _steps_var(e, x, ref, aux, 4)])
    a = _impulse_response(n, dt, params.drag_n_per_mps[0] / params.mass_kg)
    c = np.ones(n)
    c[-1] = 1.0 + cfg.terminal
    b = c @ a  # sum_i c_i A_ij
    sigma2 = np.array([sw[4], sw[5], sw[0]])  # x, y, z
    q = np.asarray(cfg.q_pos)
    sigma_delta = np.diag(sigma2 * (b @ b))
    linear = 4.0 * err @ np.diag(q) @ sigma_delta @ np.diag(q) @ err
    qs = [q[ax] * np.diag(c) @ (sigma2[ax] * a @ a.T) for ax in range(3)]  # Q Sigma of each axis
    quad = sum(2.0 * np.trace(qs_ax @ qs_ax) for qs_ax in qs)
    assert 0.02 < quad / linear < 0.2  # not negligible against the 10 %, not dominant
    np.testing.assert_allclose(var.mean(), linear + quad, rtol=0.10)


def _vertical_cost(accels: np.ndarray, err_z: float, q_z: float, c: np.ndarray, h: float) -> float:
    """J of a level rollout on the position cost alone from a z offset err_z: the discrete model's
    z (no drag) under per-step accelerations accels (N,) beyond the reference's own."""
    p = v = 0.0
    total = 0.0
    for i, acc in enumerate(accels):
        nv = v + h * acc
        p, v = p + 0.5 * h * (v + nv), nv
        total += c[i] * q_z * (err_z + p) ** 2
    return total


def _predicted_var(cost_of: Callable[[float], float], std: float) -> float:
    """Var of cost_of(s) over s ~ N(0, std^2) (Gauss-Hermite quadrature, 60 nodes)."""
    nodes, weights = np.polynomial.hermite_e.hermegauss(60)
    j = np.array([cost_of(std * s) for s in nodes])
    w = weights / weights.sum()
    mean = w @ j
    return float(w @ (j - mean) ** 2)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("channel", ["thrust_gain_std", "mass_std"])
def test_a_thrust_gain_or_mass_factor_makes_s_depend_on_the_control(channel: str, device: str) -> None:
    """Two samples with the same tracking error (a z offset held along the horizon: one hovering
    at hover thrust, one on a reference climbing at 3 m/s^2 with the thrust for it, m (g + 3)) and
    different thrust: with the additive force disturbance they get the same S (it is a quadratic
    form of the tracking error alone); with a thrust gain (the thrust times 1 + g) or a mass
    factor (the mass times 1 + mu) the climbing sample's S is more than (g + 3)^2 / g^2 = 1.7 times
    the hovering one's, each S within 10 % of the model's: Var over the factor's distribution of
    the cost of the rollout whose acceleration is thrust (1 + g) / m - g or thrust / (m (1 + mu)) -
    g (one draw a rollout, held)."""
    params = VehicleParams(drag_n_per_mps=(0.0, 0.0, 0.0))
    std = 0.05
    m, g = params.mass_kg, params.gravity_mps2
    base = {"samples": 2, "rollouts": L, "guidance": "off", "q_pos": (0.0, 0.0, 40.0), **POSITION_COST}
    n, dt = 10, 0.1
    c = np.ones(n)
    c[-1] = 1.0 + SAMPPIConfig().terminal
    err_z = 0.2
    p0 = np.array([0.0, 0.0, 1.0])
    results: dict[str, dict[float, float]] = {}
    settings = {"additive": {"sigma_w": (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)}, channel: {"sigma_w": NO_W, channel: std}}
    for name, over in settings.items():
        results[name] = {}
        for acc in (0.0, 3.0):
            cfg = SAMPPIConfig.model_validate({**base, **over})
            e = build_engine(cfg, params, device, seed=21, control_dt_s=0.01)
            x = hover_state(p0 + np.array([0.0, 0.0, err_z]))
            thrust = m * (g + acc)
            aux = np.tile([thrust, 0.0, 0.0, 0.0], (n, 1))
            results[name][acc] = float(_steps_var(e, x, _pva(p0, n + 1, dt, acc), aux, 3).mean())
    additive = results["additive"]
    np.testing.assert_allclose(additive[3.0], additive[0.0], rtol=1e-3)  # the same S, whatever the thrust
    got = results[channel]
    want: dict[float, float] = {}
    for acc, s in got.items():
        thrust = m * (g + acc)

        def cost(f: float, thrust: float = thrust) -> float:
            # the acceleration beyond the reference's, held along the horizon
            extra = thrust * f / m if channel == "thrust_gain_std" else thrust / (m * (1.0 + f)) - thrust / m
            return _vertical_cost(np.full(n, extra), err_z, 40.0, c, dt)

        want[acc] = _predicted_var(cost, std)
        np.testing.assert_allclose(s, want[acc], rtol=0.10, err_msg=f"acc {acc}")
    # the same draws in both: the ratio is the model's closer than either S (its linear part alone
    # would be ((g + 3) / g)^2 = 1.7; the quadratic part grows as the thrust's fourth power)
    assert got[3.0] / got[0.0] == pytest.approx(want[3.0] / want[0.0], rel=0.05)
    assert got[3.0] / got[0.0] > ((g + 3.0) / g) ** 2


@pytest.mark.parametrize("device", DEVICES)
def test_the_input_delay_blends_the_last_command_into_the_first_step(device: str) -> None:
    """delay_std_s: a hover state and a sample that steps the thrust up by 1 N from the last
    command (hover: the engine was just reset): a rollout of delay d gets the thrust u_0 + (d /
    dt)(u_{-1} - u_0) over the first horizon step and u_0 after it (the later steps' inputs are
    equal), so S is Var over d ~ N(0, std^2) of the cost of that rollout, within 10 %. A delay read
    in horizon steps instead of seconds, or the blend at every step, is off by far more."""
    params = VehicleParams(drag_n_per_mps=(0.0, 0.0, 0.0))
    std_s = 0.02
    base = {"samples": 2, "rollouts": L, "guidance": "off", "q_pos": (0.0, 0.0, 40.0), **POSITION_COST}
    cfg = SAMPPIConfig.model_validate({**base, "sigma_w": NO_W, "delay_std_s": std_s})
    n, dt = cfg.horizon_steps, cfg.horizon_s / cfg.horizon_steps
    m = params.mass_kg
    c = np.ones(n)
    c[-1] = 1.0 + cfg.terminal
    p0 = np.array([0.0, 0.0, 1.0])
    step_n = 1.0
    aux = np.tile([params.hover_thrust_n + step_n, 0.0, 0.0, 0.0], (n, 1))
    var = []
    for seed in (31, 32, 33):  # a fresh engine each (u_{-1} = hover after its reset)
        e = build_engine(cfg, params, device, seed=seed, control_dt_s=0.01)
        var.append(_steps_var(e, hover_state(p0), _pva(p0, n + 1, dt), aux, 1)[0])

    def cost(d_s: float) -> float:
        acc = np.full(n, step_n / m)
        acc[0] = (step_n + np.clip(d_s / dt, -1.0, 1.0) * (0.0 - step_n)) / m
        return _vertical_cost(acc, 0.0, 40.0, c, dt)

    np.testing.assert_allclose(np.mean(var), _predicted_var(cost, std_s), rtol=0.10)


def _roll_response(rate_gain: float, n: int, h: float) -> float:
    """The angle after n model steps of h per unit rate disturbance held from rest (step_model:
    omega_{i+1} = b + exp(-K h)(omega_i - b), the attitude turned by 2 atan(h / 4 (omega_i +
    omega_{i+1})) about the same axis), for a small b (the linear response)."""
    b = 1e-6
    w = angle = 0.0
    decay = np.exp(-rate_gain * h)
    for _ in range(n):
        nw = b + decay * (w - b)
        angle += 2.0 * np.arctan(0.25 * h * (w + nw))
        w = nw
    return angle / b


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_rate_disturbance_gives_the_documented_attitude_spread_at_1_s(axis: int, device: str) -> None:
    """rate_w_std_radps = 0.08 rad/s on one axis (held): the std over L hover rollouts of the
    angle turned about it at 1 s is c 0.08, c the discrete rate loop's response (0.94 for roll and
    pitch: 4.3 deg, inside the 3-6 deg the nested rollouts should spread; yaw's K_w = 10 gives
    less), within 4 sampling stds (4 / sqrt(2 L) = 9 %). The angle is read from the engine's own
    costs: one horizon step of 1 s in ten substeps (the default horizon's model steps, h = 0.1 s),
    the attitude cost and the other axes' rates' (which stay 0: a rotation about one axis has no
    gyroscopic term), J = 1 - <q, q_ref>^2 = sin^2(angle / 2)."""
    params = VehicleParams()
    std = 0.08
    rate = [0.0, 0.0, 0.0]
    rate[axis] = std
    others = tuple(0.0 if a == axis else 1.0 for a in range(3))  # rates on the other axes (none) cost
    over = {**POSITION_COST, "q_rate": others}
    cfg = SAMPPIConfig(samples=2, rollouts=L, guidance="off", horizon_steps=1, horizon_s=1.0, substeps=10,
                       sigma_w=NO_W, q_pos=(0.0, 0.0, 0.0), q_att=1.0, terminal=0.0, rate_w_std_radps=tuple(rate),
                       **over)  # type: ignore[arg-type]  # fmt: skip
    e = build_engine(cfg, params, device, seed=5, control_dt_s=0.01)
    p0 = np.array([0.0, 0.0, 1.0])
    aux = np.array([[params.hover_thrust_n, 0.0, 0.0, 0.0]])
    e.step(hover_state(p0), _pva(p0, 2, 1.0), np.zeros(6), aux)
    j = e.costs.numpy().reshape(2, L)[0].astype(float)
    angle = 2.0 * np.arcsin(np.sqrt(np.clip(j, 0.0, 1.0)))
    gain = cfg.rate_gain[axis]
    want = _roll_response(gain, 10, 0.1) * std
    if axis < 2:
        assert 3.0 < np.degrees(want) < 6.0  # the documented value's spread
    np.testing.assert_allclose(np.sqrt(np.mean(angle**2)), want, rtol=4.0 / np.sqrt(2 * L))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("process", ["held", "walk"])
def test_the_draws_are_held_or_walk_to_the_stated_std_at_the_horizons_end(process: str, device: str) -> None:
    """The engine's draws of the model uncertainty (w_k: the thrust gain 1 + g, the inverse-mass
    factor 1 / (1 + mu), the delay in horizon steps; w_r: the rate disturbance), one row a rollout:
    held, every horizon step's equal to the first and of the stated std; a walk, from 0 with std
    std sqrt((i + 1) / N) at step i, the stated one at the last. Within 4 sampling stds of an std
    (4 / sqrt(2 L))."""
    cfg = SAMPPIConfig(samples=2, rollouts=L, guidance="off", thrust_gain_std=0.05, mass_std=0.04,
                       rate_w_std_radps=(0.1, 0.02, 0.03), delay_std_s=0.02, uncertainty_process=process)  # type: ignore[arg-type]  # fmt: skip
    e = build_engine(cfg, VehicleParams(), device, seed=8, control_dt_s=0.01)
    n, dt = cfg.horizon_steps, cfg.horizon_s / cfg.horizon_steps
    p0 = np.array([0.0, 0.0, 1.0])
    e.step(hover_state(p0), _pva(p0, n + 1, dt), np.zeros(6), None)
    w_k, w_r = e.w_k.numpy().astype(float), e.w_r.numpy().astype(float)
    assert w_k.shape == w_r.shape == (L, n, 3)
    z = np.concatenate([w_k[..., 0:1] - 1.0, 1.0 / w_k[..., 1:2] - 1.0, w_k[..., 2:3], w_r], axis=2)
    stds = np.array([0.05, 0.04, 0.02 / dt, 0.1, 0.02, 0.03])
    if process == "held":
        np.testing.assert_array_equal(z, np.repeat(z[:, :1], n, axis=1))
        profile = np.ones(n)
    else:
        assert np.all(np.ptp(z, axis=1) > 0)
        profile = np.sqrt(np.arange(1, n + 1) / n)
    got = np.sqrt(np.mean(z**2, axis=0))  # (N, 6): around 0
    np.testing.assert_allclose(got, profile[:, None] * stds, rtol=4.0 / np.sqrt(2 * L))
