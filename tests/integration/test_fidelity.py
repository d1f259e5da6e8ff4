"""The paper's claims, tested so that they can fail: the weights are not a hard argmin, the
rollout variance reaches the cost, the guided samples are around U_aux, and a paper scenario's
plant is not the controllers' model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("warp")

from controller.mppi import MPPIConfig, SAMPPIConfig, build_engine
from controller.mppi_engine import MPPIEngine
from harness.core import POS, VehicleParams, hover_state
from harness.flight import build
from harness.scenario_io import load_scenario

HOVER = hover_state(np.array([0.0, 0.0, 1.0]))


def _ref(offset_m: tuple[float, float, float] = (0.3, -0.2, 0.1)) -> np.ndarray:
    pos = np.tile(HOVER[POS] + np.asarray(offset_m), (11, 1))
    return MPPIEngine.pva(pos, np.zeros((11, 3)), np.zeros((11, 3)), np.zeros(11))


def _ess(w: np.ndarray) -> float:
    return float(w.sum() ** 2 / (w * w).sum())


@pytest.mark.parametrize("scale", ["raw", "spread"])
def test_the_weighted_mean_is_an_argmin_only_on_the_raw_cost(params: VehicleParams, scale: str) -> None:
    cfg = MPPIConfig.model_validate({"samples": 2000, "cost_scale": scale})
    e = build_engine(cfg, params, "cpu", seed=1, control_dt_s=0.01)
    for _ in range(3):
        e.step(HOVER, _ref(), np.zeros(6), None)
    snap = e.snapshot()
    w = snap["weights"]
    ess = _ess(w)
    best = snap["samples"][int(np.argmax(w)), 0]
    mean = (w[:, None] * snap["samples"][:, 0]).sum(0) / w.sum()
    if scale == "raw":  # lambda = 1e-4 against costs of order 1-30: one sample takes all the weight
        assert ess < 3.0
    else:  # the average sample's excess is 10 temperatures: between 1 % and 30 % of K
        assert 0.01 * cfg.samples < ess < 0.3 * cfg.samples
        assert np.abs(mean - best).max() > 1e-3  # U* is a weighted mean, not the argmin


def test_the_rollout_variance_reaches_the_cost_and_grows_with_sigma_w(params: VehicleParams) -> None:
    """L = 20 nested rollouts through the cost kernel: each sample's cost varies over its
    rollouts, more with a larger Sigma_w, and not at all without it (L = 1)."""
    var = {}
    for k, factor in ((20, 1.0), (20, 4.0), (1, 1.0)):
        sw = tuple(v * factor for v in SAMPPIConfig().sigma_w)
        cfg = SAMPPIConfig.model_validate({"samples": 64, "rollouts": k, "sigma_w": sw, "guidance": "off"})
        e = build_engine(cfg, params, "cpu", seed=2, control_dt_s=0.01)
        e.step(HOVER, _ref(), np.zeros(6), None)
        costs = e.snapshot()["costs"].reshape(64, k)
        var[(k, factor)] = float(costs.var(axis=1).mean())
    assert var[(1, 1.0)] == 0.0
    assert var[(20, 1.0)] > 0.0
    assert var[(20, 4.0)] > 2.0 * var[(20, 1.0)]


def test_guided_samples_are_around_the_guidance_plan(params: VehicleParams) -> None:
    cfg = SAMPPIConfig.model_validate({"samples": 200, "rollouts": 2, "guidance": "off"})
    e = build_engine(cfg, params, "cpu", seed=4, control_dt_s=0.01)
    aux = np.tile([params.hover_thrust_n + 1.5, 0.4, -0.3, 0.1], (cfg.horizon_steps, 1))
    e.step(HOVER, _ref(), np.zeros(6), aux)
    s = e.snapshot()["samples"]  # (K, N, 4)
    assert np.allclose(s[0], aux, atol=1e-5)  # k = 0: the plan itself
    even, odd = s[2::2].mean(axis=0), s[3::2].mean(axis=0)
    assert np.abs(even - aux).max() < 0.35  # noisy samples around U_aux ...
    assert np.abs(odd[:, 1] - 0.4).max() > 0.2  # ... and the odd ones around the nominal (hover)


@pytest.mark.parametrize("name", sorted(p.stem for p in (Path(__file__).parents[2] / "scenarios/paper").glob("*.yaml")))
def test_a_paper_scenarios_plant_is_not_the_controllers_model(root: Path, name: str) -> None:
    loaded = load_scenario(root / "scenarios" / "paper" / f"{name}.yaml")
    scn = loaded.scenario
    assert scn.plant.type == "rotorpy"
    from controller.px4_pid import PX4PID, PX4PIDConfig

    flight = build(loaded, controller=PX4PID(PX4PIDConfig(), loaded.vehicle, 0.01))
    diffs = flight.plant_info["model_differences"]
    assert {"mass_kg", "inertia_kgm2", "motor_tau_s"} <= set(diffs)
    assert flight.plant.name == "rotorpy"
    assert any(d.type in ("dryden", "wind") for d in scn.disturbances) or name.endswith("nominal")
