"""The MPPI engine's device-side host work and its CPU split: the L1 observer, the rate loop's
torque, the rate filter and the L1 input augmentation of the captured step (float64 kernels) give
controller/l1_observer.py's, controller/l1_augment.py's and the host formulas' numbers; the
samples and rollouts split over threads are bit for bit one launch's; CUDA's launch choices (the
sampling in the rollout launch, the step's end over blocks of samples) give the same step."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from controller.l1_augment import L1InputAugmentation  # noqa: E402
from controller.l1_observer import InputFilterConfig, L1Config, L1Observer  # noqa: E402
from controller.mppi import L1MPPIConfig, Launches, SAMPPIConfig, build_engine  # noqa: E402
from controller.mppi_engine import MPPIEngine  # noqa: E402
from controller.mppi_kernels import OUT_AUG, OUT_RATE_F, OUT_SIGMA, OUT_TAU, OUT_U  # noqa: E402
from harness.core import CTBR, RATE, VehicleParams, hover_state, lowpass_alpha, rate_loop_torque  # noqa: E402


def _ref(pos: np.ndarray, n: int = 11) -> np.ndarray:
    return MPPIEngine.pva(np.tile(pos, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))


def _states(steps: int, seed: int) -> list[np.ndarray]:
    """A wandering state sequence (not a flight: the observer only needs states and inputs)."""
    rng = np.random.default_rng(seed)
    x = hover_state(np.array([0.1, -0.2, 1.0]), yaw_rad=0.4)
    out = []
    for _ in range(steps):
        x = x.copy()
        x[0:3] += rng.normal(0, 0.01, 3)
        x[3:6] += rng.normal(0, 0.05, 3)
        q = x[6:10] + rng.normal(0, 0.01, 4)
        x[6:10] = q / np.linalg.norm(q)
        x[10:13] = rng.normal(0, 0.3, 3)
        out.append(x)
    return out


CUDA = pytest.mark.skipif(not wp.is_cuda_available(), reason="no CUDA device")


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize("estimate_torque", [True, False])
def test_device_observer_and_rate_filter_equal_the_host(estimate_torque: bool, device: str) -> None:
    params = VehicleParams(drag_n_per_mps=(0.1, 0.25, 0.05))
    l1 = L1Config(a_v=-4.0, a_omega=-12.0, force_cutoff_hz=5.0, torque_cutoff_hz=2.0, estimate_torque=estimate_torque)
    cfg = L1MPPIConfig(samples=16, l1=l1, rate_lpf_hz=20.0)
    dt = 0.01
    engine = build_engine(cfg, params, device, seed=1, control_dt_s=dt)
    xs = _states(40, seed=2)
    engine.reset(xs[0])
    host = L1Observer(params, l1, dt)
    host.reset(xs[0])
    gain = np.asarray(cfg.rate_gain)
    alpha = lowpass_alpha(dt, cfg.rate_lpf_hz)
    rate_f = xs[0][RATE].copy()
    last_u0, last_tau = params.hover_thrust_n, np.zeros(3)
    ref = _ref(np.array([0.1, -0.2, 1.0]))
    for k, x in enumerate(xs):
        want_sigma = host.update(x, last_u0, last_tau).copy()
        if k % 3 == 1:  # the guidance's path: the observer alone first, then the step without it
            early = engine.observe(x)
            np.testing.assert_allclose(early, want_sigma, rtol=1e-12, atol=1e-15)
        out = engine.control(x, ref, None, observe=True).copy()
        np.testing.assert_allclose(out[OUT_SIGMA : OUT_SIGMA + 6], want_sigma, rtol=1e-12, atol=1e-15)
        u = out[OUT_U : OUT_U + 4]
        tau = rate_loop_torque(params.inertia, gain, u[1:], x[RATE])
        rate_f = rate_f + alpha * (u[1:] - rate_f)
        np.testing.assert_allclose(out[OUT_TAU : OUT_TAU + 3], tau, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out[OUT_RATE_F : OUT_RATE_F + 3], rate_f, rtol=1e-12, atol=1e-15)
        last_u0, last_tau = float(u[0]), tau
    assert np.abs(host.sigma_hat).max() > 1e-3  # the sequence did excite the observer


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
def test_device_input_augmentation_equals_the_host(device: str) -> None:
    """l1_mppi's L1 augmentation at the input in the captured step: the raw estimate, L1Quad's
    filters and the cancelled command are L1InputAugmentation's, and the rollouts get no estimate."""
    params = VehicleParams(drag_n_per_mps=(0.1, 0.25, 0.05))
    filt = InputFilterConfig(thrust_cutoff_radps=40.0, moment_cutoff1_radps=8.0, moment_cutoff2_radps=20.0)
    l1 = L1Config(mode="input", a_v=-4.0, a_omega=-12.0, input_filter=filt)
    cfg = L1MPPIConfig(samples=16, l1=l1, rate_lpf_hz=20.0)
    dt = 0.01
    engine = build_engine(cfg, params, device, seed=1, control_dt_s=dt)
    host = L1InputAugmentation(params, l1, np.asarray(cfg.rate_gain), dt)
    xs = _states(40, seed=3)
    engine.reset(xs[0])
    host.reset(xs[0])
    ref = _ref(np.array([0.1, -0.2, 1.0]))
    for x in xs:
        host.update(x)
        out = engine.control(x, ref, None, observe=True).copy()
        np.testing.assert_allclose(out[OUT_SIGMA : OUT_SIGMA + 6], host.sigma_raw, rtol=1e-12, atol=1e-15)
        assert not engine.sigma_hat.numpy().any()  # the estimate is not in the rollouts
        tau = out[OUT_TAU : OUT_TAU + 3]
        want = host.augment(CTBR(float(out[OUT_U]), out[OUT_RATE_F : OUT_RATE_F + 3]), x, tau)
        np.testing.assert_allclose(out[OUT_AUG], want.thrust_n, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out[OUT_AUG + 1 : OUT_AUG + 4], want.rate_b_radps, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out[OUT_AUG + 4 : OUT_AUG + 7], tau - host.tau_f, rtol=1e-12, atol=1e-15)
    # the sequence did excite the filters, and the command differs from the baseline's
    assert abs(host.fz_f) > 1e-3 and np.abs(host.tau_f).max() > 1e-4
    assert abs(out[OUT_AUG] - out[OUT_U]) > 1e-4


