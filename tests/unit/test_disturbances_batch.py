"""The disturbances for B vehicles in lockstep (harness.disturbances_batch, built by
harness.disturbances.batch_disturbances), on Warp's CPU device and on CUDA (tests/conftest.py's
`device`: every test that launches the kernels; the refusals are the builder's, before any device).

The deterministic ones (wind, fan_gust on its schedule, body_force, force_pulses with the local
executor's own pulse times) against the single flight's Combined effect value for value along a
path: float32 effects against float64, within 2e-5 (m/s, N, N m; the fan's geometry from float32
positions moves its jet speed by ~1e-6 relative, the effect's rounding is ~5e-7 at 4 m/s); the time
comparisons are float64 on both sides, so every schedule edge falls on the same plant step. The
noise ones statistically (bounds stated at each test), their streams per vehicle and seed. The CUDA
cases hold the same tolerances and bounds (the references are float64 on the host; a stream is
compared bit for bit only with itself, on the same device)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from harness.core import STATE_NAMES, VehicleParams, allocation_matrix, hover_state  # noqa: E402
from harness.core.batch import BatchBuildError  # noqa: E402
from harness.disturbances import DISTURBANCES, Dryden, batch_disturbances, make_disturbances  # noqa: E402

DEVICE = "cpu"


def cfg(**fields: Any) -> Any:
    return DISTURBANCES.config_from(fields)


def fly(slots: list[Any], states: np.ndarray, dt_s: float, alive: np.ndarray | None = None,
        effect0: float = 0.0, *, device: str) -> np.ndarray:  # fmt: skip
    """Each slot's add at clock k = 0..S-1 on states (S, B, 13): the summed effects (S, B, 9)."""
    n_steps, b = states.shape[:2]
    clock = wp.zeros(1, dtype=wp.int32, device=device)
    state = wp.zeros((b, len(STATE_NAMES)), dtype=wp.float32, device=device)
    live = wp.array(np.ones(b, np.int32) if alive is None else alive.astype(np.int32), dtype=wp.int32, device=device)
    effect = wp.zeros((b, 9), dtype=wp.float32, device=device)
    out = np.zeros((n_steps, b, 9))
    for k in range(n_steps):
        clock.fill_(k)
        state.assign(states[k].astype(np.float32))
        effect.fill_(effect0)
        for slot in slots:
            slot.add(clock, dt_s, state, live, effect)
        out[k] = effect.numpy()
    return out


def hovering(b: int, n_steps: int, heights_m: np.ndarray | None = None) -> np.ndarray:
    x = np.tile(hover_state(np.zeros(3)), (n_steps, b, 1))
    if heights_m is not None:
        x[:, :, 2] = heights_m[None, :]
    return x


def path(b: int, n_steps: int, dt_s: float) -> np.ndarray:
    """Vehicles flying curves across the fans' jets (position, velocity, a turning attitude)."""
    t = np.arange(n_steps)[:, None] * dt_s
    k = np.arange(b)[None, :]
    x = np.zeros((n_steps, b, 13))
    x[:, :, 0] = 0.6 * np.sin(1.3 * t + k) - 0.1 * k
    x[:, :, 1] = -0.5 + 1.4 * t + 0.2 * k
    x[:, :, 2] = 1.0 + 0.3 * np.cos(2.0 * t)
    x[:, :, 3] = 0.78 * np.cos(1.3 * t + k)
    x[:, :, 4] = 1.4
    x[:, :, 5] = -0.6 * np.sin(2.0 * t)
    x[:, :, 6], x[:, :, 9] = np.cos(0.2 * t + 0.1 * k), np.sin(0.2 * t + 0.1 * k)
    return x


FAN_A = {"type": "fan_gust", "pos_w_m": [0.0, -1.0, 1.0], "dir_w": [0.1, 2.0, 0.0], "on_s": [[0.2, 0.9], [1.2, 1.6]]}
FAN_B = {"type": "fan_gust", "pos_w_m": [0.3, -2.0, 0.8], "dir_w": [0.0, 1.0, 0.3], "outlet_speed_mps": 6.0,
         "core_length_m": 0.8, "spread_rad": 0.5, "start_s": 0.3}  # fmt: skip
