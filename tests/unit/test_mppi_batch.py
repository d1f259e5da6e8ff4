"""The MPPI family's batch (controller.mppi_batch, issue 27): B vehicles in one launch run the
single controller's kernels over their own buffers, so that vehicle b of a batch gives, tick by
tick, the command MPPIController gives for its state, seed, parameters and reference on the same
device (Warp's CPU device, and CUDA: tests/conftest.py's `device`): equal to the last bit once the
single controller's float64 command is rounded to the batch's float32 cmd (the inputs are float32
values in both: the batch's state and ref arrays are float32, and the single controller is given
the same values in float64). A dead vehicle's rows (its cmd row, its nominal, seed and observer)
are left as they were. With sa_mppi's guidance on, the batch's (controller.nmpc_warp.BatchGuidance)
against single controllers whose guidance solves with `nmpc: {solver: warp}` (on CUDA their
WarpNMPC is built on the batch's device, see _fly_guided): the same plan timing, commands within
CMD_TOL."""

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


def _start(batch, singles, x0: np.ndarray, table: np.ndarray, device: str):  # type: ignore[no-untyped-def]
    """The batch and the single controllers reset at x0 (B, 13); the batch's arrays on the device:
    ref (the table), state, cmd, alive (and its host copy, all 1) and tick."""
    batch.reset(x0.astype(np.float64))
    for s, x in zip(singles, x0, strict=True):
        s.reset(0.0, x.astype(np.float64))
    b_count = len(x0)
    alive_np = np.ones(b_count, dtype=np.int32)
    return (wp.array(table, dtype=float, device=device), wp.zeros((b_count, 13), dtype=float, device=device),
            wp.zeros((b_count, 4), dtype=float, device=device), alive_np,
            wp.array(alive_np, dtype=wp.int32, device=device), wp.zeros(1, dtype=wp.int32, device=device))  # fmt: skip


def _update(batch, t: int, x: np.ndarray, ref, state, alive, cmd, tick) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The batch's control tick t from the states x (B, 13): its cmd (B, 4)."""
    state.assign(x)
    tick.assign(np.array([t], dtype=np.int32))
    batch.update(tick, state, ref, alive, cmd)
    return cmd.numpy()


def _single_cmd(ctrl, state: np.ndarray, ref: RefWindow) -> np.ndarray:  # type: ignore[no-untyped-def]
    c = ctrl.update(float(ref.t_s[0]), state, ref)
    xyz = c.torque_b_nm if hasattr(c, "torque_b_nm") else c.rate_b_radps
    return np.array([c.thrust_n, *xyz], dtype=np.float64)


@pytest.mark.parametrize(("kind", "output"), [("mppi", "ctbr"), ("l1_mppi", "ctbr"), ("sa_mppi", "wrench")])
def test_each_vehicle_of_a_batch_is_its_single_controller(kind: str, output: str, device: str) -> None:
    """B = 3 vehicles (other states, seeds, masses, a floor constraint on one) over TICKS control
    ticks: every cmd row equals the single MPPIController's command for that vehicle, rounded to
    float32; from tick 3 vehicle 1 is dead: its cmd row keeps what was there, its nominal, seed
    and observer state do not move, the others go on matching."""
    from controller.mppi import MPPIController
    from controller.registry import CONTROLLERS

    ctxs = _contexts(device)
    cfgs = [_config(kind, output=output) for _ in ctxs]
    batch = CONTROLLERS[kind].batch(cfgs, ctxs, device)  # type: ignore[misc]
    singles = [MPPIController(c, x.params, DT, device, x.seed, x.constraints) for c, x in zip(cfgs, ctxs, strict=True)]
    assert (batch.name, batch.cmd_kind, batch.ref_steps, batch.ref_dt_s) == (kind, output, 4, pytest.approx(0.1))
    b_count, n, stride = len(ctxs), cfgs[0].horizon_steps, batch.stride
    assert stride == 5
    table = _table(b_count, TICKS + n * stride + 1)
    rng = np.random.default_rng(7)
    x0 = _states(rng, b_count)
    ref, state, cmd, alive_np, alive, tick = _start(batch, singles, x0, table, device)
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
        got = _update(batch, t, x, ref, state, alive, cmd, tick)
        for b in np.flatnonzero(alive_np):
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
    """A realtime guidance (a batch flies in simulated time), a guidance NMPC whose step is not a
    whole number of control periods, a shape that differs across the batch, a horizon step that is
    not a whole number of control periods: BatchBuildError naming the field and the values."""
    from controller.guidance import GuidanceConfig
    from controller.mppi import SAMPPIConfig
    from controller.mppi_batch import BatchMPPI
    from controller.nmpc import NMPCConfig

    ctxs = _contexts()[:2]
    realtime = SAMPPIConfig(**SMALL, nmpc_guidance=GuidanceConfig(mode="realtime"))
    with pytest.raises(BatchBuildError, match=r"sa_mppi: nmpc_guidance.mode must be simtime .*got realtime"):
        BatchMPPI([SAMPPIConfig(**SMALL), realtime], ctxs, "cpu")
    odd = SAMPPIConfig(**SMALL, nmpc_guidance=GuidanceConfig(nmpc=NMPCConfig(horizon_s=2.0, horizon_steps=30)))
    with pytest.raises(BatchBuildError, match=r"nmpc.horizon_s / horizon_steps .* 0.02 s .*got 0.0666667 s"):
        BatchMPPI([odd, odd], ctxs, "cpu")
    with pytest.raises(BatchBuildError, match=r"mppi: samples differs across the batch \(got 12, 16\)"):
        BatchMPPI([_config("mppi"), _config("mppi", samples=16)], ctxs, "cpu")
    with pytest.raises(BatchBuildError, match=r"horizon_s / horizon_steps .* 0.02 s .*got 0.105 s"):
        BatchMPPI([_config("mppi", horizon_s=0.42)] * 2, ctxs, "cpu")


