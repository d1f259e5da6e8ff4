"""The batched plants (harness.plants.px4_like_batch, rotorpy_batch: float32 Warp kernels on
Warp's CPU device, and on CUDA: tests/conftest.py's `device`) against the single-vehicle plants
(float64: PX4LikePlant, RotorPyPlant) step for step: B = 3 vehicles with different vehicles,
mismatches, rate gains, commands and disturbance effects; a dead vehicle's rows stay as they were;
the memory a vehicle takes.

Where float32 rounding shows (measured on these runs, 300 steps of 1 ms). px4_like: the largest
difference is in the position, up to 4e-6 m: the batch stores the state in float32, so every step
rounds a position of metres to its ulp (4.8e-7 m at 5 m) while the step adds only v dt to it;
velocities, rates and motor thrusts stay within 4e-6 (m/s, rad/s, N), the quaternion within
5e-7. rotorpy: the same (positions within 5e-6 m, the rest within 5e-6) but for the saturated
vehicle under a wrench (vehicle 1: the mixer at both bounds of the motor range), whose rates and
rotor thrusts drift apart up to 7e-5 (rad/s, N; velocities 1.1e-5 m/s) from step 62 on, while one
motor's setpoint sits at 0 N: consistent with float32's mixer leaving a few 1e-7 N there, which
the rotor speed command sqrt(T / k_eta) (its slope unbounded at 0) turns into a fraction of a
rad/s. The tolerances below are four to five times what was measured (on the CPU device; the CUDA
cases hold the same tolerances against the same float64 plants)."""

from __future__ import annotations

import ctypes
from collections.abc import Callable

import numpy as np
import pytest

from harness.core import CTBR, Effect, RateGains, VehicleParams, Wrench, hover_state
from harness.plants import Mismatch, plant_params
from harness.plants.px4_like import PX4LikeConfig, PX4LikePlant
from harness.scenario_io import load_vehicle

wp = pytest.importorskip("warp")

from harness.plants import batch_wp as k  # noqa: E402
from harness.plants.px4_like_batch import PX4LikeBatch  # noqa: E402

DT = 0.001
STEPS = 300
B = 3


def _vehicles(params: VehicleParams) -> list[VehicleParams]:
    mism = Mismatch(mass=1.15, inertia=0.9, drag=2.0, motor_tau=1.4, thrust=0.9)
    return [params, load_vehicle("heavy_1600g"), plant_params(params, mism)]


GAINS = [
    RateGains(),
    RateGains(
        p=(30.0, 28.0, 12.0), i=(20.0, 20.0, 8.0), d=(0.5, 0.45, 0.05), ff=(0.1, 0.1, 0.2), i_limit=(2.0, 2.0, 1.0)
    ),
    RateGains(p=(18.0, 18.0, 8.0), i_limit=(5.0, 5.0, 3.0)),
]


def _command(b: int, i: int, p: VehicleParams, kind: str) -> np.ndarray:
    """Vehicle b's command at step i: [thrust, x, y, z]; vehicle 1 asks more than its motors give
    (every branch of the mixer's desaturation; its rate loop's integral at its clamps), the others
    sweep all three axes."""
    t = i * DT
    hover = p.hover_thrust_n
    if kind == "ctbr":
        if b == 1:
            return np.array([0.97 * p.collective_max_n, 6.0 * np.sin(20 * t), 4.0, 8.0])
        return np.array([hover * (1.0 + 0.1 * b), 2.0 * np.sin(15 * t), -1.5 * np.cos(11 * t), 0.8 + b])
    if b == 1:
        return np.array([0.97 * p.collective_max_n, 0.6 * np.sin(20 * t), -0.5 * np.sin(20 * t), 0.03])
    if b == 2 and i < 100:  # nearly idle motors: the mixer shifts the collective up
        return np.array([0.5, 0.04 * np.sin(15 * t), -0.03, 0.002])
    return np.array([hover * (1.0 + 0.1 * b), 0.004 * np.sin(15 * t), -0.003 * np.cos(11 * t), 0.002 * (b + 1)])


def _effect(b: int, i: int) -> np.ndarray:
    """Vehicle b's effect at step i: [force_b (3), torque_b (3), air_vel_w (3)]."""
    t = i * DT
    return np.array([
        0.2 * b, -0.1, 0.05 * np.sin(9 * t),
        0.002 * np.cos(7 * t), -0.001 * b, 0.0005,
        3.0 + 2.0 * b, -1.0 * b, 0.5 * np.sin(3 * t),
    ])  # fmt: skip