DETERMINISTIC = [
    [
        cfg(type="wind", vel_w_mps=[1.0, -2.0, 0.5], start_s=0.5),
        cfg(**FAN_A),
        cfg(type="body_force", force_b_n=[0.0, 0.0, -1.5], torque_b_nm=[0.01, 0.0, -0.02], start_s=1.0),
        cfg(type="force_pulses", force_b_n=[0.5, 0.0, -3.0], rate_hz=3.0, width_s=0.1, start_s=0.1, end_s=2.2),
    ],
    [
        cfg(type="force_pulses", force_b_n=[0.0, 1.0, 0.0], rate_hz=5.0, width_s=0.05),
        cfg(**FAN_B),
        cfg(type="wind", vel_w_mps=[0.0, 3.0, 0.0]),
        cfg(type="wind", vel_w_mps=[0.5, 0.0, 0.0], start_s=1.0),
    ],
    [],
    [cfg(type="body_force", torque_b_nm=[0.0, 0.02, 0.0]), cfg(**FAN_A), cfg(type="body_force", force_b_n=[2, 0, 0])],
]


def test_the_deterministic_ones_give_the_single_flights_effect_value_for_value(
    params: VehicleParams, device: str
) -> None:
    dt, n_steps = 2e-3, 1500  # 3 s
    heavy = params.model_copy(update={"mass_kg": 1.2, "arm_length_m": 0.12})
    vehicles = [params, heavy, params, heavy]
    seeds = [11, 12, 13, 11]
    slots = batch_disturbances(DETERMINISTIC, vehicles, seeds, device, duration_s=n_steps * dt)
    # (wind, 0), (fan_gust, 0), (body_force, 0), (force_pulses, 0), (wind, 1), (body_force, 1)
    assert len(slots) == 6
    x = path(4, n_steps, dt)
    got = fly(slots, x, dt, device=device)
    want = np.zeros_like(got)
    for b, (cfgs, p, seed) in enumerate(zip(DETERMINISTIC, vehicles, seeds, strict=True)):
        single = make_disturbances(cfgs, p, seed)
        for k in range(n_steps):
            e = single.effect(k * dt, x[k, b].astype(np.float32).astype(float))
            want[k, b] = np.concatenate([e.force_b_n, e.torque_b_nm, e.air_vel_w_mps])
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)
    # not vacuous: the pulses come and go (several of each vehicle's), the fan blows on its schedule
    for b, col in ((0, 0), (1, 1)):  # the pulses' own force columns
        assert np.count_nonzero(np.diff((want[:, b, col] != 0).astype(int)) == 1) >= 3, b
    t = np.arange(n_steps) * dt
    blowing = ((t >= 0.2) & (t < 0.9)) | ((t >= 1.2) & (t < 1.6))
    fan = np.linalg.norm(want[:, 3, 6:9], axis=1)  # vehicle 3: fan A alone in the air
    assert (fan[blowing] > 0.1).all() and (fan[~blowing] == 0).all()
    assert np.abs(got[:, 2]).max() == 0.0  # the vehicle without disturbances gets nothing


def test_force_pulses_need_an_end_or_the_flights_duration(params: VehicleParams) -> None:
    pulses = [[cfg(type="force_pulses", force_b_n=[0.0, 0.0, -1.0])]]
    with pytest.raises(BatchBuildError, match="force_pulses: end_s"):
        batch_disturbances(pulses, [params], [0], DEVICE)


def test_a_type_without_a_batched_builder_is_refused_naming_it(
    params: VehicleParams, monkeypatch: pytest.MonkeyPatch
) -> None:
    entries = DISTURBANCES._entries
    monkeypatch.setitem(entries, "body_force", dataclasses.replace(entries["body_force"], batch=None))
    with pytest.raises(BatchBuildError, match="'body_force' cannot fly in a batch"):
        batch_disturbances(DETERMINISTIC, [params] * 4, [1, 2, 3, 4], DEVICE, duration_s=1.0)


