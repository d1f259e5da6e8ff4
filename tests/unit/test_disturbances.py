from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from harness.core import QUAT, VehicleParams, drag_force_b, hover_state, quat_to_rot
from harness.disturbances import (
    BodyForce,
    BodyForceConfig,
    FanGust,
    FanGustConfig,
    Wind,
    WindConfig,
    make_disturbances,
)
from harness.scenario import DisturbanceConfig

ADAPTER: TypeAdapter[object] = TypeAdapter(DisturbanceConfig)


def test_wind_is_air_velocity_and_the_drag_law_gives_its_force(params: VehicleParams) -> None:
    rng = np.random.default_rng(0)
    wind = Wind(WindConfig(type="wind", vel_w_mps=(3.0, 0.0, 0.0)), params, rng)
    level = hover_state(np.zeros(3))
    e = wind.effect(0.0, level)
    assert np.allclose(e.air_vel_w_mps, [3.0, 0.0, 0.0]) and np.allclose(e.force_b_n, 0.0)
    # at rest in the wind the linear drag pushes downwind: f_B = -D R^T (0 - v_air)
    assert np.allclose(drag_force_b(params.drag, quat_to_rot(level[QUAT]), -e.air_vel_w_mps), [0.3, 0.0, 0.0])
    yawed = hover_state(np.zeros(3), yaw_rad=np.pi / 2)  # body x along world y: world +x is body -y
    f = drag_force_b(params.drag, quat_to_rot(yawed[QUAT]), -wind.effect(0.0, yawed).air_vel_w_mps)
    assert np.allclose(f, [0.0, -0.3, 0.0], atol=1e-12)


def test_wind_waits_for_its_start_time(params: VehicleParams) -> None:
    wind = Wind(WindConfig(type="wind", vel_w_mps=(3.0, 0.0, 0.0), start_s=2.0), params, np.random.default_rng(0))
    x = hover_state(np.zeros(3))
    assert np.allclose(wind.effect(1.9, x).air_vel_w_mps, 0.0)
    assert np.allclose(wind.effect(2.0, x).air_vel_w_mps, [3.0, 0, 0])


def _fan(params: VehicleParams, **kw: object) -> FanGust:
    cfg = FanGustConfig.model_validate({"type": "fan_gust", "pos_w_m": (0, 0, 1), "dir_w": (0, 2, 0), **kw})
    return FanGust(cfg, params, np.random.default_rng(0))


def test_fan_decays_with_distance_and_angle(params: VehicleParams) -> None:
    fan = _fan(params, outlet_speed_mps=4.1, core_length_m=0.5)
    on_axis = [fan.air_speed_mps(np.array([0.0, s, 1.0])) for s in (0.25, 0.5, 1.0, 2.0, 4.0)]
    assert on_axis[0] == pytest.approx(4.1) and on_axis[1] == pytest.approx(4.1)
    assert on_axis[1] > on_axis[2] > on_axis[3] > on_axis[4] > 0
    assert on_axis[2] == pytest.approx(4.1 * 0.5)
    assert fan.air_speed_mps(np.array([0.5, 1.0, 1.0])) < on_axis[2]  # off axis
    assert fan.air_speed_mps(np.array([0.0, -1.0, 1.0])) == 0.0  # behind the fan


def test_fan_blows_on_its_schedule_and_pushes_downstream(params: VehicleParams) -> None:
    fan = _fan(params, on_s=[(1.0, 2.0), (3.0, 4.0)])
    x = hover_state(np.array([0.0, 1.0, 1.0]))
    assert np.allclose(fan.effect(0.5, x).air_vel_w_mps, 0.0)
    f = fan.effect(1.5, x).air_vel_w_mps
    assert f[1] > 0 and abs(f[0]) < 1e-12
    assert np.allclose(fan.effect(2.5, x).air_vel_w_mps, 0.0)
    assert fan.effect(3.5, x).air_vel_w_mps[1] > 0