# every channel of the nested rollouts' model uncertainty on (a walk: each step its own draw)
UNCERTAIN = {"thrust_gain_std": 0.1, "mass_std": 0.1, "rate_w_std_radps": (0.2, 0.3, 0.1), "delay_std_s": 0.03,
             "uncertainty_process": "walk"}  # fmt: skip


@pytest.mark.parametrize(("samples", "rollouts", "uncertain"), [(7, 3, False), (100, 20, False), (9, 1, False),
                                                                 (30, 6, True)])  # fmt: skip
def test_split_samples_and_rollouts_equal_one_launch(samples: int, rollouts: int, uncertain: bool) -> None:
    params = VehicleParams()
    cfg = SAMPPIConfig(samples=samples, rollouts=rollouts, guidance="off", **(UNCERTAIN if uncertain else {}))  # type: ignore[arg-type]
    engines = {t: build_engine(cfg.model_copy(update={"cpu_threads": t}), params, "cpu", 5, 0.01) for t in (1, 2, 3)}
    x = hover_state(np.array([0.05, -0.05, 1.02]))
    ref = _ref(np.array([0.0, 0.0, 1.0]))
    aux = np.tile([params.hover_thrust_n + 0.2, 0.1, -0.1, 0.0], (cfg.horizon_steps, 1))
    outs: dict[int, list[np.ndarray]] = {t: [] for t in engines}
    for step in range(4):
        for t, e in engines.items():
            next_samples = e.samples_one_launch()
            outs[t].append(e.step(x, ref, np.zeros(6), aux if step >= 2 else None))
            snap = e.snapshot()
            if step < 2:  # with no guidance before or now, the samples are the nominal's and the seed's
                assert np.array_equal(snap["samples"], next_samples)
            assert np.array_equal(snap["costs"], e.costs_one_launch())
    for t in (2, 3):
        assert all(np.array_equal(a, b) for a, b in zip(outs[1], outs[t], strict=True))
    assert engines[2].cpu_threads == 2 and engines[3].cpu_threads == 3


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize("name", ["l1_mppi", "sa_mppi"])
def test_block_partials_equal_the_one_block(name: str, device: str) -> None:
    """CUDA runs the step's end over blocks of samples for a large K (post_partials: three
    launches) and as one block otherwise (post_kernel): the same step, the L1 input augmentation
    (l1_mppi) and the nested rollouts' statistics (sa_mppi) included. On the CPU (blocks of one
    sample) the first step's J_total, J_min and weights are bit for bit; the weighted sums add in
    another order, so U* and with it the next steps' samples differ by float32 rounding. On CUDA
    K is not a multiple of the blocks (lanes past K)."""
    params = VehicleParams()
    cuda = device != "cpu"
    cfg: L1MPPIConfig | SAMPPIConfig
    if name == "l1_mppi":
        cfg = L1MPPIConfig(samples=1300 if cuda else 150, rate_lpf_hz=20.0)
    else:
        cfg = SAMPPIConfig(samples=600 if cuda else 40, rollouts=5, gamma=0.3, guidance="off")
    block, parts = (build_engine(cfg, params, device, 4, 0.01, Launches(post_partials=p)) for p in (False, True))
    assert parts.part_min.shape[0] == -(-cfg.samples // parts.part_block) and block.part_min.shape[0] == 1
    xs = _states(8, seed=5)
    for e in (block, parts):
        e.reset(xs[0])
    ref = _ref(np.array([0.1, -0.2, 1.0]))
    for step, x in enumerate(xs):
        a = block.control(x, ref, None, observe=True).copy()
        b = parts.control(x, ref, None, observe=True).copy()
        np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-5)
        if step == 0:
            assert np.array_equal(block.total.numpy(), parts.total.numpy())
            assert block.min_cost.numpy()[0] == parts.min_cost.numpy()[0]
            if not cuda:  # CUDA's sums of J (the spread) add in another order
                assert np.array_equal(block.weights.numpy(), parts.weights.numpy())
        # a wrong J_min, sum or block would be off by far more than the rounding's 1e-4
        np.testing.assert_allclose(parts.weights.numpy(), block.weights.numpy(), rtol=1e-2, atol=1e-6)
        np.testing.assert_allclose(parts.wsum.numpy(), block.wsum.numpy(), rtol=1e-3)
        np.testing.assert_allclose(parts.usum.numpy(), block.usum.numpy(), rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(parts.nominal.numpy(), block.nominal.numpy(), rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize(
    ("samples", "rollouts", "sigma_u", "uncertain"),
    [(9, 1, None, False), (12, 4, None, False), (10, 3, (20.0, 9.0, 9.0, 9.0), False), (12, 4, None, True)],
)
def test_fused_sampling_draws_and_rolls_out_as_the_two_kernels(
    samples: int, rollouts: int, sigma_u: tuple[float, float, float, float] | None, uncertain: bool, device: str
) -> None:
    """CUDA draws each rollout's sample in its own thread (sample_rollout_kernel): the samples are
    sample_kernel's and the costs rollout_kernel's on them, guided or not, clamped to the input
    limits (the wide sigma_u case), with the nested rollouts' model uncertainty or not; on the CPU
    bit for bit, on CUDA to float32 rounding (nvcc may fuse multiply-adds differently in the two
    kernels)."""
    params = VehicleParams()
    over: dict[str, object] = {} if sigma_u is None else {"sigma_u": sigma_u}
    if uncertain:
        over.update(UNCERTAIN)
    cfg = SAMPPIConfig(samples=samples, rollouts=rollouts, guidance="off", cpu_threads=1, **over)  # type: ignore[arg-type]
    fused = build_engine(cfg, params, device, 6, 0.01, Launches(fused_sampling=True, fused_prepare=False))
    two = build_engine(cfg, params, device, 6, 0.01, Launches(fused_sampling=False))
    x = hover_state(np.array([0.05, -0.05, 1.02]))
    ref = _ref(np.array([0.0, 0.0, 1.0]))
    aux = np.tile([params.hover_thrust_n + 0.2, 0.1, -0.1, 0.0], (cfg.horizon_steps, 1))
    same = np.array_equal if device == "cpu" else lambda a, b: np.allclose(a, b, rtol=2e-6, atol=1e-7)
    hi = np.array([params.collective_max_n, *[np.inf] * 3])
    for step in range(4):
        # this step's samples from sample_kernel, before the step draws them (the step before
        # gave the same guidance, so the same inputs, except at step 2 where it starts)
        want_samples = fused.samples_one_launch()
        fused.samples.fill_(float("nan"))  # the step must write every sample itself
        u_aux = aux if step >= 2 else None
        fused.step(x, ref, np.zeros(6), u_aux)
        got_samples, got_costs = fused.samples.numpy().copy(), fused.costs.numpy().copy()
        assert np.isfinite(got_samples).all()
        if step != 2:
            assert same(got_samples, want_samples)
        assert same(got_costs, fused.costs_scalar())
        two.step(x, ref, np.zeros(6), u_aux)
        if step == 0:  # the same engines: the same step (later, their nominals part by rounding)
            assert same(got_samples, two.samples.numpy())
            np.testing.assert_allclose(got_costs, two.costs.numpy(), rtol=2e-6)
        assert np.ptp(got_costs) > 0 and np.ptp(got_samples[2:, :, 0]) > 0.1
        if sigma_u is not None:  # the clamp is exercised: samples at the thrust limit and at 0
            assert (got_samples[..., 0] == 0.0).any() and (got_samples[..., 0] == hi[0]).any()


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize(
    ("name", "samples", "rollouts"),
    [("sa_mppi", 2, 3), ("sa_mppi", 12, 4), ("l1_mppi", 9, 1), ("sa_mppi_uncertain", 12, 4)],
)
def test_fused_prepare_gives_the_step_of_prepare_kernel(name: str, samples: int, rollouts: int, device: str) -> None:
    """prepare_rollout_kernel (each rollout thread reads the float64 inputs, computes the
    observer's sigma_hat without storing it, draws its disturbances; the step's end stores the
    observer's update) gives the step of prepare_kernel then sample_rollout_kernel: the observer
    in the step and alone first (the guidance's path), its first update (no reset state: sigma 0),
    guided steps and not, the L1 input augmentation (l1_mppi), fewer threads than x0's 13 and the
    N + 1 reference rows (2 x 3). The output stored straight into host memory (mapped_output, CUDA)
    is the copied one, bit for bit, also when the step returns as soon as it is there
    (early_output). The step's end over blocks of samples (post_partials) stores the observer's
    update on its lane too. On the CPU the two kernels give the same step bit for bit (both
    compose mppi_kernels.rollout_step); on CUDA they agree to float32 rounding: with the reference
    and w^l_i in registers instead of loaded, nvcc may contract multiply-adds differently; through
    Eq. (6) that grows step by step, so every step starts the engines from the same nominal,
    observer state, seed and sigma_hat (the unfused engine's) and compares that step alone."""
    params = VehicleParams(drag_n_per_mps=(0.1, 0.25, 0.05))
    cfg: L1MPPIConfig | SAMPPIConfig
    if name == "l1_mppi":
        cfg = L1MPPIConfig(samples=samples, l1=L1Config(mode="input"), rate_lpf_hz=20.0, cpu_threads=1)
    else:
        over = UNCERTAIN if name == "sa_mppi_uncertain" else {}
        cfg = SAMPPIConfig(samples=samples, rollouts=rollouts, gamma=0.3, guidance="off", rate_lpf_hz=20.0, **over)  # type: ignore[arg-type]
    choices = [
        Launches(fused_prepare=True, mapped_output=True, early_output=False),
        Launches(fused_prepare=False, mapped_output=True, early_output=False),
        Launches(fused_prepare=True, mapped_output=False),
        Launches(fused_prepare=True, mapped_output=True, early_output=True),
        Launches(fused_prepare=True, mapped_output=True, early_output=False, post_partials=True),
    ]
    fused, two, copied, early, parts = (build_engine(cfg, params, device, 3, 0.01, c) for c in choices)
    assert fused.fused_prepare and not two.fused_prepare and fused.cpu_threads == 1
    assert fused.mapped_output == (device != "cpu") and not copied.mapped_output
    assert early.early_output == (device != "cpu") and not fused.early_output

    def same(a: np.ndarray, b: np.ndarray) -> None:
        if device == "cpu":
            np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)  # a lost observer update is off by > 1e-3

    ref = MPPIEngine.pva(
        np.linspace([0.0, 0.0, 1.0], [0.4, -0.3, 1.2], 11), np.tile([0.5, -0.4, 0.2], (11, 1)),
        np.tile([0.8, 0.3, -0.5], (11, 1)), np.linspace(0.0, 0.3, 11),
    )  # fmt: skip
    aux = np.tile([params.hover_thrust_n + 0.3, 0.2, -0.1, 0.05], (cfg.horizon_steps, 1))
    sigmas = []
    engines = (fused, two, copied, early, parts)
    for step, x in enumerate(_states(9, seed=7)):
        state = {b: getattr(two, b).numpy().copy() for b in ("nominal", "ustar", "obs", "seed", "sigma_hat")}
        for e in (*engines[2:], fused):
            for b, v in state.items():
                getattr(e, b).assign(v)
        if step % 3 == 1:
            sig = [e.observe(x) for e in engines]
            same(sig[0], sig[1])
            for s in sig[2:]:
                np.testing.assert_array_equal(s, sig[0])
        u_aux = aux if step >= 4 else None
        outs = [e.control(x, ref, u_aux, observe=True).copy() for e in engines]
        same(outs[0], outs[1])
        np.testing.assert_allclose(outs[4], outs[0], rtol=1e-3, atol=1e-5)  # the sums add in another order
        same(parts.obs.numpy(), fused.obs.numpy())
        np.testing.assert_array_equal(outs[2], outs[0])
        np.testing.assert_array_equal(outs[3], outs[0])
        for buf in ("samples", "costs", "obs", "sigma_hat", "x0", "ref", "aux", "use_aux", "w_f", "w_t", "w_k", "w_r",
                    "u_before", "nominal"):  # fmt: skip
            same(getattr(fused, buf).numpy(), getattr(two, buf).numpy())
        sigmas.append(outs[0][OUT_SIGMA : OUT_SIGMA + 6])
        assert np.ptp(fused.costs.numpy()) > 0
    assert not np.any(sigmas[0]) and np.abs(sigmas[-1]).max() > 1e-3  # the first update, then an estimate
    assert np.abs(fused.ref.numpy()[:, 7:10]).max() > 1e-2  # the reference attitude is not level
    if rollouts > 1:
        assert np.abs(fused.w_f.numpy()).max() > 0
    if name == "sa_mppi_uncertain":  # each rollout's own draw, a walk along the horizon
        w_k = fused.w_k.numpy()
        assert w_k.shape == (rollouts, cfg.horizon_steps, 3) and np.ptp(w_k[:, 0]) > 0 and np.ptp(w_k[0, :]) > 0


@pytest.mark.parametrize("machine", ["x86_64", "AMD64", "aarch64"])
def test_the_devices_launch_defaults(machine: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """On CUDA the output is mapped into host memory (BENCHMARKS.md, the H100s on 2026-12-21); the
    early return and the fused prepare are off, on any host; on the CPU none of them. Set choices
    stand; early_output follows a mapped_output turned off; an early return by default would be
    taken on x86-64 hosts only."""
    import platform

    from controller import mppi_launches
    from controller.mppi_launches import early_output_host

    monkeypatch.setattr(platform, "machine", lambda: machine)
    x86 = machine != "aarch64"
    assert early_output_host() == x86
    cuda = Launches().resolved(cuda=True, partials=True)
    assert cuda == Launches(fused_sampling=True, fused_prepare=False, post_partials=True, mapped_output=True,
                            early_output=False)  # fmt: skip
    assert Launches().resolved(cuda=False, partials=False) == Launches(
        fused_sampling=False, fused_prepare=False, post_partials=False, mapped_output=False, early_output=False
    )
    off = Launches(mapped_output=False).resolved(cuda=True, partials=False)
    assert off.mapped_output is False and off.early_output is False
    assert Launches(early_output=True).resolved(cuda=True, partials=False).early_output is True
    assert Launches(early_output=True).resolved(cuda=False, partials=False).early_output is False
    assert Launches(fused_prepare=True).resolved(cuda=True, partials=False).fused_prepare is True
    monkeypatch.setattr(mppi_launches, "EARLY_OUTPUT_DEFAULT", True)
    assert Launches().resolved(cuda=True, partials=False).early_output is x86
    assert Launches(mapped_output=False).resolved(cuda=True, partials=False).early_output is False


def test_a_config_launches_choice_reaches_the_engine() -> None:
    """The controller config's `launches` (a scenario's `controller: {launches: {...}}`, `sampi
    bench controllers --launch`) sets the engine's launch choices; unset ones take the device's
    defaults, an unknown one is refused."""
    params = VehicleParams()
    base = SAMPPIConfig(samples=4, rollouts=2, guidance="off")
    plain = build_engine(base, params, "cpu", 1, 0.01)
    assert plain.launches == Launches(
        fused_sampling=False, fused_prepare=False, post_partials=False, mapped_output=False, early_output=False
    )
    cfg = SAMPPIConfig(samples=4, rollouts=2, guidance="off", launches=Launches(fused_prepare=True))
    fused = build_engine(cfg, params, "cpu", 1, 0.01)
    assert fused.fused_prepare and fused.fused_sampling and not fused.mapped_output
    cfg = SAMPPIConfig.model_validate({"samples": 4, "launches": {"post_partials": True}})
    assert build_engine(cfg, params, "cpu", 1, 0.01).post_partials
    with pytest.raises(ValueError, match=r"launches\.fused_prepre"):
        SAMPPIConfig.model_validate({"launches": {"fused_prepre": True}})


def _robust(samples: int, rollouts: int, gamma: float, device: str, post_partials: bool, **kw: object) -> MPPIEngine:
    cfg = SAMPPIConfig.model_validate(
        {"samples": samples, "rollouts": rollouts, "gamma": gamma, "guidance": "off", "cost_scale": "robust", **kw}
    )
    return build_engine(cfg, VehicleParams(), device, 2, 0.01, Launches(post_partials=post_partials))


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize("post_partials", [False, True])
@pytest.mark.parametrize(
    ("samples", "samples_cuda", "q"), [(100, 1300, 0.5), (37, 300, 0.9), (2, 2, 0.5), (41, 41, 0.1)]
)
def test_robust_scale_is_numpys_quantile_of_the_mean_costs_excess(
    samples: int, samples_cuda: int, q: float, post_partials: bool, device: str
) -> None:
    """cost_scale robust: the step's end (post_kernel's one block, or the blocks of post_partials:
    on CUDA several of 256 samples, lanes past K) computes the scale as numpy.quantile(J-bar -
    J-bar_min, scale_quantile) over the K samples, with ties (copied samples, the minimum's too) and
    samples whose rollouts blew up (J-bar inf or NaN, read as 3e38 as J_total is), and Eq. (6)'s weights as
    exp(-tau (J_total - J_total_min) / scale) on it."""
    K = samples_cuda if device != "cpu" else samples
    L = 3
    e = _robust(K, L, 0.7, device, post_partials, scale_quantile=q)
    tau = e.spread_tau
    assert tau == pytest.approx(1e-3 / 1e-4)
    rng = np.random.default_rng(K)
    for trial in range(3):
        costs = rng.gamma(2.0, 3.0, size=(K, L)).astype(np.float32)
        if K > 4:
            costs[K // 2] = costs[0]  # a tie, the minimum's sample's where it is the minimum
            costs[K // 3] = costs[K // 4]
            costs[1] = costs[1].min()  # no variance: its J-bar is its minimum, often the least
            if trial == 1:
                costs[K - 1, 0] = np.inf
            if trial == 2:  # a fifth of the samples blew up: the 0.9-quantile is among them
                costs[-(K // 5) :, 1] = np.nan
        got = e.step_end_of(costs.ravel())
        mean = got["mean"]
        np.testing.assert_allclose(mean, costs.mean(1), rtol=1e-5)  # (the inf sample: inf both)
        finite = np.where(np.isfinite(mean), mean, np.float32(3e38))
        want = np.quantile(finite - finite.min(), q)
        np.testing.assert_allclose(got["scale"][0], want, rtol=2e-6)
        total = got["total"]
        with np.errstate(over="ignore"):  # in float32 as the kernel: tau 3e38 is inf (a weight of 0)
            want_w = np.exp(-(np.float32(tau) * (total - total.min())) / got["scale"][0])
        np.testing.assert_allclose(got["weights"], want_w, rtol=2e-5, atol=1e-30)
        np.testing.assert_allclose(got["wsum"][0], want_w.sum(), rtol=1e-5)
        assert want > 0


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
@pytest.mark.parametrize("post_partials", [False, True])
def test_robust_scale_does_not_move_with_gamma_and_gamma_0_weighs_the_mean_cost_alone(
    post_partials: bool, device: str
) -> None:
    """The robust scale is J-bar's: on the same samples it is the same at gamma 2 as at gamma 0,
    bit for bit, where the spread's (the mean excess of J_total = J-bar + gamma S) grows with
    gamma; at gamma 0 the weights are a function of J-bar alone: two sets of rollouts with the same
    means and other variances weigh the samples the same, bit for bit (costs on a 1/64 grid, so
    the float32 means are exact whatever the order of the sums); at gamma 2 they do not."""
    K = 300 if device != "cpu" else 60
    L = 4
    rng = np.random.default_rng(8)
    mean = rng.integers(64, 64 * 40, size=K) / 64.0
    dev = [rng.integers(0, 64 * 3, size=K) / 64.0, rng.integers(0, 64 * 3, size=K) / 64.0]
    sign = np.array([1.0, -1.0, 1.0, -1.0])
    costs = [(mean[:, None] + d[:, None] * sign[None, :]).ravel() for d in dev]  # per sample: m +- d
    got = {g: [_robust(K, L, g, device, post_partials).step_end_of(c) for c in costs] for g in (0.0, 2.0)}
    for g in (0.0, 2.0):
        for r in got[g]:
            np.testing.assert_array_equal(r["mean"], mean.astype(np.float32))
            np.testing.assert_array_equal(r["scale"], got[0.0][0]["scale"])
    np.testing.assert_array_equal(got[0.0][0]["weights"], got[0.0][1]["weights"])
    assert not np.allclose(got[2.0][0]["weights"], got[2.0][1]["weights"], rtol=1e-2)  # S acts at gamma 2
    assert not np.allclose(got[2.0][0]["weights"], got[0.0][0]["weights"], rtol=1e-2)
    # the spread's scale, on the same samples, moves with gamma (what robust is for)
    spread = {}
    for g in (0.0, 2.0):
        cfg = SAMPPIConfig(samples=K, rollouts=L, gamma=g, guidance="off")
        r = build_engine(cfg, VehicleParams(), device, 2, 0.01, Launches(post_partials=post_partials)).step_end_of(
            costs[0]
        )
        spread[g] = float(r["scale"][0])
        np.testing.assert_allclose(spread[g], r["total"].mean() - r["total"].min(), rtol=1e-5)
    assert spread[2.0] > 1.2 * spread[0.0]


@pytest.mark.parametrize("cost_scale", ["spread", "robust"])
def test_the_diagnostics_record_the_steps_cost_scale(cost_scale: str) -> None:
    """SampleDiagnostics' cost_scale (telemetry) and cost_scale_median (summary.json) are the
    scale the step's end used: the spread (mean J_total - min) or the robust quantile."""
    from controller.mppi import SampleDiagnostics

    cfg = SAMPPIConfig(samples=30, rollouts=4, gamma=0.5, guidance="off", cost_scale=cost_scale)  # type: ignore[arg-type]
    e = build_engine(cfg, VehicleParams(), "cpu", 4, 0.01)
    diag = SampleDiagnostics(e, cfg.samples)
    x = hover_state(np.array([0.05, -0.05, 1.02]))
    scales = []
    for _ in range(3):
        e.step(x, _ref(np.array([0.0, 0.0, 1.0])), np.zeros(6), None)
        diag.record(guided=False)
        mean, total = e.mean.numpy(), e.total.numpy()
        want = np.quantile(mean - mean.min(), 0.5) if cost_scale == "robust" else total.mean() - total.min()
        assert diag.last["cost_scale"] == pytest.approx(float(want), rel=1e-5)
        scales.append(diag.last["cost_scale"])
    assert diag.summary()["cost_scale_median"] == pytest.approx(float(np.median(scales)))


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
def test_consecutive_seeds_never_draw_one_steps_samples(device: str) -> None:
    """A step's samples are rand_init(key, offset): the key of seed s at step t is a hash of (s, t),
    so seed s + 1 never flies seed s's samples one step later (key s + t did: a suite's consecutive
    seeds shared their sampling noise, shifted by a control period); reset starts the same keys."""
    params = VehicleParams()
    cfg = SAMPPIConfig(samples=16, rollouts=2, guidance="off")
    engines = [build_engine(cfg, params, device, seed=s, control_dt_s=0.01) for s in (7, 8)]
    x0, ref = hover_state(np.array([0.0, 0.0, 1.0])), _ref(np.array([0.0, 0.0, 1.0]))

    def keys(e: MPPIEngine, steps: int) -> list[int]:
        e.reset(x0)
        out = [int(e.seed.numpy()[0])]
        for _ in range(steps):
            e.step(x0, ref, np.zeros(6), None)
            out.append(int(e.seed.numpy()[0]))
        return out

    a, b = (keys(e, 30) for e in engines)
    assert len(set(a)) == len(a) and not set(a) & set(b), (a[:4], b[:4])
    assert keys(engines[0], 30) == a  # the same seed draws the same keys again
