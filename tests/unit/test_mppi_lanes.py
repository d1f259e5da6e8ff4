"""The CPU's rollouts eight at a time (controller/mppi_lanes.py) compute rollout_kernel's costs (a
thread a rollout) bit for bit, both composing mppi_kernels.rollout_step: with and without the
nested disturbances, with isotropic and per-axis drag (the second rotation), with substeps, for
counts that are not a multiple of the lanes and for a range that starts and ends inside a group,
with per-axis cost weights (an axis mixed up in the cost shows). The CPU's samples eight at a time
(sample_lanes_kernel) are sample_kernel's bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from controller import mppi_lanes  # noqa: E402
from controller.mppi import SAMPPIConfig, build_engine  # noqa: E402
from controller.mppi_engine import MPPIEngine  # noqa: E402
from harness.core import VehicleParams, hover_state  # noqa: E402

CASES = {
    "nested, isotropic drag": (VehicleParams(), {"samples": 100, "rollouts": 20}),
    "per-axis drag and weights, 3 substeps": (
        VehicleParams(drag_n_per_mps=(0.1, 0.25, 0.05)),
        {"samples": 7, "rollouts": 3, "substeps": 3, "q_pos": (20.0, 30.0, 45.0), "q_vel": (1.0, 2.0, 3.5),
         "q_rate": (0.05, 0.2, 0.6), "r": (0.01, 0.03, 0.08, 0.2)},
    ),
    "no disturbances (L = 1)": (VehicleParams(drag_n_per_mps=(0.2, 0.1, 0.3)), {"samples": 13, "rollouts": 1}),
}  # fmt: skip


def _engine(params: VehicleParams, over: dict[str, object]) -> MPPIEngine:
    cfg = SAMPPIConfig(guidance="off", **over)  # type: ignore[arg-type]
    e = build_engine(cfg, params, "cpu", seed=3, control_dt_s=0.01)
    n = e.N + 1
    t = np.linspace(0.0, 1.0, n)
    pos = np.stack([0.5 * np.sin(2 * t), 0.3 * t, 1.0 + 0.1 * t], axis=1)
    ref = MPPIEngine.pva(pos, np.gradient(pos, axis=0) * 10, np.zeros((n, 3)), 0.3 * t)
    x = hover_state(np.array([0.05, -0.05, 1.02]), yaw_rad=0.2)
    x[3:6] = [0.4, -0.2, 0.1]
    x[10:13] = [0.5, -0.8, 0.3]  # spinning: the gyroscopic and rate-loop terms matter
    e.step(x, ref, np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.005]), None)
    return e


@pytest.mark.parametrize("case", list(CASES))
def test_lanes_equal_the_scalar_rollouts(case: str) -> None:
    e = _engine(*CASES[case])
    scalar = e.costs_scalar()
    lanes = e.costs_one_launch()
    assert np.isfinite(scalar).all() and np.ptp(scalar) > 0
    np.testing.assert_array_equal(lanes, scalar)


def test_a_range_inside_the_groups_writes_only_its_rollouts() -> None:
    e = _engine(*CASES["nested, isotropic drag"])
    want = e.costs_scalar()
    e.costs.fill_(-1.0)
    begin, end = 5, 5 + 3 * mppi_lanes.LANES + 2  # neither end on a group's edge
    wp.launch(
        mppi_lanes.rollout_lanes_kernel,
        dim=(end - begin + mppi_lanes.LANES - 1) // mppi_lanes.LANES,
        inputs=[e.rollouts, begin, end],
        device="cpu",
    )
    got = e.costs.numpy()
    np.testing.assert_array_equal(got[begin:end], want[begin:end])
    assert (got[:begin] == -1.0).all() and (got[end:] == -1.0).all()


@pytest.mark.parametrize("corr", [0.0, 0.6])
@pytest.mark.parametrize("guided", [False, True])
def test_lanes_draw_the_scalar_samples_bit_for_bit(corr: float, guided: bool) -> None:
    """sample_lanes_kernel against sample_kernel (one sample a thread): white and AR(1) noise,
    around the nominal and (even k) around U_aux, the clamp at both limits (a wide Sigma_u), k =
    0 and 1 without noise, over a range that starts and ends inside a group of lanes."""
    params = VehicleParams()
    e = _engine(params, {"samples": 45, "rollouts": 2, "noise_corr": corr, "sigma_u": (15.0, 3.0, 2.0, 1.0)})
    aux = np.tile([params.hover_thrust_n + 0.4, 0.2, -0.1, 0.05], (e.N, 1))
    e.step(hover_state(np.array([0.0, 0.0, 1.0])), e.ref_buffer.copy(), np.zeros(6), aux if guided else None)
    # a NaN in a step of the means: the clamp's order (min, then max) decides what it becomes
    nominal = e.nominal.numpy()
    nominal[3, 1] = np.nan
    e.nominal.assign(nominal)
    aux_dev = e.aux.numpy()
    aux_dev[5, 2] = np.nan
    e.aux.assign(aux_dev)
    want = e.samples_one_launch()
    assert np.ptp(want[2:, :, 0]) > 1.0 and np.ptp(want[:, 1:, 1]) > 0.5
    hi = np.asarray(e.sampling.hi)
    assert (want[..., 0] == 0.0).any() and (want[..., 0] == hi[0]).any()  # clamped both ways
    # k = 1: the nominal, no noise (but at its NaN step, which the clamp turns into a limit)
    np.testing.assert_array_equal(np.delete(want[1], 3, axis=0), np.delete(nominal, 3, axis=0))
    assert np.isfinite(want).all()
    if not guided:
        np.testing.assert_array_equal(want[0], want[1])  # k = 0: the nominal too
    e.samples.fill_(-7.0)
    begin, end = 3, 3 + 4 * mppi_lanes.LANES + 5
    wp.launch(
        mppi_lanes.sample_lanes_kernel,
        dim=(end - begin + mppi_lanes.LANES - 1) // mppi_lanes.LANES,
        inputs=[e.rollouts, begin, end],
        device="cpu",
    )
    got = e.samples.numpy()
    assert np.array_equal(got[begin:end], want[begin:end])
    assert (got[:begin] == -7.0).all() and (got[end:] == -7.0).all()
    e.samples.fill_(-7.0)
    e._op_samples(0, e.K)  # the engine's CPU path: the lanes over all K
    assert np.array_equal(e.samples.numpy(), want)