def test_body_force_is_constant_in_the_body_frame(params: VehicleParams) -> None:
    d = BodyForce(BodyForceConfig(type="body_force", force_b_n=(0.0, 0.0, -1.5)), params, np.random.default_rng(0))
    tilted = hover_state(np.zeros(3))
    tilted[6:10] = [np.cos(0.3), np.sin(0.3), 0, 0]
    assert np.allclose(d.effect(3.0, tilted).force_b_n, [0, 0, -1.5])


def test_force_pulses_come_at_seeded_poisson_times_and_stop_at_end(params: VehicleParams) -> None:
    """On-time fraction of pulses width w at rate r (exponential gaps after each pulse): r w / (1 + r w);
    the same seed the same pulses, another seed others; none starts at or after end_s."""
    cfg = ADAPTER.validate_python(
        {"type": "force_pulses", "force_b_n": [0, 0, -6], "width_s": 0.25, "rate_hz": 0.667, "start_s": 1.0,
         "end_s": 900.0}
    )  # fmt: skip
    x = hover_state(np.zeros(3))
    t = np.arange(0.0, 1000.0, 0.01)

    def on(seed: int) -> np.ndarray:
        d = make_disturbances([cfg], params, seed=seed)
        return np.array([d.effect(float(ti), x).force_b_n[2] for ti in t])

    a, b = on(5), on(6)
    assert np.array_equal(a, on(5)) and not np.array_equal(a, b)
    assert set(np.unique(a)) == {-6.0, 0.0}
    assert not a[t < 1.0].any() and not a[t >= 900.25].any()
    frac = np.count_nonzero(a[(t >= 1.0) & (t < 900.0)]) / np.count_nonzero((t >= 1.0) & (t < 900.0))
    rw = 0.667 * 0.25
    assert frac == pytest.approx(rw / (1 + rw), rel=0.1)  # ~540 pulses: the on-time's sampling error ~4 %
    edges = np.flatnonzero(np.diff((a != 0).astype(int)) == 1)
    lengths = np.flatnonzero(np.diff((a != 0).astype(int)) == -1)[: len(edges)] - edges[: len(edges)]
    # each pulse 0.25 s on the 10 ms grid (two merge where a gap is under a tick: ~0.7 % of gaps)
    assert np.median(lengths) * 0.01 == pytest.approx(0.25) and np.all(lengths * 0.01 >= 0.24)
    assert np.mean(np.abs(lengths * 0.01 - 0.25) <= 0.011) > 0.97


def test_noise_is_seeded(params: VehicleParams) -> None:
    cfgs = [
        ADAPTER.validate_python({"type": "actuator_noise", "std_n": 0.1}),
        ADAPTER.validate_python({"type": "process_noise"}),
    ]
    x = hover_state(np.zeros(3))
    a = [make_disturbances(cfgs, params, seed=3).effect(0.0, x).force_b_n for _ in range(2)]
    b = make_disturbances(cfgs, params, seed=4).effect(0.0, x).force_b_n
    assert np.array_equal(a[0], a[1])
    assert not np.array_equal(a[0], b)


def test_actuator_noise_has_the_motor_statistics(params: VehicleParams) -> None:
    cfg = ADAPTER.validate_python({"type": "actuator_noise", "std_n": 0.1})
    d = make_disturbances([cfg], params, seed=0)
    x = hover_state(np.zeros(3))
    fz = np.array([d.effect(0.0, x).force_b_n[2] for _ in range(4000)])
    assert abs(fz.mean()) < 0.02
    assert fz.std() == pytest.approx(0.2, rel=0.05)  # sum of four motors: 2 x 0.1


@pytest.mark.parametrize(
    "bad",
    [
        {"type": "fan_gust", "pos_w_m": (0, 0, 0), "dir_w": (0, 0, 0)},
        {"type": "fan_gust", "pos_w_m": (0, 0, 0), "dir_w": (1, 0, 0), "on_s": [(2.0, 1.0)]},
        {"type": "actuator_noise", "std_n": -1},
        {"type": "wind", "vel_w_mps": (1, 0)},
        {"type": "gale"},
    ],
)
def test_bad_disturbances_are_rejected(bad: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        ADAPTER.validate_python(bad)
