"""controller.nmpc_warp: the batched Gauss-Newton NMPC in Warp against the CasADi gn solver on the
same problems, a batch against its vehicles' single solves, and `nmpc: {solver: warp}` in flight.

Tolerances (float32 in Warp against CasADi's float64, Warp's CPU device; the figures seen on the
cases below): without the barrier, the plans' inputs within 1e-4 (N and rad/s; 1.5e-6 to 3.7e-5
seen), the predicted states within 1e-4 (m, m/s, quaternion, rad/s; 3.7e-7 to 3.1e-5 seen), and
CasADi's cost of the Warp plan within 1e-5 relative of CasADi's cost of its own (1.8e-6 at most
seen); with the barrier (its gain weight / margin_m^2 = 25,000 amplifies the rounding), 5e-3, 1e-3
and 1e-3 relative (3.3e-4 and 7.6e-4, 2.5e-5 and 5.1e-5, 2.7e-6 and 8.3e-5 seen).

The solver's tests run on Warp's CPU device and on CUDA (tests/conftest.py's `device`), with the
same tolerances against the same float64 CasADi solves. Only the tests that solve with CasADi
need it (importorskip at each): the batch's own tests (a batch against its vehicles' single solves,
masking, the reference table) run without it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("warp")

from controller.nmpc import GaussNewtonNMPC, NMPCSpec, WarpNMPC, reference_states
from controller.nmpc_warp import BatchGaussNewton
from harness.core import Constraints, RefWindow, VehicleParams, hover_state
from harness.core.batch import BatchBuildError
from harness.trajectories import CircleConfig, HoverConfig, make_trajectory, ref_window

HOVER = HoverConfig(type="hover", altitude_m=1.0)
CIRCLE = CircleConfig(type="circle", radius_m=1.5, period_s=3.0, ramp_s=0.0)
SIGMA = np.array([0.1, -0.2, 0.3, 1e-3, 0.0, -1e-3])
# (name, trajectory, t_s, position offset (m), velocity (m/s), yaw (rad))
CASES = [
    ("hover", HOVER, 0.0, [0.5, -0.4, -0.3], [0.0, 0.0, 0.0], 0.0),
    ("hover_far", HOVER, 0.0, [2.0, -1.5, -0.8], [1.0, 0.0, 0.0], 0.5),  # inputs at their bounds
    ("hover_drop", HOVER, 0.0, [0.0, 0.0, 0.8], [0.0, 0.0, -3.0], 0.0),
    ("circle", CIRCLE, 1.3, [0.2, -0.1, 0.1], [0.0, 0.0, 0.0], 0.0),
    ("circle_fast", CIRCLE, 2.0, [-0.3, 0.3, 0.2], [1.0, -2.0, 0.5], 1.0),
]


def _problem(params: VehicleParams, case: tuple) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    _, traj, t_s, offset, vel, yaw = case
    ref = reference_states(ref_window(make_trajectory(traj), t_s, 20, 0.1), params.gravity_mps2)
    x = hover_state(ref[0, 0:3] + np.asarray(offset), yaw_rad=yaw)
    x[3:6] = vel
    return x, ref


def _casadi_cost(g: GaussNewtonNMPC, x: np.ndarray, u: np.ndarray, ref: np.ndarray) -> float:
    return g._cost(g._rollout(x, u, SIGMA), u, ref)


@pytest.mark.parametrize("iterations", [1, 3])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_its_plans_are_the_casadi_gauss_newton_solvers(
    params: VehicleParams,
    case: tuple,  # type: ignore[type-arg]
    iterations: int,
    device: str,
) -> None:
    pytest.importorskip("casadi")
    spec = NMPCSpec(gn_iterations=iterations)
    x, ref = _problem(params, case)
    g = GaussNewtonNMPC(spec, params)
    want = g.solve(x, ref, SIGMA, warm=False)
    got = WarpNMPC(spec, params, device).solve(x, ref, SIGMA, warm=False)
    assert got.ok and want.ok
    assert got.u.shape == (20, 4) and got.x.shape == (21, 13)
    assert np.abs(got.u - want.u).max() < 1e-4
    assert np.abs(got.x - want.x).max() < 1e-4
    c_got, c_want = _casadi_cost(g, x, got.u, ref), _casadi_cost(g, x, want.u, ref)
    assert abs(c_got - c_want) <= 1e-5 * c_want
    if case[0] == "hover_far":  # the active set is exercised: inputs held at their bounds
        assert np.sum((want.u <= g.u_lo.reshape(20, 4) + 1e-9) | (want.u >= g.u_hi.reshape(20, 4) - 1e-9)) > 0


BARRIER_CASES = [
    # falling through a floor and a tube: rows past their lines at the current rollout already
    ("falling", Constraints(floor_m=0.6, tube_m=1.0), CASES[2]),
    # above a floor raised over the reference: no row past at hover, the step's states cross it (the
    # second QP, with the step's rows)
    ("step_crosses", Constraints(floor_m=1.1), ("hover_high", HOVER, 0.0, [0.0, 0.0, 0.4], [0.0, 0.0, 0.0], 0.0)),
]


@pytest.mark.parametrize(("constraints", "case"), [c[1:] for c in BARRIER_CASES], ids=[c[0] for c in BARRIER_CASES])
def test_the_barrier_is_casadis(
    params: VehicleParams,
    constraints: Constraints,
    case: tuple,  # type: ignore[type-arg]
    device: str,
) -> None:
    """The barrier's rows linearized through the positions, as GaussNewtonNMPC._barrier_step (the
    barrier changes the plan: it is not the one without)."""
    pytest.importorskip("casadi")
    spec = NMPCSpec(constraints=constraints)
    x, ref = _problem(params, case)
    g = GaussNewtonNMPC(spec, params)
    want = g.solve(x, ref, SIGMA, warm=False)
    got = WarpNMPC(spec, params, device).solve(x, ref, SIGMA, warm=False)
    free = GaussNewtonNMPC(NMPCSpec(), params).solve(x, ref, SIGMA, warm=False)
    assert np.abs(free.u - want.u).max() > 0.1
    assert np.abs(got.u - want.u).max() < 5e-3
    assert np.abs(got.x - want.x).max() < 1e-3
    c_got, c_want = _casadi_cost(g, x, got.u, ref), _casadi_cost(g, x, want.u, ref)
    assert abs(c_got - c_want) <= 1e-3 * c_want


def test_the_warm_start_is_shifted_as_casadis(params: VehicleParams, device: str) -> None:
    """Three solves along a circle, elapsed 0.02 s, then None (a horizon step), then 0.15 s."""
    pytest.importorskip("casadi")
    spec = NMPCSpec()
    g, w = GaussNewtonNMPC(spec, params), WarpNMPC(spec, params, device)
    x = hover_state(np.array([1.6, 0.1, 1.1]))
    for t_s, elapsed in ((0.0, None), (0.02, 0.02), (0.12, None), (0.27, 0.15)):
        ref = reference_states(ref_window(make_trajectory(CIRCLE), t_s, 20, 0.1), params.gravity_mps2)
        want, got = g.solve(x, ref, SIGMA, elapsed_s=elapsed), w.solve(x, ref, SIGMA, elapsed_s=elapsed)
        assert np.abs(got.u - want.u).max() < 1e-4
        x = want.x[1]


def _vehicles(params: VehicleParams) -> tuple[list[NMPCSpec], list[VehicleParams], np.ndarray, np.ndarray]:
    """Four vehicles: different states and references, one heavier, one with other weights, one
    with the barrier."""
    specs = [NMPCSpec(), NMPCSpec(), NMPCSpec(q_pos=(5.0, 5.0, 10.0), r=(0.1, 0.1, 0.1, 0.1)),
             NMPCSpec(constraints=Constraints(floor_m=0.6))]  # fmt: skip
    heavy = params.model_copy(update={"mass_kg": params.mass_kg * 1.2})
    vehicles = [params, heavy, params, params]
    xs, refs = zip(*(_problem(params, c) for c in (CASES[0], CASES[3], CASES[4], CASES[2])), strict=True)
    return specs, vehicles, np.array(xs), np.array(refs)


def test_a_batch_of_four_gives_each_vehicle_its_own_single_solve(params: VehicleParams, device: str) -> None:
    specs, vehicles, x0, ref = _vehicles(params)
    sigma = np.tile(SIGMA, (4, 1)) * np.array([[1.0], [0.0], [-1.0], [2.0]])
    batch = BatchGaussNewton(specs, vehicles, device)
    for elapsed in (None, 0.03):  # a cold solve, then a warm one
        batch.set_problem(x0, ref, sigma, elapsed_s=None if elapsed is None else np.full(4, elapsed))
        batch.solve()
        u, xs, cost, ok = batch.results()
        assert ok.all()
        for b in range(4):
            single = BatchGaussNewton([specs[b]], [vehicles[b]], device)
            single.set_problem(x0[b : b + 1], ref[b : b + 1], sigma[b : b + 1], warm=np.zeros(1))
            single.solve()
            if elapsed is not None:  # from the same warm start: the first solve's plan, shifted
                single.set_problem(x0[b : b + 1], ref[b : b + 1], sigma[b : b + 1], elapsed_s=np.full(1, elapsed))
                single.solve()
            su, sx, sc, sok = single.results()
            assert sok[0] and np.array_equal(su[0], u[b]) and np.array_equal(sx[0], xs[b]) and sc[0] == cost[b]
    assert len({float(c) for c in cost}) == 4  # four different problems


def test_an_inactive_vehicle_is_left_alone_and_a_non_finite_one_fails_alone(params: VehicleParams, device: str) -> None:
    specs, vehicles, x0, ref = _vehicles(params)
    batch = BatchGaussNewton(specs, vehicles, device)
    batch.set_problem(x0, ref, np.zeros((4, 6)))
    batch.solve()
    u_before = batch.results()[0]
    bad = x0.copy()
    bad[2, 3] = np.nan
    batch.active.assign(np.array([1, 0, 1, 1], dtype=np.int32))
    batch.set_problem(bad, ref, np.zeros((4, 6)))
    batch.solve()
    u, _, _, ok = batch.results()
    assert ok.tolist() == [True, True, False, True]  # vehicle 1 keeps its last answer
    assert np.array_equal(u[1], u_before[1])
    assert np.allclose(u[2], np.tile([params.hover_thrust_n, 0, 0, 0], (20, 1)))  # hover, as GaussNewtonNMPC's
    assert batch.have_u.numpy()[2] == 0  # and its next solve starts cold


def test_what_fixes_the_launches_must_be_equal(params: VehicleParams) -> None:
    with pytest.raises(BatchBuildError, match="horizon_steps"):
        BatchGaussNewton([NMPCSpec(), NMPCSpec(horizon_steps=10)], [params, params])
    with pytest.raises(BatchBuildError, match="gn_iterations"):
        BatchGaussNewton([NMPCSpec(), NMPCSpec(gn_iterations=2)], [params, params])


def test_the_reference_from_the_batchs_table_is_window_states(params: VehicleParams, device: str) -> None:
    """The batch's reference table (a row every control period, 0.01 s) at tick 37, every tenth row."""
    import warp as wp

    traj = make_trajectory(CIRCLE)
    table = np.zeros((2, 400, 10), dtype=np.float32)
    for b, yaw_off in enumerate((0.0, 0.3)):
        win = ref_window(traj, 0.0, 399, 0.01)
        table[b] = np.column_stack([win.pos_w_m, win.vel_w_mps, win.acc_w_mps2, win.yaw_rad + yaw_off])
    batch = BatchGaussNewton([NMPCSpec(), NMPCSpec()], [params, params], device)
    table_d, tick = wp.array(table, dtype=wp.float32, device=device), wp.array([37], dtype=wp.int32, device=device)
    batch.reference_from_table(table_d, tick, 10)
    got = batch.ref.numpy()
    win = ref_window(traj, 0.37, 20, 0.1)
    for b, yaw_off in enumerate((0.0, 0.3)):
        own = RefWindow(t_s=win.t_s, pos_w_m=win.pos_w_m, vel_w_mps=win.vel_w_mps, acc_w_mps2=win.acc_w_mps2,
                        yaw_rad=win.yaw_rad + yaw_off)  # fmt: skip
        assert np.abs(got[b] - reference_states(own, params.gravity_mps2)).max() < 1e-5
    assert np.abs(got[1, :, 6:10] - got[0, :, 6:10]).max() > 0.1  # its own yaw


