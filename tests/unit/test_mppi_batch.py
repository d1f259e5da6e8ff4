"""The MPPI family's batch (controller.mppi_batch, issue 27): B vehicles in one launch run the
single controller's kernels over their own buffers, so that vehicle b of a batch gives, tick by
tick, the command MPPIController gives for its state, seed, parameters and reference on the same
device (the CPU here): equal to the last bit once the single controller's float64 command is
rounded to the batch's float32 cmd (the inputs are float32 values in both: the batch's state and
ref arrays are float32, and the single controller is given the same values in float64). A dead
vehicle's rows (its cmd row, its nominal, seed and observer) are left as they were."""

from __future__ import annotations

import numpy as np
import pytest

from harness.core import Constraints, RefWindow, VehicleParams, hover_state
from harness.core.batch import BatchBuildError

wp = pytest.importorskip("warp")

DT = 0.02  # control period; the horizon step 0.1 s is 5 rows of the ref table
SMALL = {"samples": 12, "horizon_steps": 4, "horizon_s": 0.4}
TICKS = 6
SEEDS = (3, 11, 40)


def _config(kind: str, **over: object):  # type: ignore[no-untyped-def]
    from controller.mppi import L1MPPIConfig, MPPIConfig, SAMPPIConfig

    args = {**SMALL, **over}
    if kind == "mppi":
        return MPPIConfig(**args)
    if kind == "l1_mppi":
        return L1MPPIConfig(**args)
    # sa_mppi without its guidance: L = 3 nested rollouts (w^l drawn), the observer in the model, gamma > 0
    return SAMPPIConfig(**{"rollouts": 3, "guidance": "off", "gamma": 0.5, **args})


def _contexts(device: str = "cpu") -> list:  # type: ignore[type-arg]
    from controller.registry import BuildContext

    heavy = VehicleParams(mass_kg=0.9)
    floor = Constraints(floor_m=0.2, margin_m=0.05)
    params = (VehicleParams(), heavy, VehicleParams())
    cons = (Constraints(), Constraints(), floor)
    return [BuildContext(params=p, control_dt_s=DT, device=device, seed=s, constraints=c)
            for p, s, c in zip(params, SEEDS, cons, strict=True)]  # fmt: skip


def _table(b_count: int, rows: int) -> np.ndarray:
    """(B, rows, 10) float32 references: circles of other radii and phases, each with its yaw."""
    t = np.arange(rows) * DT
    out = np.zeros((b_count, rows, 10), dtype=np.float32)
    for b in range(b_count):
        r, w, ph = 0.5 + 0.3 * b, 1.0 + 0.4 * b, 0.7 * b
        a = w * t + ph
        out[b, :, 0:3] = np.column_stack([r * np.cos(a), r * np.sin(a), 1.0 + 0.1 * b + 0 * t])
        out[b, :, 3:6] = np.column_stack([-r * w * np.sin(a), r * w * np.cos(a), 0 * t])
        out[b, :, 6:9] = np.column_stack([-r * w * w * np.cos(a), -r * w * w * np.sin(a), 0 * t])
        out[b, :, 9] = 0.2 * b + 0.1 * t
    return out


def _states(rng: np.random.Generator, b_count: int) -> np.ndarray:
    """(B, 13) float32 states near a hover at 1 m: offsets, velocities, a tilt, rates."""
    x = np.zeros((b_count, 13), dtype=np.float32)
    for b in range(b_count):
        s = hover_state(np.array([0.5, 0.0, 1.0]), yaw_rad=0.1 * b)
        s[0:3] += rng.normal(scale=0.05, size=3)
        s[3:6] = rng.normal(scale=0.2, size=3)
        q = s[6:10] + rng.normal(scale=0.02, size=4)
        s[6:10] = q / np.linalg.norm(q)
        s[10:13] = rng.normal(scale=0.1, size=3)
        x[b] = s
    return x


def _window(table: np.ndarray, tick: int, n: int, stride: int) -> RefWindow:
    rows = np.minimum(tick + stride * np.arange(n + 1), table.shape[0] - 1)
    r = table[rows].astype(np.float64)
    return RefWindow(t_s=rows * DT, pos_w_m=r[:, 0:3], vel_w_mps=r[:, 3:6], acc_w_mps2=r[:, 6:9], yaw_rad=r[:, 9])


def _single_cmd(ctrl, state: np.ndarray, ref: RefWindow) -> np.ndarray:  # type: ignore[no-untyped-def]
    c = ctrl.update(float(ref.t_s[0]), state, ref)
    xyz = c.torque_b_nm if hasattr(c, "torque_b_nm") else c.rate_b_radps
    return np.array([c.thrust_n, *xyz], dtype=np.float64)


