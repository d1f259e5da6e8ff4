"""The rollout written once (mppi_kernels' model step and stage cost, composed by the CPU's lanes
and by the kernels of a thread a rollout): the CPU's rollouts eight at a time
(controller/mppi_lanes.py) compute rollout_kernel's costs bit for bit on the CPU, and CUDA's
rollout_kernel gives them to float32 rounding for the same inputs: with and without the nested
disturbances, with isotropic and per-axis drag (the second rotation), with substeps, for counts
that are not a multiple of the lanes and for a range that starts and ends inside a group, with
per-axis cost weights (an axis mixed up in the cost shows), with the nested rollouts' model
uncertainty (thrust gain, mass, rate disturbance, input delay; held and a walk). The stage cost is Eq. (11), and with
constraints their barrier, on every device and in the lanes. The CPU's samples eight at a time (sample_lanes_kernel) are
sample_kernel's bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from controller import mppi_kernels as mk  # noqa: E402
from controller import mppi_lanes  # noqa: E402
from controller.mppi import SAMPPIConfig, build_engine  # noqa: E402
from controller.mppi_engine import MPPIEngine  # noqa: E402
from harness.core import Constraints, VehicleParams, hover_state  # noqa: E402

# every channel of the nested rollouts' model uncertainty on (mppi.py's fields), large enough that
# a channel read wrong in one kernel shows
UNCERTAIN = {"thrust_gain_std": 0.1, "mass_std": 0.1, "rate_w_std_radps": (0.2, 0.3, 0.1), "delay_std_s": 0.03}
CASES = {
    "nested, isotropic drag": (VehicleParams(), {"samples": 100, "rollouts": 20}),
    "per-axis drag and weights, 3 substeps": (
        VehicleParams(drag_n_per_mps=(0.1, 0.25, 0.05)),
        {"samples": 7, "rollouts": 3, "substeps": 3, "q_pos": (20.0, 30.0, 45.0), "q_vel": (1.0, 2.0, 3.5),
         "q_rate": (0.05, 0.2, 0.6), "r": (0.01, 0.03, 0.08, 0.2)},
    ),
    "no disturbances (L = 1)": (VehicleParams(drag_n_per_mps=(0.2, 0.1, 0.3)), {"samples": 13, "rollouts": 1}),
    "model uncertainty, held": (VehicleParams(), {"samples": 12, "rollouts": 7, **UNCERTAIN}),
    "model uncertainty, a walk, per-axis drag, 2 substeps": (
        VehicleParams(drag_n_per_mps=(0.1, 0.25, 0.05)),
        {"samples": 9, "rollouts": 5, "substeps": 2, **UNCERTAIN, "uncertainty_process": "walk"},
    ),
}  # fmt: skip
CUDA = pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device")


def _engine(params: VehicleParams, over: dict[str, object], device: str = "cpu") -> MPPIEngine:
    """An engine after one step from a spinning, moving state on a curved reference."""
    cfg = SAMPPIConfig(guidance="off", **over)  # type: ignore[arg-type]
    e = build_engine(cfg, params, device, seed=3, control_dt_s=0.01)
    n = e.N + 1
    t = np.linspace(0.0, 1.0, n)
    pos = np.stack([0.5 * np.sin(2 * t), 0.3 * t, 1.0 + 0.1 * t], axis=1)
    ref = MPPIEngine.pva(pos, np.gradient(pos, axis=0) * 10, np.zeros((n, 3)), 0.3 * t)
    x = hover_state(np.array([0.05, -0.05, 1.02]), yaw_rad=0.2)
    x[3:6] = [0.4, -0.2, 0.1]
    x[10:13] = [0.5, -0.8, 0.3]  # spinning: the gyroscopic and rate-loop terms matter
    e.step(x, ref, np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.005]), None)
    return e


def _launch_lanes(kernel: wp.Kernel, e: MPPIEngine, begin: int, end: int) -> None:
    """A lanes kernel over [begin, end) of the engine's rollouts or samples."""
    dim = (end - begin + mppi_lanes.LANES - 1) // mppi_lanes.LANES
    wp.launch(kernel, dim=dim, inputs=[e.rollouts, begin, end], device="cpu")


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize("case", list(CASES))
def test_lanes_equal_the_rollouts_of_a_thread_each(case: str, device: str) -> None:
    """rollout_kernel (a thread a rollout: the CUDA step's) on `device` from the CPU engine's
    samples, state, reference, sigma_hat and disturbances w^l (copied to a CUDA engine) gives the
    CPU lanes' costs: bit for bit on the CPU, to float32 rounding on CUDA (nvcc contracts
    multiply-adds); a term or an axis that differs would be off by far more."""
    e = _engine(*CASES[case])
    lanes = e.costs_one_launch()
    dev = e
    if device != "cpu":
        dev = _engine(*CASES[case], device=device)
        for buf in ("x0", "ref", "samples", "sigma_hat", "w_f", "w_t", "w_k", "w_r", "u_before"):
            getattr(dev, buf).assign(getattr(e, buf).numpy())
    scalar = dev.costs_scalar()
    assert np.isfinite(scalar).all() and np.ptp(scalar) > 0
    if device == "cpu":
        np.testing.assert_array_equal(lanes, scalar)
    else:
        np.testing.assert_allclose(scalar, lanes, rtol=2e-5, atol=1e-5 * np.abs(lanes).max())