def test_a_flight_with_the_warp_guidance_completes(root: Path, tmp_path: Path) -> None:
    """sa_mppi with `nmpc: {solver: warp}` on a short circle: every solve is Warp's, in the worker."""
    pytest.importorskip("casadi")  # the CLI builds sa_mppi only where CasADi is installed (its extra)
    import json

    from typer.testing import CliRunner

    from cli import app

    scn = tmp_path / "s.yaml"
    scn.write_text(
        "name: warp_guidance\nduration_s: 1\ntrajectory: {type: circle, radius_m: 1.0, period_s: 4.0}\n"
        "controller: {type: sa_mppi, nmpc_guidance: {nmpc: {solver: warp}}}\n"
    )
    result = CliRunner().invoke(app, ["run", str(scn), "--out", str(tmp_path / "out"), "-q"])
    assert result.exit_code in (0, 1), result.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    guidance = summary["controller_info"]["guidance"]
    assert not summary["crashed"] and summary["flown_s"] >= 1.0 - 1e-9
    assert guidance["solves"] == 50 and guidance["failures"] == 0 and guidance["used_steps"] > 0
    assert "warp" in guidance["functions"]


def test_a_bad_solver_name_is_a_located_error(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cli import app

    scn = tmp_path / "s.yaml"
    scn.write_text(
        "name: bad\nduration_s: 1\ntrajectory: {type: circle}\n"
        "controller:\n  type: sa_mppi\n  nmpc_guidance:\n    nmpc: {solver: wrap}\n"
    )
    result = CliRunner().invoke(app, ["run", str(scn), "--out", str(tmp_path / "out"), "-q"])
    assert result.exit_code == 2
    line = result.output.strip().splitlines()[-1]
    assert line.startswith(f"error: {scn}:7: controller.nmpc_guidance.nmpc.solver:") and "wrap" in line, result.output
    assert not (tmp_path / "out").exists()
