"""The batched px4_pid (controller.px4_pid_batch) against controller.px4_pid tick for tick: B
vehicles with different gains, vehicles and states give each the single controller's commands
(float32 against float64: within 1e-4 relative), and a dead vehicle's rows are left alone; on
Warp's CPU device and on CUDA (tests/conftest.py's `device`), against the same float64 reference."""

from __future__ import annotations

import numpy as np
import pytest

wp = pytest.importorskip("warp")

from controller.px4_pid import PX4PID, PX4PIDConfig  # noqa: E402
from controller.px4_pid_batch import PX4PIDBatch  # noqa: E402
from harness.core import RefWindow, VehicleParams, hover_state  # noqa: E402


def _vehicles() -> list[VehicleParams]:
    base = VehicleParams()
    return [base, base.model_copy(update={"mass_kg": base.mass_kg * 1.3}), base]


def _cfgs() -> list[PX4PIDConfig]:
    return [PX4PIDConfig(), PX4PIDConfig(xy_p=1.4, z_vel_i=1.0, tilt_max_rad=0.5), PX4PIDConfig(xy_vel_d=0.0)]


def _states(rng: np.random.Generator, b: int) -> np.ndarray:
    x = hover_state(rng.normal(0, 1, 3) + np.array([0, 0, 1.5]), float(rng.uniform(-3, 3)))
    x[3:6] = rng.normal(0, 1.5, 3)
    q = x[6:10] + rng.normal(0, 0.15, 4)
    x[6:10] = q / np.linalg.norm(q)
    x[10:13] = rng.normal(0, 1, 3)
    return x


def test_batch_gives_each_vehicle_the_single_controllers_commands(device: str) -> None:
    wp.init()
    dt = 0.01
    params, cfgs = _vehicles(), _cfgs()
    B, T = len(cfgs), 40
    rng = np.random.default_rng(3)
    singles = [PX4PID(c, p, dt) for c, p in zip(cfgs, params, strict=True)]
    ref = np.zeros((B, T + 1, 10), dtype=np.float32)
    for b in range(B):
        ref[b, :, 0:3] = rng.normal(0, 1, 3) + np.array([0, 0, 1.5])
        ref[b, :, 3:6] = rng.normal(0, 2, (T + 1, 3))
        ref[b, :, 6:9] = rng.normal(0, 3, (T + 1, 3))
        ref[b, :, 9] = rng.uniform(-3, 3, T + 1)
    ref[0, :, 6:9] += [8.0, 0.0, 0.0]  # past the tilt limit: the limit acts
    batch = PX4PIDBatch(cfgs, params, dt, device)
    states = np.array([_states(rng, b) for b in range(B)])
    batch.reset(states)
    for s in singles:
        s.reset(0.0, states[0])
    tick = wp.zeros(1, dtype=wp.int32, device=device)
    alive = wp.array(np.ones(B, dtype=np.int32), dtype=wp.int32, device=device)
    ref_d = wp.array(ref, dtype=float, device=device)
    cmd = wp.zeros((B, 4), dtype=float, device=device)
    for k in range(T):
        states = np.array([_states(rng, b) for b in range(B)])
        tick.assign(np.array([k], dtype=np.int32))
        batch.update(tick, wp.array(states.astype(np.float32), dtype=float, device=device), ref_d, alive, cmd)
        got = cmd.numpy()
        for b in range(B):
            r = ref[b, k].astype(np.float64)
            window = RefWindow(np.array([k * dt]), r[None, 0:3], r[None, 3:6], r[None, 6:9], r[9:10])
            want = singles[b].update(k * dt, states[b].astype(np.float32).astype(np.float64), window)
            np.testing.assert_allclose(got[b, 0], want.thrust_n, rtol=1e-4, atol=1e-4)
            np.testing.assert_allclose(got[b, 1:], want.rate_b_radps, rtol=1e-4, atol=2e-4)


def test_a_dead_vehicle_is_left_alone(device: str) -> None:
    wp.init()
    params, cfgs = _vehicles(), _cfgs()
    B = len(cfgs)
    batch = PX4PIDBatch(cfgs, params, 0.01, device)
    x = np.array([hover_state(np.array([0, 0, 1.0]), 0.0)] * B, dtype=np.float32)
    batch.reset(x)
    ref = np.zeros((B, 2, 10), dtype=np.float32)
    ref[:, :, 2] = 2.0
    cmd = wp.array(np.full((B, 4), 7.0, dtype=np.float32), dtype=float, device=device)
    alive = wp.array(np.array([1, 0, 1], dtype=np.int32), dtype=wp.int32, device=device)
    tick = wp.zeros(1, dtype=wp.int32, device=device)
    batch.update(tick, wp.array(x, dtype=float, device=device), wp.array(ref, dtype=float, device=device), alive, cmd)
    got = cmd.numpy()
    assert np.all(got[1] == 7.0)
    assert not np.allclose(got[0], 7.0) and not np.allclose(got[2], 7.0)
    assert np.all(batch.vel_int.numpy()[1] == 0.0)