def test_a_range_inside_the_groups_writes_only_its_rollouts() -> None:
    e = _engine(*CASES["nested, isotropic drag"])
    want = e.costs_scalar()
    e.costs.fill_(-1.0)
    begin, end = 5, 5 + 3 * mppi_lanes.LANES + 2  # neither end on a group's edge
    _launch_lanes(mppi_lanes.rollout_lanes_kernel, e, begin, end)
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
    _launch_lanes(mppi_lanes.sample_lanes_kernel, e, begin, end)
    got = e.samples.numpy()
    assert np.array_equal(got[begin:end], want[begin:end])
    assert (got[:begin] == -7.0).all() and (got[end:] == -7.0).all()
    e.samples.fill_(-7.0)
    e._op_samples(0, e.K)  # the engine's CPU path: the lanes over all K
    assert np.array_equal(e.samples.numpy(), want)


@wp.func
def _lane(a: wp.array2d(dtype=float), g: int, col: int):
    """Column col of rows LANES g ... LANES g + LANES - 1 of a, as a VL."""
    v = mk.VL()
    for j in range(mk.NL):
        v[j] = a[mk.NL * g + j, col]
    return v


@wp.kernel
def _stage_costs(xu: wp.array2d(dtype=float), ref: wp.array2d(dtype=float), last: int, m: mk.Model, c: mk.Cost,
                 out: wp.array(dtype=float)):  # fmt: skip
    """stage_cost of row i of xu (state, then input), a thread a row, against ref's row i // LANES."""
    i = wp.tid()
    p_r, v_r, q_r, w_r = mk.reference_at(ref, i // mk.NL, m)
    out[i] = mk.stage_cost(
        xu[i, 0], xu[i, 1], xu[i, 2], xu[i, 3], xu[i, 4], xu[i, 5], xu[i, 6], xu[i, 7], xu[i, 8], xu[i, 9], xu[i, 10],
        xu[i, 11], xu[i, 12], xu[i, 13], xu[i, 14], xu[i, 15], xu[i, 16], p_r, v_r, q_r, w_r, last != 0, c,
    )  # fmt: skip


@wp.kernel
def _stage_costs_lanes(xu: wp.array2d(dtype=float), ref: wp.array2d(dtype=float), last: int, m: mk.Model,
                       c: mk.Cost, out: wp.array(dtype=float)):  # fmt: skip
    """_stage_costs LANES rows a thread, the rows' components as VLs (as mppi_lanes runs it)."""
    g = wp.tid()
    p_r, v_r, q_r, w_r = mk.reference_at(ref, g, m)
    cost = mk.stage_cost(
        _lane(xu, g, 0), _lane(xu, g, 1), _lane(xu, g, 2), _lane(xu, g, 3), _lane(xu, g, 4), _lane(xu, g, 5),
        _lane(xu, g, 6), _lane(xu, g, 7), _lane(xu, g, 8), _lane(xu, g, 9), _lane(xu, g, 10), _lane(xu, g, 11),
        _lane(xu, g, 12), _lane(xu, g, 13), _lane(xu, g, 14), _lane(xu, g, 15), _lane(xu, g, 16), p_r, v_r, q_r, w_r,
        last != 0, c,
    )  # fmt: skip
    for j in range(mk.NL):
        out[mk.NL * g + j] = cost[j]


def _stage_cost_eq11(xu: np.ndarray, ref: np.ndarray, last: bool, cfg: SAMPPIConfig, u_ref: np.ndarray) -> np.ndarray:
    """Eq. (11)'s stage cost in float64, from the config's weights: rows of xu (state, input)
    against the reference rows (harness.core's layout, q as w x y z)."""
    x, u = xu[:, :13], xu[:, 13:]
    r = np.repeat(ref, len(xu) // len(ref), axis=0)
    d = np.sum(x[:, 6:10] * r[:, 6:10], axis=1)
    sc = (np.asarray(cfg.q_pos) * (x[:, 0:3] - r[:, 0:3]) ** 2).sum(1) + (
        np.asarray(cfg.q_vel) * (x[:, 3:6] - r[:, 3:6]) ** 2).sum(1) + cfg.q_att * (1.0 - d * d) + (
        np.asarray(cfg.q_rate) * (x[:, 10:13] - r[:, 10:13]) ** 2).sum(1)  # fmt: skip
    if last:
        sc = sc * (1.0 + cfg.terminal)
    return sc + (np.asarray(cfg.r) * (u - u_ref) ** 2).sum(1)


# a floor, a tube and a box that many of the test's random states (positions N(0, 0.5) m) cross
CONSTRAINED = Constraints(floor_m=-0.4, tube_m=0.6, box_m=((-0.7, -0.6, -0.8), (0.7, 0.8, 0.6)), margin_m=0.05)


def _barrier_by_hand(xu: np.ndarray, ref: np.ndarray, c: Constraints, weight: float) -> np.ndarray:
    """harness.core.constraints' barrier, written out: weight relu(v)^2 / margin^2 for the floor,
    the tube and the box's six faces, each line margin_m inside its constraint."""
    p = xu[:, 0:3]
    r = np.repeat(ref, len(xu) // len(ref), axis=0)[:, 0:3]
    m = c.margin_m
    lo, hi = np.asarray(c.box_m[0]) + m, np.asarray(c.box_m[1]) - m  # type: ignore[index]
    relu2 = lambda v: np.maximum(v, 0.0) ** 2  # noqa: E731
    b = relu2(c.floor_m + m - p[:, 2]) + relu2(np.linalg.norm(p - r, axis=1) - (c.tube_m - m))  # type: ignore[operator]
    b += (relu2(lo - p) + relu2(p - hi)).sum(1)
    return weight / m**2 * b


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize("constrained", [False, True])
@pytest.mark.parametrize("last", [False, True])
def test_the_stage_cost_is_eq11_on_every_device_and_in_the_lanes(last: bool, constrained: bool, device: str) -> None:
    """mppi_kernels.stage_cost, the one stage cost that the CPU's lanes, the CUDA kernels and the
    optimal rollout compose, is Eq. (11) (per-axis weights, the attitude term, the terminal factor
    on the last step, the input cost), plus with constraints their barrier (the floor, the tube
    around the reference, the box's faces; not scaled on the last step): a thread a rollout on the
    device, and LANES rollouts a thread (the VL overloads of mppi_lanes) on the CPU, which give
    the CPU's float kernel's costs bit for bit; CUDA's agree to float32 rounding (nvcc contracts
    multiply-adds)."""
    params = VehicleParams()
    cfg = SAMPPIConfig(samples=4, q_pos=(20.0, 30.0, 45.0), q_vel=(1.0, 2.0, 3.5), q_rate=(0.05, 0.2, 0.6),
                       r=(0.01, 0.03, 0.08, 0.2), terminal=4.0, barrier_weight=3.0)  # fmt: skip
    e = build_engine(cfg, params, "cpu", 1, 0.01, constraints=CONSTRAINED if constrained else None)
    rng = np.random.default_rng(4)
    n = 5 * mk.LANES
    q = rng.normal(size=(n, 4))
    q[: n // 2] = [1.0, 0.0, 0.0, 0.0] + 0.05 * q[: n // 2]  # near the reference's attitude, and far from it
    xu = np.column_stack([rng.normal(0, 0.5, (n, 6)), q / np.linalg.norm(q, axis=1, keepdims=True),
                          rng.normal(0, 1.0, (n, 3)), rng.normal(params.hover_thrust_n, 2.0, n),
                          rng.normal(0, 1.0, (n, 3))]).astype(np.float32)  # fmt: skip
    qr = rng.normal(size=(n // mk.LANES, 4))
    qr[0] = [1.0, 0.0, 0.0, 0.0]
    ref = np.column_stack([rng.normal(0, 0.5, (len(qr), 6)), qr / np.linalg.norm(qr, axis=1, keepdims=True),
                           rng.normal(0, 0.3, (len(qr), 3))]).astype(np.float32)  # fmt: skip

    def run(kernel: wp.Kernel, dim: int, dev: str) -> np.ndarray:
        out = wp.zeros(n, dtype=float, device=dev)
        args = [wp.array(xu, dtype=float, device=dev), wp.array(ref, dtype=float, device=dev), int(last), e.model,
                e.cost]  # fmt: skip
        wp.launch(kernel, dim=dim, inputs=args, outputs=[out], device=dev)
        return out.numpy()

    got = run(_stage_costs, n, device)
    want = _stage_cost_eq11(xu.astype(float), ref.astype(float), last, cfg, np.array(e.cost.u_ref))
    if constrained:
        barrier = _barrier_by_hand(xu.astype(float), ref.astype(float), CONSTRAINED, cfg.barrier_weight)
        assert 0.2 * n < np.count_nonzero(barrier) < n  # many cross a line, and some none
        want = want + barrier
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5 * np.abs(want).max())
    lanes = run(_stage_costs_lanes, n // mk.LANES, "cpu")
    if device == "cpu":
        np.testing.assert_array_equal(lanes, got)
    else:
        np.testing.assert_allclose(got, lanes, rtol=1e-6, atol=1e-6 * np.abs(lanes).max())
