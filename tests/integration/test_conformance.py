"""Every registry entry meets its Protocol: controllers, plants, disturbances and trajectories.

Adding an entry without an example here fails `test_every_entry_has_an_example`."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from controller.registry import CONTROLLERS, BuildContext, ControllerBuildError, build_controller
from harness.core import CTBR, POS, Effect, VehicleParams, Wrench, hover_state
from harness.disturbances import DISTURBANCES, make_disturbance
from harness.plants import PLANTS, PlantBuildError, make_plant
from harness.trajectories import TRAJECTORIES, make_trajectory, ref_window

EXAMPLES: dict[str, dict[str, dict[str, object]]] = {
    "disturbance": {
        "wind": {"vel_w_mps": [2.0, 1.0, 0.0]},
        "fan_gust": {"pos_w_m": [0.0, -2.0, 1.0], "dir_w": [0.0, 1.0, 0.0]},
        "body_force": {"force_b_n": [0.0, 0.0, -1.0]},
        "force_pulses": {"force_b_n": [0.0, 0.0, -6.0], "rate_hz": 5.0},
        "actuator_noise": {},
        "process_noise": {},
        "dryden": {"mean_wind_w_mps": [3.0, 0.0, 0.0], "severity": "light"},
    },
    "trajectory": {"hover": {}, "circle": {}, "lemniscate": {}, "star": {}, "sharp_star": {}},
    "controller": {name: {} for name in ("px4_pid", "mppi", "l1_mppi", "sa_mppi", "l1_mpc")},
    "plant": {"px4_like": {}, "rotorpy": {}, "jsbsim": {"turbulence": {"severity": "light"}}, "model": {}},
}
OVERRIDES = {"mppi": {"samples": 512}, "l1_mppi": {"samples": 512}}  # smaller K: the Protocol, not speed


def test_every_entry_has_an_example() -> None:
    for role, registry in (("disturbance", DISTURBANCES), ("trajectory", TRAJECTORIES), ("controller", CONTROLLERS),
                           ("plant", PLANTS)):  # fmt: skip
        assert sorted(registry) == sorted(EXAMPLES[role]), role


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_every_trajectory_is_finite_and_its_derivatives_agree(name: str) -> None:
    traj = make_trajectory(TRAJECTORIES[name].config.model_validate({"type": name, **EXAMPLES["trajectory"][name]}))
    h = 1e-5
    for t in np.linspace(0.0, 9.0, 37):
        p, v, a = traj.pos_vel_acc(float(t))
        assert np.isfinite(p).all() and np.isfinite(v).all() and np.isfinite(a).all()
        p1, v1, _ = traj.pos_vel_acc(float(t) + h)
        assert np.allclose((p1 - p) / h, v, atol=1e-3) and np.allclose((v1 - v) / h, a, atol=1e-2)
    w = ref_window(traj, 1.0, 10, 0.1)
    assert w.pos_w_m.shape == (11, 3) and w.yaw_rad.shape == (11,)


@pytest.mark.parametrize("name", sorted(DISTURBANCES))
def test_every_disturbance_gives_a_finite_seeded_effect(name: str, params: VehicleParams) -> None:
    cfg = DISTURBANCES[name].config.model_validate({"type": name, **EXAMPLES["disturbance"][name]})
    x = hover_state(np.array([0.0, 0.0, 1.0]))
    a = [make_disturbance(cfg, params, np.random.default_rng(5)).effect(0.5, x) for _ in range(2)]
    for e in a:
        assert isinstance(e, Effect)
        for v in (e.force_b_n, e.torque_b_nm, e.air_vel_w_mps):
            assert v.shape == (3,) and np.isfinite(v).all()
    assert np.array_equal(a[0].force_b_n, a[1].force_b_n)  # the same seed, the same draw


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_every_plant_holds_a_hover(name: str, params: VehicleParams) -> None:
    """Open loop at the hover thrust for 1 s: the plant stays near the start, reports a 13-state
    and four motor thrusts that sum to the weight."""
    try:
        plant = make_plant(PLANTS[name].config.model_validate({"type": name, **EXAMPLES["plant"][name]}), params)
    except PlantBuildError as e:
        pytest.skip(str(e))
    x0 = hover_state(np.array([0.0, 0.0, 1.0]))
    plant.reset(x0)
    for _ in range(1000):
        plant.step(1e-3, CTBR(params.hover_thrust_n, np.zeros(3)), Effect())
    assert plant.state.shape == (13,)
    assert np.linalg.norm(plant.state[POS] - x0[POS]) < 0.05
    assert plant.motor_thrusts_n.sum() == pytest.approx(params.hover_thrust_n, rel=0.02)
    plant.step(1e-3, Wrench(params.hover_thrust_n, np.zeros(3)), Effect())
    assert isinstance(plant.info(), dict)


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_every_plant_starts_with_the_motors_it_is_given(name: str, params: VehicleParams) -> None:
    """reset(state, motor_thrusts_n) (a ground contact holding the body, the motors spinning on):
    the plant reports those motors, and from motors at rest under a full command they spin up
    through their lag (not at once), so a vehicle on the ground lifts off as its motors come up."""
    try:
        plant = make_plant(PLANTS[name].config.model_validate({"type": name, **EXAMPLES["plant"][name]}), params)
    except PlantBuildError as e:
        pytest.skip(str(e))
    x0 = hover_state(np.array([0.0, 0.0, 1.0]))
    given = np.array([0.5, 1.0, 1.5, 2.0])
    plant.reset(x0, given)
    if name == "model":  # the controllers' model has no motors: its collective is what it is given, at once
        assert plant.motor_thrusts_n.sum() == pytest.approx(given.sum())
        return
    assert plant.motor_thrusts_n == pytest.approx(given, rel=1e-6)
    assert plant.state == pytest.approx(x0, abs=1e-12)  # (JSBSim's own frames round)
    plant.reset(x0, np.zeros(4))
    assert plant.motor_thrusts_n == pytest.approx(np.zeros(4), abs=1e-9)
    full = CTBR(4 * params.motor_thrust_max_n, np.zeros(3))
    plant.step(1e-3, full, Effect())
    first = plant.motor_thrusts_n.sum()
    for _ in range(199):
        plant.step(1e-3, full, Effect())
    assert 0.0 < first < 0.2 * plant.motor_thrusts_n.sum()


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_returns_a_command_within_the_vehicle_limits(name: str, params: VehicleParams) -> None:
    entry = CONTROLLERS[name]
    if entry.extra == "warp" and importlib.util.find_spec("warp") is None:
        pytest.skip("needs the warp extra")
    data = {"type": name, **EXAMPLES["controller"][name], **OVERRIDES.get(name, {})}
    try:
        ctrl = build_controller(entry.config.model_validate(data), BuildContext(params, 0.01, "cpu", 0))
    except ControllerBuildError as e:
        pytest.skip(str(e))
    from harness.trajectories import CircleConfig

    traj = make_trajectory(CircleConfig(type="circle"))
    x = hover_state(traj.pos_vel_acc(0.0)[0] + np.array([0.05, 0.0, -0.03]))
    try:
        ctrl.reset(0.0, x)
        for k in range(5):
            ref = ref_window(traj, 0.01 * k, ctrl.ref_steps, ctrl.ref_dt_s)
            cmd = ctrl.update(0.01 * k, x, ref)
            assert isinstance(cmd, CTBR | Wrench)
            assert 0.0 <= cmd.thrust_n <= params.collective_max_n + 1e-6
            body = cmd.rate_b_radps if isinstance(cmd, CTBR) else cmd.torque_b_nm
            assert np.asarray(body).shape == (3,) and np.isfinite(body).all()
            assert all(np.isfinite(v) for v in ctrl.telemetry().values())
        assert isinstance(ctrl.info(), dict) and ctrl.name == name
    finally:
        ctrl.close()