@pytest.mark.parametrize(("kind", "output"), [("mppi", "ctbr"), ("l1_mppi", "ctbr"), ("sa_mppi", "wrench")])
def test_each_vehicle_of_a_batch_is_its_single_controller(kind: str, output: str) -> None:
    """B = 3 vehicles (other states, seeds, masses, a floor constraint on one) over TICKS control
    ticks: every cmd row equals the single MPPIController's command for that vehicle, rounded to
    float32; from tick 3 vehicle 1 is dead: its cmd row keeps what was there, its nominal, seed
    and observer state do not move, the others go on matching."""
    from controller.mppi import MPPIController
    from controller.registry import CONTROLLERS

    ctxs = _contexts()
    cfgs = [_config(kind, output=output) for _ in ctxs]
    batch = CONTROLLERS[kind].batch(cfgs, ctxs, "cpu")  # type: ignore[misc]
    singles = [MPPIController(c, x.params, DT, "cpu", x.seed, x.constraints) for c, x in zip(cfgs, ctxs, strict=True)]
    assert (batch.name, batch.cmd_kind, batch.ref_steps, batch.ref_dt_s) == (kind, output, 4, pytest.approx(0.1))
    b_count, n, stride = len(ctxs), cfgs[0].horizon_steps, batch.stride
    assert stride == 5
    table = _table(b_count, TICKS + n * stride + 1)
    rng = np.random.default_rng(7)
    x0 = _states(rng, b_count)
    batch.reset(x0.astype(np.float64))
    for s, x in zip(singles, x0, strict=True):
        s.reset(0.0, x.astype(np.float64))
    d = "cpu"
    ref = wp.array(table, dtype=float, device=d)
    state = wp.zeros((b_count, 13), dtype=float, device=d)
    cmd = wp.zeros((b_count, 4), dtype=float, device=d)
    alive_np = np.ones(b_count, dtype=np.int32)
    alive = wp.array(alive_np, dtype=wp.int32, device=d)
    tick = wp.zeros(1, dtype=wp.int32, device=d)
    dead = 1
    frozen: dict[str, np.ndarray] = {}
    for t in range(TICKS):
        if t == 3:
            alive_np[dead] = 0
            alive.assign(alive_np)
            cmd_before = cmd.numpy()[dead].copy()
            v = batch.vehicles[dead]
            frozen = {k: getattr(v, k).numpy().copy() for k in ("nominal", "seed", "obs", "samples")}
        x = _states(rng, b_count)
        state.assign(x)
        tick.assign(np.array([t], dtype=np.int32))
        batch.update(tick, state, ref, alive, cmd)
        got = cmd.numpy()
        for b in range(b_count):
            if not alive_np[b]:
                continue
            want = _single_cmd(singles[b], x[b].astype(np.float64), _window(table[b], t, n, stride))
            np.testing.assert_array_equal(got[b], want.astype(np.float32), err_msg=f"{kind} vehicle {b} tick {t}")
        if t >= 3:
            np.testing.assert_array_equal(cmd.numpy()[dead], cmd_before)
            for k, before in frozen.items():
                np.testing.assert_array_equal(getattr(batch.vehicles[dead], k).numpy(), before, err_msg=k)
    # the vehicles differ: not one command repeated across the batch
    assert len({tuple(r) for r in cmd.numpy()}) == b_count
    # sigma_hat (B, 6): the estimate in each vehicle's rollouts (l1: model), zeros without the
    # observer or where it is cancelled at the input (l1_mppi's l1: input: in its observer's state)
    from controller import mppi_kernels as mk

    sig = batch.sigma_hat.numpy()
    observed = np.array([v.obs.numpy()[mk.OBS_SIG : mk.OBS_SIG + 6] for v in batch.vehicles])
    assert np.all(observed[:, 2] != 0.0) == (kind != "mppi")
    np.testing.assert_array_equal(sig, observed.astype(np.float32) if kind == "sa_mppi" else 0.0)
    info = batch.info()
    assert len(info) == b_count and info[0]["guidance"] == {"requested": cfgs[0].guidance, "active": False}


def test_what_cannot_batch_is_refused_naming_it() -> None:
    """sa_mppi's guidance (it waits for the Warp NMPC solver), a shape that differs across the
    batch, a horizon step that is not a whole number of control periods: BatchBuildError naming
    the field and the values."""
    from controller.mppi_batch import BatchMPPI

    ctxs = _contexts()[:2]
    from controller.mppi import SAMPPIConfig

    with pytest.raises(BatchBuildError, match=r"sa_mppi: guidance .*got on.*Warp NMPC"):
        BatchMPPI([SAMPPIConfig(**SMALL), SAMPPIConfig(**SMALL)], ctxs, "cpu")
    with pytest.raises(BatchBuildError, match=r"mppi: samples differs across the batch \(got 12, 16\)"):
        BatchMPPI([_config("mppi"), _config("mppi", samples=16)], ctxs, "cpu")
    with pytest.raises(BatchBuildError, match=r"horizon_s / horizon_steps .* 0.02 s .*got 0.105 s"):
        BatchMPPI([_config("mppi", horizon_s=0.42)] * 2, ctxs, "cpu")
