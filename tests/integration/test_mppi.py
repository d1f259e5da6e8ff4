"""The Warp MPPI engine on the CPU backend: invariants on small systems, and closed loop."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("warp")

from typer.testing import CliRunner

from cli import app
from controller import mppi_kernels as mk
from controller.l1_observer import L1Config, L1Observer
from controller.mppi import MPPIConfig, SAMPPIConfig, build_engine
from controller.mppi_engine import MPPIEngine
from harness.core import NX, POS, QUAT, RATE, VEL, VehicleParams, hover_state, rk4_step

HOVER = hover_state(np.array([0.0, 0.0, 1.0]))


def _engine(params: VehicleParams, **kw: object) -> MPPIEngine:
    cfg = SAMPPIConfig.model_validate({"samples": 64, "rollouts": 8, **kw})
    return build_engine(cfg, params, "cpu", seed=3, control_dt_s=0.01)


def _ref(offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """A hover reference (N+1, 10) at HOVER + offset for MPPIEngine.step."""
    pos = np.tile(HOVER[POS] + np.asarray(offset_m), (11, 1))
    return MPPIEngine.pva(pos, np.zeros((11, 3)), np.zeros((11, 3)), np.zeros(11))


def test_weights_are_a_distribution_for_any_cost_scale(params: VehicleParams) -> None:
    e = _engine(params, samples=1000, rollouts=1)
    rng = np.random.default_rng(0)
    for scale in (1e-6, 1e-3, 1.0, 1e3, 1e6, 1e12):
        w = e.weights_of(scale * rng.random(e.K))
        assert np.all(np.isfinite(w)) and np.all(w >= 0)
        assert abs(w.sum() - 1.0) < 1e-5
    w = e.weights_of(np.linspace(1.0, 2.0, e.K))
    assert w.argmax() == 0  # the cheapest sample weighs most


def test_stats_kernel_equals_numpy(params: VehicleParams) -> None:
    e = _engine(params, samples=50, rollouts=20, gamma=0.7)
    costs = np.random.default_rng(1).gamma(2.0, 3.0, size=50 * 20)
    mean, var, total = e.stats_of(costs)
    c = costs.reshape(50, 20)
    assert np.allclose(mean, c.mean(1), rtol=1e-5)
    assert np.allclose(var, c.var(1, ddof=1), rtol=1e-4)
    assert np.allclose(total, c.mean(1) + 0.7 * c.var(1, ddof=1), rtol=1e-4)


def test_sensitivity_prefers_the_low_variance_candidate(params: VehicleParams) -> None:
    """Two candidates with the same mean cost over L = 20 rollouts; one varies more."""
    rng = np.random.default_rng(2)
    base = rng.normal(0.0, 1.0, 20)
    base = (base - base.mean()) / base.std(ddof=1)
    low, high = 5.0 + 0.1 * base, 5.0 + 1.0 * base  # equal means, variances 0.01 and 1
    costs = np.concatenate([low, high])
    for gamma, expect_low_wins in ((1e-3, True), (0.0, None)):
        e = _engine(params, samples=2, rollouts=20, gamma=gamma, **{"lambda": 1e-3})
        mean, var, total = e.stats_of(costs)
        assert mean[0] == pytest.approx(mean[1], abs=1e-5)
        assert var[0] < var[1]
        w = e.weights_of(total)
        if expect_low_wins:
            assert w[0] > 0.6
        else:
            assert w[0] == pytest.approx(0.5, abs=0.01)


def test_same_seed_same_command_and_the_seed_advances(params: VehicleParams) -> None:
    a, b = _engine(params), _engine(params)
    ref = _ref((0.3, -0.2, 0.1))
    outs_a = [a.step(HOVER, ref, np.zeros(6), None) for _ in range(5)]
    outs_b = [b.step(HOVER, ref, np.zeros(6), None) for _ in range(5)]
    assert np.array_equal(np.array(outs_a), np.array(outs_b))
    samples_1 = a.samples.numpy().copy()
    a.step(HOVER, ref, np.zeros(6), None)
    assert not np.array_equal(samples_1[2:], a.samples.numpy()[2:])  # new noise every step
    a.reset()
    assert np.array_equal(a.step(HOVER, ref, np.zeros(6), None), outs_a[0])


def test_commands_and_samples_respect_the_limits(params: VehicleParams) -> None:
    cfg = SAMPPIConfig(samples=200, rollouts=4, sigma_u=(30.0, 20.0, 20.0, 20.0))
    e = build_engine(cfg, params, "cpu", seed=0, control_dt_s=0.01)
    far = _ref((5.0, -5.0, 3.0))
    for _ in range(3):
        out = e.step(HOVER, far, np.zeros(6), None)
        s = e.samples.numpy()
        assert s[..., 0].min() >= 0.0 and s[..., 0].max() <= params.collective_max_n + 1e-4
        assert np.all(np.abs(s[..., 1:]) <= np.asarray(cfg.rate_limit_radps) + 1e-5)
        assert 0.0 <= out[0] <= params.collective_max_n + 1e-4
        assert np.all(np.abs(out[1:4]) <= np.asarray(cfg.rate_limit_radps) + 1e-5)


def _reference_rollout(
    params: VehicleParams, x0: np.ndarray, seq: np.ndarray, gain: np.ndarray, dt: float
) -> np.ndarray:
    """harness.core's RK4 at 1 kHz, the torque from the rate-loop model tau = J K (w_cmd - w)."""
    x = x0.copy()
    out = [x.copy()]
    for u in seq:
        for _ in range(round(dt / 0.001)):
            tau = params.inertia * gain * (u[1:] - x[RATE])
            x = rk4_step(x, 0.001, u[0], tau, params, np.array([0.05, -0.03, -0.2]), np.array([1e-4, 0, -1e-4]))
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("drag", [(0.1, 0.1, 0.1), (0.1, 0.25, 0.05)], ids=["isotropic", "anisotropic"])
@pytest.mark.parametrize(("substeps", "pos_tol_m", "att_tol"), [(20, 0.005, 1e-4), (1, 0.03, 1e-3)])
def test_rollout_matches_the_reference_model(
    substeps: int, pos_tol_m: float, att_tol: float, drag: tuple[float, float, float]
) -> None:
    params = VehicleParams(drag_n_per_mps=drag)
    cfg = SAMPPIConfig(samples=2, rollouts=1, substeps=substeps)
    e = build_engine(cfg, params, "cpu", seed=0, control_dt_s=0.01)
    t = np.arange(10) * 0.1
    seq = np.column_stack(
        [params.hover_thrust_n + 0.8 * np.sin(2 * t), 0.6 * np.sin(3 * t), 0.4 * np.cos(2 * t), 0.2 + 0 * t]
    ).astype(np.float32)
    x0 = hover_state(np.array([0.2, 0.1, 1.0]), yaw_rad=0.3)
    x0[VEL] = [0.5, -0.2, 0.1]
    sigma = np.array([0.05, -0.03, -0.2, 1e-4, 0.0, -1e-4])
    e.x0.assign(x0.astype(np.float32))
    e.sigma_hat.assign(sigma.astype(np.float32))
    e.ustar.assign(seq)
    import warp as wp

    wp.launch(
        mk.nominal_rollout_kernel,
        dim=1,
        inputs=[e.rollouts, e.end],
    )
    warp_states = e.optimal_states()
    ref = _reference_rollout(params, x0, seq.astype(float), np.asarray(cfg.rate_gain), 0.1)
    assert warp_states.shape == (11, NX)
    assert np.abs(warp_states[:, POS] - ref[:, POS]).max() < pos_tol_m
    dots = np.abs(np.sum(warp_states[:, QUAT] * ref[:, QUAT], axis=1))
    assert (1.0 - dots).max() < att_tol