def _state0(b: int) -> np.ndarray:
    x = hover_state(np.array([1.0 * b, -0.5, 5.0]))
    x[3:6] = [0.5, -0.2 * b, 0.1]
    x[10:13] = [0.3, -0.2, 0.1 * b]
    return x


def fly(
    batch: object, refs: list[object], kind: str, vehicles: list[VehicleParams],
    alive_at: Callable[[int], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:  # fmt: skip
    """Fly the batch and the single plants side by side from _state0 (the motors at hover); per
    step the batch's state and motors (B, 13 + 4) and the single plants' (living ones stepped)."""
    x0 = np.stack([_state0(b) for b in range(B)])
    batch.reset(x0)  # type: ignore[attr-defined]
    for b, r in enumerate(refs):
        r.reset(x0[b])  # type: ignore[attr-defined]
    device = batch.device  # type: ignore[attr-defined]
    cmd = wp.zeros((B, 4), dtype=wp.float32, device=device)
    eff = wp.zeros((B, 9), dtype=wp.float32, device=device)
    alive = wp.ones(B, dtype=wp.int32, device=device)
    got, want, fronts = [], [], []
    for i in range(STEPS):
        c = np.stack([_command(b, i, vehicles[b], kind) for b in range(B)])
        e = np.stack([_effect(b, i) for b in range(B)])
        a = np.ones(B, dtype=np.int32) if alive_at is None else alive_at(i)
        cmd.assign(c.astype(np.float32))
        eff.assign(e.astype(np.float32))
        alive.assign(a)
        batch.step(DT, cmd, kind, eff, alive)  # type: ignore[attr-defined]
        rows = []
        for b, r in enumerate(refs):
            if a[b]:
                com = CTBR(c[b, 0], c[b, 1:]) if kind == "ctbr" else Wrench(c[b, 0], c[b, 1:])
                r.step(DT, com, Effect(e[b, 0:3], e[b, 3:6], e[b, 6:9]))  # type: ignore[attr-defined]
            rows.append(np.concatenate([r.state, r.motor_thrusts_n]))  # type: ignore[attr-defined]
        got.append(np.concatenate([batch.state.numpy(), batch.motors_n.numpy()], axis=1))  # type: ignore[attr-defined]
        want.append(np.stack(rows))
        fronts.append(batch.front.integral.numpy().copy())  # type: ignore[attr-defined]
    return np.array(got), np.array(want), fronts


# tolerances on |batch - single| over the whole run, per block of the state (+ motors, N)
TOL = {"pos": 2e-5, "vel": 1e-5, "quat": 2e-6, "rate": 2e-5, "motors": 2e-5}
TOL_ROTORPY = {"pos": 2e-5, "vel": 5e-5, "quat": 2e-5, "rate": 3e-4, "motors": 3e-4}
BLOCKS = {"pos": slice(0, 3), "vel": slice(3, 6), "quat": slice(6, 10), "rate": slice(10, 13), "motors": slice(13, 17)}


def _errors(got: np.ndarray, want: np.ndarray, rows: list[int]) -> dict[str, float]:
    d = np.abs(got[:, rows] - want[:, rows])
    return {name: float(d[..., s].max()) for name, s in BLOCKS.items()}


def _px4(params: VehicleParams, device: str) -> tuple[PX4LikeBatch, list[PX4LikePlant], list[VehicleParams]]:
    vehicles = _vehicles(params)
    configs = [PX4LikeConfig(rate_gains=g) for g in GAINS]
    refs = [PX4LikePlant(p, c) for p, c in zip(vehicles, configs, strict=True)]
    return PX4LikeBatch(configs, vehicles, device), refs, vehicles


@pytest.mark.parametrize("plant", ["px4_like", "rotorpy"])
def test_a_dead_vehicle_is_left_alone(params: VehicleParams, plant: str, device: str) -> None:
    """Vehicle 1 dies at step 100: its state, motors and rate loop stay as they were, bit for
    bit; the living vehicles still fly as the single plant."""
    batch, refs, vehicles = BUILD[plant](params, device)
    tol = TOLS[plant]

    def alive_at(i: int) -> np.ndarray:
        return np.array([1, 0 if i >= 100 else 1, 1], dtype=np.int32)

    got, want, fronts = fly(batch, refs, "ctbr", vehicles, alive_at)
    frozen = got[99, 1]
    assert (got[100:, 1] == frozen).all()
    assert all((f[1] == fronts[99][1]).all() for f in fronts[100:])
    assert np.abs(got[99, 1] - want[99, 1]).max() < 5e-4  # it had flown as the plant until then
    err = _errors(got, want, [0, 2])
    assert all(err[n] < tol[n] for n in tol), err


@pytest.mark.parametrize("plant", ["px4_like", "rotorpy"])
def test_memory_per_vehicle(params: VehicleParams, plant: str, device: str) -> None:
    """info()'s bytes per vehicle are the plant's arrays: state (13) and motors (4) float32, the
    motor commands or rotor speeds (vec4), the vehicle (Px4Body or RotorPyBody) and the front end
    (FrontEnd, its integral and previous rate, vec3 each, and one int32)."""
    batch, _, _ = BUILD[plant](params, device)
    body = k.Px4Body if plant == "px4_like" else k.RotorPyBody
    want = 4 * (13 + 4 + 4) + ctypes.sizeof(body.ctype) + ctypes.sizeof(k.FrontEnd.ctype) + 4 * (3 + 3 + 1)
    assert [i["bytes_per_vehicle"] for i in batch.info()] == [want] * B  # type: ignore[attr-defined]
    print(plant, device, "bytes per vehicle", want)


def _rotorpy(params: VehicleParams, device: str) -> tuple[object, list[object], list[VehicleParams]]:
    pytest.importorskip("rotorpy")
    from harness.plants.rotorpy_batch import RotorPyBatch
    from harness.plants.rotorpy_plant import RotorPyConfig, RotorPyPlant

    vehicles = _vehicles(params)
    configs = [
        RotorPyConfig(rate_gains=GAINS[0]),
        RotorPyConfig(params="heavy_1600g", rate_gains=GAINS[1]),
        RotorPyConfig(rate_gains=GAINS[2], aero="rotor_drag", mismatch=Mismatch(drag=2.0, thrust=0.9)),
    ]
    refs: list[object] = [RotorPyPlant(p, c) for p, c in zip(vehicles, configs, strict=True)]
    return RotorPyBatch(configs, vehicles, device), refs, vehicles


BUILD = {"px4_like": _px4, "rotorpy": _rotorpy}
TOLS = {"px4_like": TOL, "rotorpy": TOL_ROTORPY}


@pytest.mark.parametrize("kind", ["ctbr", "wrench"])
@pytest.mark.parametrize("plant", ["px4_like", "rotorpy"])
def test_the_batch_is_the_plant_step_for_step(params: VehicleParams, plant: str, kind: str, device: str) -> None:
    """Every vehicle's state and motor thrusts, every step, within TOLS[plant] of the single plant's."""
    batch, refs, vehicles = BUILD[plant](params, device)
    tol = TOLS[plant]
    got, want, _ = fly(batch, refs, kind, vehicles)
    assert np.isfinite(got).all()
    moved = np.abs(want[-1, :, :13] - want[0, :, :13]).max(axis=1)
    assert (moved > 0.05).all()  # every vehicle went somewhere
    err = _errors(got, want, list(range(B)))
    print(plant, kind, device, err)
    assert all(err[n] < tol[n] for n in tol), err


def test_the_registry_builds_the_batches_and_imports_without_warp(params: VehicleParams) -> None:
    """PLANTS' px4_like and rotorpy entries name their batched builders (harness.core.batch's
    signature); harness.plants itself imports no Warp (the builders import it at the first build)."""
    import subprocess
    import sys

    from harness.plants import PLANTS
    from harness.plants.px4_like_batch import PX4LikeBatch
    from harness.plants.rotorpy_batch import RotorPyBatch

    for name, cls in (("px4_like", PX4LikeBatch), ("rotorpy", RotorPyBatch)):
        entry = PLANTS[name]
        assert entry.batch is not None
        built = entry.batch([entry.config.model_validate({"type": name})] * 2, [params] * 2, "cpu")
        assert isinstance(built, cls) and built.state.shape == (2, 13)
    code = "import sys, harness.plants; sys.exit('warp' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
