"""The `dryden` disturbance: MIL-F-8785C low-altitude amplitudes and correlation times, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from harness.core import VehicleParams, hover_state
from harness.disturbances import Dryden, DrydenConfig


def _series(params: VehicleParams, seed: int, n: int, **cfg: object) -> np.ndarray:
    d = Dryden(DrydenConfig.model_validate({"type": "dryden", **cfg}), params, np.random.default_rng(seed))
    x = hover_state(np.array([0.0, 0.0, 1.0]))
    return np.array([d.effect(k * 1e-2, x).air_vel_w_mps for k in range(n)])


def test_amplitudes_and_mean_follow_mil_f_8785c(params: VehicleParams) -> None:
    """At 1 m (clipped to 10 ft) sigma_w = 0.1 W20 and sigma_u = sigma_w / 0.185^0.4 about the mean wind."""
    w20 = 10.0
    v = np.concatenate([_series(params, s, 4000, mean_wind_w_mps=[3.0, 0.0, 0.0], wind_speed_20ft_mps=w20)
                        for s in range(8)])  # fmt: skip
    sig_w = 0.1 * w20
    sig_u = sig_w / (0.177 + 0.000823 * 10.0) ** 0.4
    assert v[:, 0].mean() == pytest.approx(3.0, abs=0.5)
    assert v[:, 2].std() == pytest.approx(sig_w, rel=0.1)
    assert v[:, 0].std() == pytest.approx(sig_u, rel=0.25)  # long correlation time (7.7 s): few samples


def test_the_vertical_gust_decorrelates_over_l_w_over_2v(params: VehicleParams) -> None:
    """Lag-k autocorrelation of w is exp(-k dt 2V / L_w): L_w = 10 ft, V = 3 m/s."""
    v = _series(params, 1, 20000, mean_wind_w_mps=[3.0, 0.0, 0.0], severity="light")[:, 2]
    tau = 10 * 0.3048 / 2 / 3.0
    lag = 5  # 0.05 s
    rho = np.corrcoef(v[:-lag], v[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-lag * 1e-2 / tau), abs=0.05)


def test_the_same_seed_gives_the_same_gusts(params: VehicleParams) -> None:
    a, b, c = (_series(params, s, 50, severity="moderate") for s in (2, 2, 3))
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_a_severity_or_a_wind_speed_is_needed() -> None:
    with pytest.raises(ValueError, match="severity"):
        DrydenConfig.model_validate({"type": "dryden"})