def test_a_dead_vehicles_row_is_left_alone(params: VehicleParams, device: str) -> None:
    every = [*DETERMINISTIC[0], cfg(type="actuator_noise"), cfg(type="process_noise"),
             cfg(type="dryden", severity="light")]  # fmt: skip
    slots = batch_disturbances([every, every], [params] * 2, [1, 2], device)
    got = fly(slots, path(2, 700, 2e-3), 2e-3, alive=np.array([1, 0]), effect0=7.0, device=device)
    assert (got[:, 1] == 7.0).all() and (got[:, 0] != 7.0).any()


def _noise(params: VehicleParams, n_steps: int, device: str,
           **kw: Any) -> tuple[np.ndarray, list[VehicleParams], list[Any]]:  # fmt: skip
    """Eight vehicles, two airframes, two stds, the last two seeded alike: (S, 8, 6) wrenches."""
    wide = params.model_copy(update={"arm_length_m": 0.15, "torque_constant_m": 0.03})
    vehicles = [params, wide] * 4
    cfgs = [[cfg(**{**kw, **({"std_n": 0.1 + 0.1 * (b % 3)} if kw["type"] == "actuator_noise" else
                            {"force_std_n": 0.02 * (1 + b % 3), "torque_std_nm": 2e-4 * (1 + b % 2)})})]
            for b in range(8)]  # fmt: skip
    cfgs[7] = cfgs[5]
    slots = batch_disturbances(cfgs, vehicles, [0, 1, 2, 3, 4, 5, 6, 5], device)
    return fly(slots, hovering(8, n_steps), 1e-3, device=device)[:, :, :6], vehicles, cfgs


@pytest.mark.parametrize("kind", ["actuator_noise", "process_noise"])
def test_wrench_noise_has_its_covariance_and_a_stream_per_vehicle_and_seed(
    params: VehicleParams, kind: str, device: str
) -> None:
    """Over 3,000 steps of each vehicle: each component's std within 6 % of the single flight's
    (its allocation and stds; the sampling error is ~1.3 %), its mean within 0.08 std, correlations
    (across components, between steps, between vehicles) within 0.08 of the expected (~0.018 by
    chance); the two vehicles of one seed and config draw the same stream."""
    w, vehicles, cfgs = _noise(params, 3000, device, type=kind)
    for b in range(7):
        c = cfgs[b][0]
        if kind == "actuator_noise":
            a = allocation_matrix(vehicles[b])
            cov = np.zeros((6, 6))
            rows = np.zeros((6, 4))
            rows[2], rows[3:] = a[0], a[1:]
            cov = c.std_n**2 * rows @ rows.T
        else:
            cov = np.diag([c.force_std_n**2] * 3 + [c.torque_std_nm**2] * 3)
        std = np.sqrt(np.diag(cov))
        on = std > 0
        wb = w[:, b, on]
        np.testing.assert_allclose(wb.std(axis=0), std[on], rtol=0.06)
        assert np.all(np.abs(wb.mean(axis=0)) < 0.08 * std[on])
        assert (w[:, b, ~on] == 0).all()
        corr = np.corrcoef(wb.T)
        np.testing.assert_allclose(corr, cov[np.ix_(on, on)] / np.outer(std[on], std[on]), atol=0.08)
        lag1 = [np.corrcoef(wb[:-1, i], wb[1:, i])[0, 1] for i in range(wb.shape[1])]
        assert np.all(np.abs(lag1) < 0.08), lag1  # a fresh draw each step
    z = w[:, :7, 2] / w[:, :7, 2].std(axis=0)
    cross = np.corrcoef(z.T)[np.triu_indices(7, 1)]
    assert np.all(np.abs(cross) < 0.08)  # no stream shared between vehicles
    assert np.array_equal(w[:, 7], w[:, 5])  # the same seed and config: the same stream