def test_observer_converges_to_a_constant_force_and_torque(params: VehicleParams) -> None:
    """Truth: the reference model at 1 kHz with a constant body disturbance; the observer at
    100 Hz sees the state and the applied input. Stated time: within 5% after 1.0 s."""
    force = np.array([0.3, -0.2, -1.5])
    torque = np.array([2e-3, -1e-3, 5e-4])
    obs = L1Observer(params, L1Config(), 0.01)
    x = hover_state(np.array([0.0, 0.0, 5.0]))
    obs.reset(x)
    rng = np.random.default_rng(0)
    for k in range(150):
        thrust = params.hover_thrust_n + 0.5 * np.sin(0.1 * k)
        # an attitude PD keeps the vehicle near level against the torque disturbance
        tau = rng.normal(0, 2e-4, 3) - params.inertia * (200.0 * x[QUAT][1:] + 20.0 * x[RATE])
        for _ in range(10):
            x = rk4_step(x, 0.001, thrust, tau, params, force, torque)
        est = obs.update(x, thrust, tau)
        if k == 99:
            assert np.allclose(est[:3], force, atol=0.05 * np.abs(force).max())
            assert np.allclose(est[3:], torque, atol=0.05 * np.abs(torque).max())
    assert np.allclose(obs.sigma_hat[:3], force, atol=0.02)


