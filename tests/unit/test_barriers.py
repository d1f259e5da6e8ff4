"""The constraints' barrier (harness.core.constraints) is seen by the MPPI rollouts and by the
NMPC: a rollout that crosses the floor costs more by exactly the barrier of its states, one that
keeps above it costs the same to the last bit; the Gauss-Newton NMPC's cost rises by the barrier
of the states it is given, and both NMPC solvers plan down to the floor's barrier and no further
when the reference dives through it (without it they follow the reference down); the scenario's
constraints reach every controller built from its BuildContext."""

from __future__ import annotations

import numpy as np
import pytest

from harness.core import Constraints, VehicleParams, hover_state

FLOOR = Constraints(floor_m=0.27, margin_m=0.02)
WEIGHT = 10.0  # TrackingCost.barrier_weight's default


def _relu(v: np.ndarray) -> np.ndarray:
    return np.maximum(v, 0.0)


# --- the MPPI rollouts ---------------------------------------------------------------------------------


def _rollout_costs(device: str, constraints: Constraints | None) -> tuple[np.ndarray, np.ndarray, float]:
    """The costs J (2,) of two samples from a hover at z = 0.3 m on a hover reference there:
    sample 0 holds the hover thrust (it stays at 0.3 m), sample 1 half of it (it falls through
    the floor); J once from the device's rollout kernel (a thread a rollout), once from the
    engine's own path (the CPU's lanes, CUDA's rollout kernel); and the falling sample's z after
    each horizon step (the optimal rollout's kernel on the same inputs)."""
    wp = pytest.importorskip("warp")
    from controller import mppi_kernels as mk
    from controller.mppi import SAMPPIConfig, build_engine
    from controller.mppi_engine import MPPIEngine

    params = VehicleParams()
    cfg = SAMPPIConfig(samples=2, rollouts=1, guidance="off", observer=False)
    e = build_engine(cfg, params, device, seed=1, control_dt_s=0.01, constraints=constraints)
    n = e.N + 1
    pos = np.tile([0.0, 0.0, 0.3], (n, 1))
    ref = MPPIEngine.pva(pos, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
    e.step(hover_state(np.array([0.0, 0.0, 0.3])), ref, np.zeros(6), None)
    hover = params.hover_thrust_n
    samples = np.zeros((2, e.N, 4), dtype=np.float32)
    samples[0, :, 0] = hover
    samples[1, :, 0] = 0.5 * hover
    e.samples.assign(samples)
    scalar = e.costs_scalar()
    own = e.costs_one_launch()
    e.ustar.assign(samples[1])
    wp.launch(mk.nominal_rollout_kernel, dim=1, inputs=[e.rollouts, e.end], device=device)
    z = e.optimal_states()[1:, 2]
    return scalar, own, z


CUDA = pytest.mark.skipif(
    not (pytest.importorskip("warp").is_cuda_available()), reason="no CUDA device"
)  # fmt: skip


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda:0", marks=CUDA)])
def test_the_rollouts_see_the_floor(device: str) -> None:
    free, free_own, z = _rollout_costs(device, None)
    floored, floored_own, z_again = _rollout_costs(device, FLOOR)
    np.testing.assert_array_equal(z, z_again)
    assert z[0] > 0.27 and z[-1] < 0.27 - 0.02  # the falling sample crosses the floor within the horizon
    barrier = WEIGHT / 0.02**2 * np.sum(_relu(0.27 + 0.02 - z) ** 2)  # the state after each step
    assert barrier > WEIGHT  # at least one step past the floor's own line
    for without, with_ in ((free, floored), (free_own, floored_own)):
        assert with_[0] == without[0]  # above the line: the cost of the flight without constraints, bit for bit
        assert with_[1] - without[1] == pytest.approx(barrier, rel=1e-4)
    np.testing.assert_allclose(floored_own, floored, rtol=1e-6)


def test_a_zero_weight_turns_the_barrier_off() -> None:
    pytest.importorskip("warp")
    from controller import mppi_kernels as mk
    from controller.mppi_engine import barrier_cost

    cost = mk.Cost()
    barrier_cost(cost, FLOOR, 0.0)
    assert cost.barrier_on == 0 and cost.floor_on == 1
    barrier_cost(cost, Constraints(), WEIGHT)
    assert cost.barrier_on == 0 and cost.floor_on == 0


# --- the NMPC --------------------------------------------------------------------------------------------

BOTH = Constraints(floor_m=0.27, tube_m=0.1, box_m=((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0)), margin_m=0.02)


def _dive(params: VehicleParams, n: int = 20) -> np.ndarray:
    """The NMPC's reference states (N+1, nx): from a hover at z = 0.3 m straight down to 0.1 m."""
    from controller.nmpc import reference_states
    from harness.core import RefWindow

    t = np.linspace(0.0, 2.0, n + 1)
    pos = np.stack([0 * t, 0 * t, np.maximum(0.3 - 0.2 * t, 0.1)], axis=1)
    vel = np.gradient(pos, t, axis=0)
    return reference_states(RefWindow(t_s=t, pos_w_m=pos, vel_w_mps=vel, acc_w_mps2=np.zeros_like(pos), yaw_rad=0 * t),
                            params.gravity_mps2)  # fmt: skip


def test_the_gauss_newton_nmpc_cost_rises_by_the_barrier() -> None:
    pytest.importorskip("casadi")
    from controller.nmpc import GaussNewtonNMPC, NMPCSpec

    params = VehicleParams()
    free = GaussNewtonNMPC(NMPCSpec(compiled=False), params)
    fenced = GaussNewtonNMPC(NMPCSpec(compiled=False, constraints=BOTH), params)
    ref = np.tile(hover_state(np.array([0.0, 0.0, 0.5])), (free.N + 1, 1))
    xs = ref.copy()
    xs[:, 0] += np.linspace(0.0, 0.3, len(xs))  # drifting off: out of the tube (0.08 m: its barrier's line)
    xs[3, 2] = 0.25  # below the floor (0.29: its barrier's line)
    xs[5, 0] = 1.05  # past the box's x max (0.98: its line) and the tube
    xs[0, 2] = -1.0  # x_0 is the measured state: no barrier on it
    u = np.tile(free.u_hover, (free.N, 1))
    p, p_ref = xs[1:, 0:3], ref[1:, 0:3]
    want = np.sum(_relu(0.29 - p[:, 2]) ** 2) + np.sum(_relu(np.linalg.norm(p - p_ref, axis=1) - 0.08) ** 2)
    want += np.sum(_relu(p - 0.98) ** 2) + np.sum(_relu(-0.98 - p[:, 0:2]) ** 2) + np.sum(_relu(0.02 - p[:, 2]) ** 2)
    want += np.sum(_relu(p[:, 2] - 1.98) ** 2)
    want *= WEIGHT / 0.02**2
    assert want > 10 * WEIGHT
    assert fenced._cost(xs, u, ref) - free._cost(xs, u, ref) == pytest.approx(want, rel=1e-9)
    inside = ref.copy()  # on the reference, inside every line: the same cost
    assert fenced._cost(inside, u, ref) == free._cost(inside, u, ref)


@pytest.mark.parametrize("solver", ["gn", "ipopt"])
def test_the_nmpc_plans_above_a_floor_the_reference_dives_through(solver: str) -> None:
    pytest.importorskip("casadi")
    from controller.nmpc import NMPCSpec, make_nmpc

    params = VehicleParams()
    ref = _dive(params)
    x0 = hover_state(np.array([0.0, 0.0, 0.3]))
    lowest = {}
    for name, c in (("free", Constraints()), ("floor", FLOOR)):
        nmpc = make_nmpc(NMPCSpec(solver=solver, constraints=c), params)  # type: ignore[arg-type]
        for _ in range(8):  # warm-started solves from the same state: the plan converges
            sol = nmpc.solve(x0, ref, np.zeros(6), elapsed_s=0.0)
        assert sol.ok, sol.status
        lowest[name] = float(sol.x[:, 2].min())
    assert lowest["free"] < 0.15  # it follows the reference down
    # down to the barrier's line (0.29 m), a millimetre past it where the reference's pull meets the
    # barrier: above the floor's own line, and not held at the start's 0.3 m (a Gauss-Newton step
    # that did not see the line it crosses would be refused by the line search, every time)
    assert 0.285 < lowest["floor"] < 0.29


# --- every controller is given them -----------------------------------------------------------------------


def test_the_constraints_reach_every_controller_from_its_build_context() -> None:
    pytest.importorskip("warp")
    pytest.importorskip("casadi")
    from controller.l1_mpc import L1MPCConfig
    from controller.mppi import MPPIConfig, SAMPPIConfig
    from controller.nmpc import NMPCSpec
    from controller.px4_pid import PX4PIDConfig
    from controller.registry import BuildContext, build_controller

    ctx = BuildContext(params=VehicleParams(), control_dt_s=0.01, device="cpu", seed=0, constraints=BOTH)
    sa = build_controller(SAMPPIConfig(nmpc_guidance={"worker": False}), ctx)  # type: ignore[arg-type]
    mppi = build_controller(MPPIConfig(samples=16), ctx)
    l1_mpc = build_controller(L1MPCConfig(), ctx)
    build_controller(PX4PIDConfig(), ctx)  # a cascade of PIDs: no cost to add a barrier to
    for c in (sa, mppi):
        cost = c.engine.cost  # type: ignore[attr-defined]
        assert (cost.barrier_on, cost.floor_on, cost.tube_on, cost.box_on) == (1, 1, 1, 1)
        assert cost.floor_z == pytest.approx(0.29) and cost.tube_r == pytest.approx(0.08)
        assert tuple(cost.box_lo) == pytest.approx((-0.98, -0.98, 0.02))
        assert tuple(cost.box_hi) == pytest.approx((0.98, 0.98, 1.98))
        assert cost.barrier_gain == pytest.approx(WEIGHT / 0.02**2)
    spec = sa.guidance.spec  # type: ignore[attr-defined]
    assert spec.constraints == BOTH and spec.barrier_on
    assert NMPCSpec.model_validate_json(spec.model_dump_json()) == spec  # what a guidance process is sent
    assert l1_mpc.nmpc.cfg.constraints == BOTH  # type: ignore[attr-defined]
    sa.close()  # type: ignore[attr-defined]