# --- sa_mppi's guidance in the batch (issue 27 item 2) ----------------------------------------
# Each vehicle's own timing: a plan every tick acting at once; every second tick acting a tick
# later; every third tick acting two ticks later (latency 0.03 s: 1.5 control periods, so the
# tick at or after it); the last two ignore a plan older than 0.05 s.
TIMINGS = ({"rate_hz": 50.0, "latency_s": 0.0}, {"rate_hz": 25.0, "latency_s": 0.02, "max_age_s": 0.05},
           {"rate_hz": 50.0 / 3.0, "latency_s": 0.03, "max_age_s": 0.05})  # fmt: skip
GUIDED_TICKS = 12
CMD_TOL = 1e-4  # |batch - single| on every command component (N, N m); see the test's docstring
PLAN_TOL = 2e-3  # |batch - single| on the plan in use at the end (N, rad/s)


def _guided_configs() -> list:  # type: ignore[type-arg]
    from controller.guidance import GuidanceConfig
    from controller.nmpc import NMPCConfig

    nmpc = NMPCConfig(solver="warp")
    return [_config("sa_mppi", output="wrench", guidance="on",
                    nmpc_guidance=GuidanceConfig(worker=False, nmpc=nmpc, **t)) for t in TIMINGS]  # fmt: skip


def _states_on(rng: np.random.Generator, table: np.ndarray, t: int) -> np.ndarray:
    """(B, 13) float32 states near each vehicle's reference at tick t: a flight's (a few cm off,
    a little tilted), as the guidance sees them in a flight, not the jumps of _states."""
    x = np.zeros((len(table), 13), dtype=np.float32)
    for b, rows in enumerate(table):
        r = rows[t].astype(np.float64)
        s = hover_state(r[0:3] + rng.normal(scale=0.02, size=3), yaw_rad=float(r[9]))
        s[3:6] = r[3:6] + rng.normal(scale=0.05, size=3)
        q = s[6:10] + rng.normal(scale=0.01, size=4)
        s[6:10] = q / np.linalg.norm(q)
        s[10:13] = rng.normal(scale=0.05, size=3)
        x[b] = s
    return x


def _acting(ctrl, used_before: int) -> int:  # type: ignore[no-untyped-def]
    """The tick of the request whose plan guided the single controller's last step (-1: none)."""
    g = ctrl.guidance
    return round(g._plan.t_s / DT) if g.stats.used > used_before else -1


def _poison(solver, row: int, on: bool) -> None:  # type: ignore[no-untyped-def]
    """A vehicle's NMPC model made non-finite (its mass NaN: every solve fails) or restored."""
    d = solver._w.dyn.numpy()
    if not hasattr(solver, "_mass"):
        solver._mass = d["mass"].copy()
    d["mass"][row] = np.nan if on else solver._mass[row]
    solver._w.dyn.assign(d)