runner = CliRunner()


# MAE measured on these flights (2026-12-14, CPU, spread-normalized costs, l1_mppi with the input
# augmentation); the bound is 1.5x, so a regression fails while floating-point differences between
# machines do not. The scenarios carry a gate set for each of these controllers too (measured on
# the whole flight, 1.5x): the shorter flights here pass them, judged by their controller's set.
MAE_BOUND_M = {
    ("mppi", "hover"): 1.5 * 0.0096, ("mppi", "circle_nominal"): 1.5 * 0.0138,
    ("l1_mppi", "hover"): 1.5 * 0.0095, ("l1_mppi", "circle_nominal"): 1.5 * 0.0144,
    ("sa_mppi", "hover"): 1.5 * 0.0025, ("sa_mppi", "circle_nominal"): 1.5 * 0.0074,
}  # fmt: skip


@pytest.mark.parametrize("controller", ["mppi", "l1_mppi", "sa_mppi"])
@pytest.mark.parametrize(("scenario", "duration"), [("hover", "2"), ("circle_nominal", "6")])
def test_closed_loop_within_measured_bounds(
    root: Path, tmp_path: Path, controller: str, scenario: str, duration: str
) -> None:
    out = tmp_path / "run"
    result = runner.invoke(
        app,
        ["run", str(root / "scenarios" / f"{scenario}.yaml"), "--controller", controller, "--duration", duration,
         "--out", str(out), "-q"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    assert s["controller"] == controller and not s["crashed"] and s["completed"] and s["gate_set"] == controller
    assert s["mae_m"] < MAE_BOUND_M[(controller, scenario)], s["mae_m"]
    info = s["controller_info"]
    assert info["device"] == "cpu"
    if controller == "sa_mppi":
        assert (info["K"], info["L"], info["N"]) == (100, 20, 10)
        g = info["guidance"]
        assert g["active"] is True and g["mode"] == "simtime" and g["solves"] > 0 and g["failures"] == 0
    else:
        assert (info["K"], info["L"]) == (5000, 1)


def test_mppi_config_defaults_are_the_papers() -> None:
    c = MPPIConfig()
    assert (c.lambda_, c.horizon_s, c.horizon_steps) == (1e-4, 1.0, 10)
    assert c.sigma_w == (0.1, 0.01, 0.01, 0.01, 0.1, 0.1)
    # the paper gives no gamma; the default is the Fig. 7 sweep's choice (reports/paper/README.md)
    assert SAMPPIConfig().observer and SAMPPIConfig().gamma == 0.0
    assert MPPIConfig.model_validate({"lambda": 0.5}).lambda_ == 0.5


def test_an_unavailable_device_is_invalid_input(root: Path, tmp_path: Path) -> None:
    import warp as wp

    if wp.get_cuda_device_count() > 0:
        pytest.skip("this machine has a CUDA device")
    out = tmp_path / "never"
    result = runner.invoke(
        app, ["run", str(root / "scenarios" / "hover.yaml"), "--controller", "sa_mppi", "--device", "cuda:0",
              "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 2
    assert "controller sa_mppi on device 'cuda:0'" in result.output and "Traceback" not in result.output
    assert not out.exists()


def test_reference_rows_match_the_flatness_attitude(params: VehicleParams) -> None:
    from harness.core import attitude_from_acc

    e = _engine(params)
    rng = np.random.default_rng(4)
    pos, vel = rng.normal(0, 1, (11, 3)), rng.normal(0, 1, (11, 3))
    acc, yaw = rng.normal(0, 4, (11, 3)), rng.uniform(-np.pi, np.pi, 11)
    e.step(HOVER, MPPIEngine.pva(pos, vel, acc, yaw), np.zeros(6), None)
    ref = e.ref.numpy()
    assert np.allclose(ref[:, POS], pos, atol=1e-6) and np.allclose(ref[:, VEL], vel, atol=1e-6)
    expected = attitude_from_acc(acc, yaw, params.gravity_mps2)
    dots = np.abs(np.sum(ref[:, QUAT] * expected, axis=1))
    assert np.allclose(dots, 1.0, atol=1e-5)
    assert np.allclose(ref[:, RATE], 0.0)
