"""The batched rig (harness.rig.batch) against SimRig, part for part, on Warp's CPU device and on
CUDA (tests/conftest.py's `device`; the same tolerances against the same float64 SimRig): B
vehicles of different rigs and seeds are driven with the same truth and commands as each one's
SimRig (harness.runner.fly's order: seen at the tick, issue, then per plant step the effect, the
command the plant flies, after_step), and each value the batch gives is compared with the single
rig's. The random draws are the single rig's own streams (drawn on the host at build), so the noisy
parts agree value for value too. And the delay compensation (harness.delay_batch) against
controller.delay.DelayCompensated around px4_pid.

Tolerances (float32 on the device against SimRig's float64; the largest differences seen in
brackets): the seen state 1e-6 (1.1e-7), 5e-5 with finite-difference velocities (1.7e-5: float32
positions over a 4 ms age), the command the plant flies 1e-6 N, N m or rad/s (2e-8), the actuation's
wrench 2e-6 N (6.6e-7); the delay compensation's commands 2e-5 (4.3e-6)."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from harness.core import CTBR, RATE, RateGains, Wrench, hover_state  # noqa: E402
from harness.rig import RigConfig, SimRig  # noqa: E402
from harness.rig.batch import SimRigBatch  # noqa: E402
from harness.scenario_io import load_rig, load_vehicle  # noqa: E402

PLANT_DT, CONTROL_DT, SUB = 0.001, 0.01, 10
N_TICKS = 60


def truth(j: int, b: int) -> np.ndarray:
    """A smooth made-up flight (push index j of vehicle b): the rig never looks at its physics."""
    t = j * PLANT_DT
    x = np.zeros(13)
    x[0:3] = [np.sin(t + b), 0.5 * np.cos(2 * t), 1.0 + 0.1 * t]
    x[3:6] = [np.cos(t + b), -np.sin(2 * t), 0.1]
    a = 0.3 * np.sin(1.5 * t) + 0.1 * b
    x[6:10] = [np.cos(a / 2), 0.0, np.sin(a / 2) * 0.6, np.sin(a / 2) * 0.8]
    x[10:13] = [0.4 * np.sin(3 * t), -0.2 * np.cos(t), 0.3 * np.sin(5 * t + b)]
    return x


def command(k: int, b: int) -> np.ndarray:
    return np.array([7.0 + 0.5 * np.sin(0.3 * k + b), 0.3 * np.sin(0.2 * k), -0.2 * np.cos(0.25 * k), 0.1 + 0.01 * b])


def motors(j: int, b: int) -> np.ndarray:
    return np.array([1.8, 1.9, 2.0, 2.1]) + 0.1 * np.sin(j * 0.01 + b)


class FakePlant:
    def __init__(self) -> None:
        self.state = np.zeros(13)
        self.motor_thrusts_n = np.zeros(4)


def fly_both(cfgs: list[RigConfig], seeds: list[int], device: str) -> dict[str, float]:
    """Drive SimRigBatch and each SimRig through N_TICKS ticks; the largest differences seen."""
    params = load_vehicle("table1")
    B = len(cfgs)
    gains = [RateGains()] * B
    batch = SimRigBatch(cfgs, [params] * B, gains, PLANT_DT, CONTROL_DT, seeds, [N_TICKS] * B, "ctbr", device)
    singles = [SimRig(c, params, RateGains(), PLANT_DT, CONTROL_DT, s) for c, s in zip(cfgs, seeds, strict=True)]
    x0 = np.array([truth(0, b) for b in range(B)])
    batch.reset(x0)
    plants = [FakePlant() for _ in range(B)]
    for b, r in enumerate(singles):
        r.reset(x0[b])
    tick = wp.zeros(1, dtype=wp.int32, device=device)
    clock = wp.zeros(1, dtype=wp.int32, device=device)
    alive = wp.array(np.ones(B, dtype=np.int32), dtype=wp.int32, device=device)
    state = wp.zeros((B, 13), dtype=float, device=device)
    cmd = wp.zeros((B, 4), dtype=float, device=device)
    mot = wp.zeros((B, 4), dtype=float, device=device)
    effect = wp.zeros((B, 9), dtype=float, device=device)
    rec = wp.zeros((4, B, 13), dtype=float, device=device)
    worst = {"seen": 0.0, "cmd": 0.0, "effect": 0.0}
    for k in range(N_TICKS):
        t = k * CONTROL_DT
        tick.assign(np.array([k], dtype=np.int32))
        batch.read(tick, alive, rec)
        seen_b = batch.seen.numpy()
        assert np.array_equal(rec.numpy()[k % 4], seen_b)  # the record is what the controller read
        cmds = np.array([command(k, b) for b in range(B)])
        cmd.assign(cmds.astype(np.float32))
        batch.issue(tick, cmd, alive)
        for b, r in enumerate(singles):
            plants[b].state = truth(k * SUB, b)
            s = r.seen(t, plants[b], plants[b].state)  # type: ignore[arg-type]
            worst["seen"] = max(worst["seen"], float(np.abs(s - seen_b[b]).max()))
            r.issue(t, CTBR(float(cmds[b, 0]), cmds[b, 1:4].copy()))
        for jj in range(SUB):
            j = k * SUB + jj
            tj = t + jj * PLANT_DT
            clock.assign(np.array([j], dtype=np.int32))
            m = np.array([motors(j, b) for b in range(B)])
            mot.assign(m.astype(np.float32))
            effect.zero_()
            batch.before_step(clock, mot, alive, effect)
            pc, eff = batch.plant_cmd.numpy(), effect.numpy()
            nxt = np.array([truth(j + 1, b) for b in range(B)])
            for b, r in enumerate(singles):
                plants[b].motor_thrusts_n = m[b]
                e = r.effect(tj, plants[b])  # type: ignore[arg-type]
                c = r.command_at(tj, CTBR(0.0, np.zeros(3)), plants[b])  # type: ignore[arg-type]
                body = c.rate_b_radps if isinstance(c, CTBR) else c.torque_b_nm
                assert isinstance(c, Wrench) == (batch.plant_cmd_kind == "wrench")
                worst["cmd"] = max(worst["cmd"], abs(c.thrust_n - pc[b, 0]), float(np.abs(body - pc[b, 1:4]).max()))
                if e is not None:
                    got = np.r_[eff[b, 0:3], eff[b, 3:6]]
                    want = np.r_[e.force_b_n, e.torque_b_nm]
                    worst["effect"] = max(worst["effect"], float(np.abs(got - want).max()))
                else:
                    assert not eff[b].any()
                plants[b].state = nxt[b].copy()
                r.after_step(tj + PLANT_DT, plants[b])  # type: ignore[arg-type]
            clock.assign(np.array([j + 1], dtype=np.int32))
            state.assign(nxt.astype(np.float32))
            batch.after_step(clock, state, alive)
    for b, r in enumerate(singles):
        assert batch.info(b, N_TICKS) == r.info()
    return worst


def _rig(**parts: object) -> RigConfig:
    return RigConfig.model_validate({"name": "t", **parts})


def test_the_shipped_rigs_with_an_inner_loop_give_the_single_rigs_values(device: str) -> None:
    """paper and px4_sitl (rate, grid, latency, jitter, noise, bias, low-pass, inner loop), and one
    with gyro noise, a battery's sag and motors' spread (the actuation's wrench), a latency of
    60 ms (the rings' size from the worst vehicle's)."""
    custom = _rig(state={"rate_hz": 100, "latency_s": 0.06, "noise": {"rate_radps": 0.01}},
                  command={"latency_s": 0.021, "jitter_s": 0.01}, battery={"sag_frac": 0.2, "over_s": 0.3},
                  motors={"thrust_spread": 0.05},
                  inner_loop={"rate_hz": 300, "gyro_noise_radps": 0.02})  # fmt: skip
    worst = fly_both([load_rig("paper"), load_rig("px4_sitl"), custom], [5, 6, 7], device)
    assert worst["seen"] < 1e-6, worst  # seen: 1.1e-7
    assert worst["cmd"] < 1e-6, worst  # seen: 1.3e-8
    assert worst["effect"] < 2e-6, worst  # seen: 6.6e-7


def test_rigs_without_an_inner_loop_give_the_single_rigs_values(device: str) -> None:
    """Dropout, finite-difference velocities on a grid, a constant bias, a drifting one, jitter
    on both paths, and the rate low-pass; the plant flies the delayed (filtered) rates."""
    a = _rig(state={"rate_hz": 150, "latency_s": 0.004, "jitter_s": 0.003, "dropout": 0.2,
                    "velocity": "finite_difference", "grid_s": 0.004, "noise": {"pos_m": 0.001, "att_rad": 0.01},
                    "bias": {"pos_m": 0.05}},
             command={"compute_s": 0.003, "jitter_s": 0.004, "rate_lowpass_hz": 20})  # fmt: skip
    b = _rig(state={"latency_s": 0.002, "noise": {"vel_mps": 0.05}, "bias": {"pos_m": 0.1, "tau_s": 0.2}},
             command={"latency_s": 0.013})  # fmt: skip
    worst = fly_both([a, b, a], [1, 2, 3], device)
    assert worst["seen"] < 5e-5, worst  # seen: 1.7e-5, the finite differences' velocity (float32 / 4 ms)
    assert worst["cmd"] < 1e-6, worst  # seen: 2e-8


def test_each_vehicle_draws_its_own_seeds_stream(device: str) -> None:
    """The same rig under two seeds is seen apart (the draws are per vehicle and seed, never the
    batch's); under one seed, alike."""
    params = load_vehicle("table1")
    cfg = load_rig("paper")
    batch = SimRigBatch([cfg] * 3, [params] * 3, [RateGains()] * 3, PLANT_DT, CONTROL_DT, [4, 9, 4], [20] * 3, "ctbr",
                        device)  # fmt: skip
    off = batch.off.numpy()
    assert np.array_equal(off[0], off[2])
    assert not np.allclose(off[0, 5:], off[1, 5:])


def test_the_delay_compensation_gives_the_single_wrappers_commands(device: str) -> None:
    """DelayCompensatedBatch around px4_pid's batch against DelayCompensated around px4_pid, fed
    the same states and reference: the commands agree to 2e-5 (the float32 RK4 prediction)."""
    from controller.delay import DelayCompensated
    from controller.px4_pid import PX4PIDConfig
    from controller.registry import CONTROLLERS, BuildContext, build_controller
    from harness.core import RateLoop
    from harness.delay_batch import DelayCompensatedBatch
    from harness.trajectories import ref_window

    params = load_vehicle("table1")
    cfg = PX4PIDConfig()
    delays = [(0.008, 0.0055), (0.008, 0.002), (0.013, 0.012)]
    alphas = [1.0 - np.exp(-2 * np.pi * 30 * CONTROL_DT), 1.0, 0.5]
    B = len(delays)
    ctxs = [BuildContext(params=params, control_dt_s=CONTROL_DT, device=device, seed=b) for b in range(B)]
    inner = CONTROLLERS["px4_pid"].batch([cfg] * B, ctxs, device)  # type: ignore[misc]
    n = 40
    from harness.trajectories import CircleConfig, make_trajectory

    traj = make_trajectory(CircleConfig(type="circle", radius_m=1.0, period_s=4.0, altitude_m=1.0))
    table = np.zeros((B, n + 3, 10), dtype=np.float32)
    for r in range(n + 3):
        p, v, a = traj.pos_vel_acc(r * CONTROL_DT)
        table[:, r] = np.r_[p, v, a, traj.yaw_rad(r * CONTROL_DT)]
    gain = RateLoop().rate_gain
    batch = DelayCompensatedBatch(inner, [params] * B, [d[0] for d in delays], [d[1] for d in delays], [gain] * B,
                                  alphas, CONTROL_DT, n + 3, device)  # fmt: skip
    singles = [DelayCompensated(build_controller(cfg, ctxs[b]), params, d[0], d[1], gain, alphas[b])
               for b, d in enumerate(delays)]  # fmt: skip
    x0 = np.array([hover_state(traj.pos_vel_acc(0.0)[0], 0.0)] * B)
    batch.reset(x0)
    for s, x in zip(singles, x0, strict=True):
        s.reset(0.0, x)
    tick = wp.zeros(1, dtype=wp.int32, device=device)
    alive = wp.array(np.ones(B, dtype=np.int32), dtype=wp.int32, device=device)
    state = wp.zeros((B, 13), dtype=float, device=device)
    ref = wp.array(table, dtype=float, device=device)
    cmd = wp.zeros((B, 4), dtype=float, device=device)
    worst = 0.0
    for k in range(n):
        xs = np.array([truth(10 * k, b) for b in range(B)])
        xs[:, 0:3] = table[0, k, 0:3] + 0.05 * (xs[:, 0:3] - xs[:, 0:3].mean(axis=0))
        xs[:, RATE] *= 0.5
        tick.assign(np.array([k], dtype=np.int32))
        state.assign(xs.astype(np.float32))
        batch.update(tick, state, ref, alive, cmd)
        got = cmd.numpy()
        for b, s in enumerate(singles):
            c = s.update(k * CONTROL_DT, xs[b], ref_window(traj, k * CONTROL_DT, s.ref_steps, s.ref_dt_s))
            assert isinstance(c, CTBR)
            worst = max(worst, abs(c.thrust_n - got[b, 0]), float(np.abs(c.rate_b_radps - got[b, 1:4]).max()))
    assert worst < 2e-5, worst  # seen: 4.3e-6
    assert batch.info()[0]["delay_compensation"] == {"state_delay_s": 0.008, "command_delay_s": 0.0055}