def _fly_guided(  # type: ignore[no-untyped-def]
    device: str, monkeypatch: pytest.MonkeyPatch, poison: tuple[int, int] | None = None, dead_at: int | None = None
):
    """The batch of three guided sa_mppi and the three single controllers (their guidance
    `nmpc: {solver: warp}`, in-process simtime) over GUIDED_TICKS ticks of given states: per
    vehicle and tick the commands (batch, single) and the acting plan's request tick (batch,
    single). poison (first, last tick): vehicle 1's NMPC fails in both from the first to before
    the last. dead_at: vehicle 2 dead from that tick (its rows of every buffer checked frozen).
    On CUDA the single controllers' WarpNMPC is built on the batch's device (make_nmpc builds it
    on Warp's CPU device, which a CUDA case must not use): the same solver code, the same device."""
    from controller import guidance
    from controller.mppi import MPPIController
    from controller.nmpc import NMPCSpec, WarpNMPC
    from controller.registry import CONTROLLERS

    if device != "cpu":

        def make_nmpc(spec: NMPCSpec, params: VehicleParams) -> WarpNMPC:
            assert spec.solver == "warp", spec.solver
            return WarpNMPC(spec, params, device)

        monkeypatch.setattr(guidance, "make_nmpc", make_nmpc)
    ctxs = _contexts(device)
    cfgs = _guided_configs()
    batch = CONTROLLERS["sa_mppi"].batch(cfgs, ctxs, device)  # type: ignore[misc]
    singles = [MPPIController(c, x.params, DT, device, x.seed, x.constraints) for c, x in zip(cfgs, ctxs, strict=True)]
    if device != "cpu":
        assert all(str(s.guidance.nmpc.batch.device) == device for s in singles)
    assert batch.ref_steps == singles[0].ref_steps == 20 and batch.guidance.stride == 5
    b_count, stride, steps = len(ctxs), batch.stride, batch.ref_steps
    table = _table(b_count, GUIDED_TICKS + steps * stride + 1)
    rng = np.random.default_rng(5)
    x0 = _states_on(rng, table, 0)
    ref, state, cmd, alive_np, alive, tick = _start(batch, singles, x0, table, device)
    cmds = np.full((2, b_count, GUIDED_TICKS, 4), np.nan)
    acting = np.full((2, b_count, GUIDED_TICKS), -2)
    g, solver = batch.guidance.timing, batch.guidance.solver
    frozen: dict[str, np.ndarray] = {}
    dead = 2

    def rows_of_dead() -> dict[str, np.ndarray]:
        v = batch.vehicles[dead]
        out = {k: getattr(v, k).numpy().copy() for k in ("nominal", "seed", "obs", "aux", "use_aux")}
        out.update({k: getattr(g, k).numpy()[dead].copy() for k in ("last_req", "pending", "pend_tick", "have_plan",
                                                                     "plan_tick", "plan_u", "counts")})  # fmt: skip
        out.update({k: getattr(solver, k).numpy()[dead].copy() for k in ("u", "xs", "ok", "have_u", "x0")})
        out["cmd"] = cmd.numpy()[dead].copy()
        return out

    for t in range(GUIDED_TICKS):
        if poison is not None and t in poison:
            on = t == poison[0]
            _poison(solver, 1, on)
            _poison(singles[1].guidance.nmpc.batch, 0, on)
        if dead_at is not None and t == dead_at:
            alive_np[dead] = 0
            alive.assign(alive_np)
            frozen = rows_of_dead()
        x = _states_on(rng, table, t)
        got = _update(batch, t, x, ref, state, alive, cmd, tick)
        for b in np.flatnonzero(alive_np):
            used = singles[b].guidance.stats.used
            want = _single_cmd(singles[b], x[b].astype(np.float64), _window(table[b], t, steps, stride))
            cmds[:, b, t] = got[b], want
            use = batch.vehicles[b].use_aux.numpy()[0] != 0.0
            acting[:, b, t] = g.plan_tick.numpy()[b] if use else -1, _acting(singles[b], used)
        if frozen:
            for k, before in rows_of_dead().items():
                np.testing.assert_array_equal(before, frozen[k], err_msg=f"dead vehicle's {k}")
    return batch, singles, cmds, acting, alive_np