def test_noise_waits_for_its_start(params: VehicleParams, device: str) -> None:
    slots = batch_disturbances([[cfg(type="process_noise", start_s=0.05)]], [params], [3], device)
    w = fly(slots, hovering(1, 100), 1e-3, device=device)
    assert (w[:50] == 0).all() and (w[50:, 0, :6] != 0).all()


def _dryden(params: VehicleParams, heights_m: np.ndarray, n_steps: int, dt_s: float, seeds: list[int],
            device: str, **kw: Any) -> np.ndarray:  # fmt: skip
    b = len(heights_m)
    slots = batch_disturbances([[cfg(type="dryden", **kw)]] * b, [params] * b, seeds, device)
    return fly(slots, hovering(b, n_steps, heights_m), dt_s, device=device)[:, :, 6:9]


def test_dryden_has_mil_f_8785c_amplitudes_at_every_height(params: VehicleParams, device: str) -> None:
    """600 vehicles at each of 1 m (clipped to 10 ft), 60 m and 1000 m (clipped to 1000 ft): at the
    first step (the stationary draw) the std of u, v, w over the vehicles within 10 % of
    Dryden.scales' sigma (sampling error ~3 %), the mean within 0.15 sigma of the wind (~0.04)."""
    heights = np.repeat([1.0, 60.0, 1000.0], 600)
    mean = np.array([4.0, 3.0, 0.0])
    air = _dryden(params, heights, 1, 1e-2, list(range(1800)), device, mean_wind_w_mps=mean.tolist(),
                  severity="moderate")  # fmt: skip
    single = Dryden(cfg(type="dryden", mean_wind_w_mps=mean.tolist(), severity="moderate"), params,
                    np.random.default_rng(0))  # fmt: skip
    for i, h in enumerate((1.0, 60.0, 1000.0)):
        sigma = single.scales(h)[0]
        turb = (air[0, 600 * i : 600 * (i + 1)] - mean) @ single.axes  # (u, v, w)
        np.testing.assert_allclose(turb.std(axis=0), sigma, rtol=0.1)
        assert np.all(np.abs(turb.mean(axis=0)) < 0.15 * sigma)


def test_dryden_decorrelates_over_its_correlation_times(params: VehicleParams, device: str) -> None:
    """600 vehicles hovering at 1 m (10 ft) in a 5 m/s wind, light turbulence (W20 1 m/s: the
    airspeed stays within ~5 % of 5 m/s): the correlation over the vehicles between the first step
    and a lag is exp(-lag V / L) within 0.08 (~0.03 by chance), L = L_u, L_u / 2, L_w (0.2 s for w,
    2 s for u and v: rho 0.65, 0.42, 0.52), and the std is kept (within 10 %)."""
    dt = 1e-2
    air = _dryden(params, np.ones(600), 201, dt, list(range(600)), device, mean_wind_w_mps=[5.0, 0.0, 0.0],
                  wind_speed_20ft_mps=1.0)  # fmt: skip
    single = Dryden(cfg(type="dryden", mean_wind_w_mps=[5.0, 0.0, 0.0], wind_speed_20ft_mps=1.0), params,
                    np.random.default_rng(0))  # fmt: skip
    sigma, length = single.scales(1.0)
    turb = (air - [5.0, 0.0, 0.0]) @ single.axes
    for i, lag in ((0, 200), (1, 200), (2, 20)):
        rho = np.corrcoef(turb[0, :, i], turb[lag, :, i])[0, 1]
        assert rho == pytest.approx(np.exp(-lag * dt * 5.0 / length[i]), abs=0.08), i
        assert turb[lag, :, i].std() == pytest.approx(sigma[i], rel=0.1), i