def _assert_agree(batch, singles, cmds: np.ndarray, acting: np.ndarray, alive: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    np.testing.assert_array_equal(acting[0], acting[1])
    flown = ~np.isnan(cmds[1, :, :, 0])
    err = np.abs(cmds[0] - cmds[1])[flown]
    assert err.max() < CMD_TOL, f"max |batch - single| {err.max():.3g}"
    info = batch.info()
    for b, s in enumerate(singles):
        mine, theirs = info[b]["guidance"], s.info()["guidance"]
        for k in ("solves", "failures", "used_steps", "stale_steps"):
            assert mine[k] == theirs[k], (b, k, mine[k], theirs[k])
        assert mine["solver"] == "warp" and mine["scenario_solver"] == "warp" and "warp" in mine["functions"]
        if s.guidance._plan is not None and alive[b]:
            plan = batch.guidance.timing.plan_u.numpy()[b]
            assert np.abs(plan - s.guidance._plan.u).max() < PLAN_TOL


def test_a_guided_batch_is_its_single_controllers_with_the_warp_guidance(
    device: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """B = 3 sa_mppi with their guidance on (each its own rate and latency, TIMINGS) against three
    MPPIController whose guidance is simtime with `nmpc: {solver: warp}` (controller.nmpc.WarpNMPC,
    in process), on the same states, seeds and references, stepped in simulated time: each tick's
    acting plan (the tick of its request, -1 when the samples are not guided) is the single one's,
    the guidance's counts are its summary's, and the commands agree within CMD_TOL.

    Why not bit for bit: the NMPC's reference states. The single controller's come from its
    reference window in float64 on the host (controller.nmpc.window_states, the flatness attitude
    in float64) rounded to float32 by WarpNMPC; the batch's are reference_kernel's, the same
    attitude computed in float32 on the device from the table (test_nmpc_warp.py: within 1e-5).
    Everything else is the same float32 code on the same inputs (state, sigma_hat, warm start,
    elapsed time, the plan's interpolation in float64), so the plans differ by what the float32
    Gauss-Newton step (its QP's conditioning: test_nmpc_warp.py's 1e-4 against CasADi) makes of a
    last-bit change of its reference, and that difference reaches the observer through the
    commands. Seen (Warp's CPU device, the states a flight's, _states_on): commands within 1.9e-5 N
    and 8.7e-7 N m over the 12 ticks, plans within 2.9e-4 (N, rad/s); from the jumping states of
    _states (a 0.2 m/s, 0.1 rad/s draw each tick, which the observer reads as disturbances) the
    difference grew to 1.4e-2 N by tick 11: states near the reference are what a flight gives."""
    batch, singles, cmds, acting, alive = _fly_guided(device, monkeypatch)
    _assert_agree(batch, singles, cmds, acting, alive)
    # the timing itself: request ticks and the ticks their plans first act, as TIMINGS has them
    assert acting[0, 0].tolist() == list(range(GUIDED_TICKS))  # every tick, at once
    assert acting[0, 1].tolist() == [-1] + [t - 1 - (t - 1) % 2 for t in range(1, GUIDED_TICKS)]
    # every third tick, acting two ticks on; older than 0.05 s (a third tick on) ignored
    assert acting[0, 2].tolist() == [-1, -1, 0, -1, -1, 3, -1, -1, 6, -1, -1, 9]
    # the vehicles' commands are their own
    assert len({tuple(r) for r in cmds[0, :, -1]}) == 3


def test_a_failed_solve_and_a_dead_vehicle_in_a_guided_batch(device: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Vehicle 1's NMPC fails from tick 3 to tick 8 (its model's mass NaN, in the batch's solver
    and in its single controller's WarpNMPC alike): as in SimtimeGuidance, a failed solve leaves
    no plan and the plan in use stays until it is older than max_age_s (then the samples are
    unguided), the next solve after the failures starts cold; the batch's acting plans, counts
    and commands are the single one's. Vehicle 2 is dead from tick 5: every row of it (its
    guidance's timing, plan, solver buffers, U_aux, nominal, seed, observer, cmd) stays as it was."""
    batch, singles, cmds, acting, alive = _fly_guided(device, monkeypatch, poison=(3, 8), dead_at=5)
    _assert_agree(batch, singles, cmds, acting, alive)
    info = batch.info()[1]["guidance"]
    # requests at 0, 2, ..., 10: those at 4 and 6 fail; the plan of 2 acts at 3 and 4, is older
    # than 0.05 s from 5 on (unguided), and the plan of 8 (cold) acts from 9
    assert (info["solves"], info["failures"], info["stale_steps"]) == (6, 2, 4)
    assert acting[0, 1, 3:].tolist() == [2, 2, -1, -1, -1, -1, 8, 8, 10]
    assert acting[0, 2, 5:].tolist() == [-2] * (GUIDED_TICKS - 5)  # dead: not flown