def test_dryden_flies_the_local_executors_statistics(params: VehicleParams, device: str) -> None:
    """Moderate turbulence in a 5 m/s wind at 1 m: sigma_u (3 m/s) is not small beside the wind,
    and the airspeed it leaves sets the decay (Dryden.effect), so u's mean drifts below zero (more
    time is spent where the airspeed is low). 600 vehicles of the batch against 600 single flights
    (make_disturbances, other seeds), 6 s at 0.1 s: at 3 s and at 6 s each component's means within
    3.5 standard errors of their difference, the stds within 12 % (~4 % by chance); and the drift is
    there (the batch's u mean > 4 standard errors below zero at 6 s)."""
    dt, n_steps, b = 0.1, 61, 600
    kw: dict[str, Any] = {"mean_wind_w_mps": [4.0, 3.0, 0.0], "severity": "moderate"}
    air = _dryden(params, np.ones(b), n_steps, dt, list(range(b)), device, **kw)
    x = hover_state(np.zeros(3))
    x[2] = 1.0
    ref = np.zeros_like(air)
    for v in range(b):
        d = make_disturbances([cfg(type="dryden", **kw)], params, 10_000 + v)
        for k in range(n_steps):
            ref[k, v] = d.effect(k * dt, x).air_vel_w_mps
    axes = Dryden(cfg(type="dryden", **kw), params, np.random.default_rng(0)).axes
    tb, tr = (air - kw["mean_wind_w_mps"]) @ axes, (ref - kw["mean_wind_w_mps"]) @ axes
    for k in (30, 60):
        se = np.sqrt((tb[k].var(axis=0) + tr[k].var(axis=0)) / b)
        assert np.all(np.abs(tb[k].mean(axis=0) - tr[k].mean(axis=0)) < 3.5 * se), k
        np.testing.assert_allclose(tb[k].std(axis=0) / tr[k].std(axis=0), 1.0, atol=0.12)
    assert tb[60, :, 0].mean() < -4 * tb[60, :, 0].std() / np.sqrt(b)


def test_dryden_streams_are_per_seed_and_replay_after_reset(params: VehicleParams, device: str) -> None:
    heights = np.ones(3)
    a = _dryden(params, heights, 50, 1e-2, [5, 5, 6], device, severity="light")
    assert np.array_equal(a[:, 0], a[:, 1]) and not np.allclose(a[:, 0], a[:, 2])
    slots = batch_disturbances([[cfg(type="dryden", severity="light")]] * 3, [params] * 3, [5, 5, 6], device)
    first = fly(slots, hovering(3, 50), 1e-2, device=device)
    slots[0].reset()
    assert np.array_equal(fly(slots, hovering(3, 50), 1e-2, device=device), first)
    assert np.array_equal(first[:, :, 6:9], a)


def test_harness_disturbances_import_without_warp(root: Path) -> None:
    code = ("import sys; sys.modules['warp'] = None\n"
            "from harness.disturbances import DISTURBANCES\n"
            "assert all(DISTURBANCES[n].batch is not None for n in DISTURBANCES.names())\n"
            "assert 'harness.disturbances_batch' not in sys.modules\n")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=120)
    assert proc.returncode == 0, proc.stderr


CUDA_SCRIPT = """
import sys
import warp as wp
from harness import disturbances_batch as db
try:
    out = wp.compile_aot_module(db, arch=90, module_dir=sys.argv[1], use_ptx=True)
except Exception as e:  # a Warp build without CUDA: nothing to check here
    if "CUDA" in str(e) and ("support" in str(e) or "not" in str(e)):
        print("NO-CUDA-BUILD", e)
        sys.exit(0)
    raise
"""


def test_the_kernels_compile_for_cuda(root: Path, tmp_path: Path) -> None:
    """What a CPU-only CI can check of the CUDA path: NVRTC builds every kernel for the H100 (sm_90)."""
    proc = subprocess.run([sys.executable, "-c", CUDA_SCRIPT, str(tmp_path)], capture_output=True, text=True,
                          cwd=root, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    if "NO-CUDA-BUILD" in proc.stdout:
        pytest.skip(proc.stdout.strip())
    ptx = list(tmp_path.glob("*.sm90.ptx"))
    assert len(ptx) == 1, proc.stdout
    text = ptx[0].read_text()
    for kernel in ("constant_kernel", "fan_kernel", "pulses_kernel", "gaussian_wrench_kernel", "dryden_kernel"):
        assert f".entry {kernel}" in text or f"{kernel}_" in text, kernel
