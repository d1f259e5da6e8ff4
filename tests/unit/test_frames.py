"""harness.mavlink.frames: every conversion and its inverse is the identity; known attitudes map
to the quaternions PX4 would report."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.core import QUAT, VehicleParams, quat_from_yaw, quat_mul, quat_to_rot
from harness.mavlink import frames

finite = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
unit_q = (
    st.tuples(*(st.floats(-1, 1, allow_nan=False) for _ in range(4)))
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: q / np.linalg.norm(q))
)


def same_rotation(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.allclose(quat_to_rot(a), quat_to_rot(b), atol=1e-9))


@given(vec3)
def test_world_and_body_vector_round_trips(v: np.ndarray) -> None:
    assert np.array_equal(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    assert np.array_equal(frames.frd_to_flu(frames.flu_to_frd(v)), v)


@given(unit_q)
def test_quaternion_round_trips(q: np.ndarray) -> None:
    back = frames.quat_ned_frd_to_enu_flu(frames.quat_enu_flu_to_ned_frd(q))
    assert same_rotation(back, q)
    assert back[0] >= 0
    assert same_rotation(frames.quat_local_frd_to_flu(frames.quat_flu_to_local_frd(q)), q)


@given(unit_q, vec3)
def test_the_px4_quaternion_rotates_converted_vectors_alike(q: np.ndarray, v_flu: np.ndarray) -> None:
    """R_NED_FRD (F v) = C (R_ENU_FLU v): the same physical vector, either way round."""
    q_px4 = frames.quat_enu_flu_to_ned_frd(q)
    lhs = quat_to_rot(q_px4) @ frames.flu_to_frd(v_flu)
    rhs = frames.enu_to_ned(quat_to_rot(q) @ v_flu)
    assert np.allclose(lhs, rhs, atol=1e-6 * (1 + np.abs(v_flu).max()))


@pytest.mark.parametrize(
    ("yaw_enu_deg", "yaw_ned_deg"), [(0.0, 90.0), (90.0, 0.0), (180.0, -90.0), (-90.0, 180.0), (45.0, 45.0)]
)
def test_known_headings_map_to_px4_quaternions(yaw_enu_deg: float, yaw_ned_deg: float) -> None:
    """Level and facing east in ENU (yaw 0) is PX4's yaw +90 deg: q = (cos 45, 0, 0, sin 45)."""
    q = frames.quat_enu_flu_to_ned_frd(quat_from_yaw(math.radians(yaw_enu_deg)))
    half = math.radians(yaw_ned_deg) / 2
    expect = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
    assert same_rotation(q, expect)
    assert math.isclose(abs(math.remainder(frames.yaw_ned_from_enu(math.radians(yaw_enu_deg))
                                           - math.radians(yaw_ned_deg), 2 * math.pi)), 0.0, abs_tol=1e-12)


def test_a_known_roll_maps_to_the_px4_roll() -> None:
    """Facing north (ENU yaw 90 deg, PX4 yaw 0) with the right side down by 30 deg: in FLU that is
    +30 deg about x (y, left, turns up); PX4 reads roll +30 deg about FRD x: q = (cos 15, sin 15, 0, 0)."""
    yaw = quat_from_yaw(math.pi / 2)
    roll_flu = np.array([math.cos(math.radians(15)), math.sin(math.radians(15)), 0.0, 0.0])
    q = frames.quat_enu_flu_to_ned_frd(quat_mul(yaw, roll_flu))
    assert same_rotation(q, np.array([math.cos(math.radians(15)), math.sin(math.radians(15)), 0.0, 0.0]))


@given(st.floats(0.0, 32.0))
def test_thrust_round_trip_on_table1(thrust_n: float) -> None:
    p = VehicleParams()
    t = frames.thrust_to_normalized(thrust_n, p)
    assert 0.0 <= t <= 1.0
    assert math.isclose(frames.normalized_to_thrust(t, p), thrust_n, rel_tol=1e-9, abs_tol=1e-9)


@settings(max_examples=50)
@given(st.floats(0.5, 20.0), st.floats(0.0, 0.8), st.floats(0.0, 1.0))
def test_thrust_round_trip_on_any_quadratic_map(t_max_n: float, fac: float, t: float) -> None:
    """PX4's model (1 - f) u + f u^2 times T_max: normalized -> N -> normalized is the identity,
    and THR_MDL_FAC is recovered from the map."""
    p = VehicleParams(thrust_map=(fac * t_max_n, (1 - fac) * t_max_n, 0.0), motor_thrust_max_n=t_max_n)
    assert math.isclose(frames.thrust_to_normalized(frames.normalized_to_thrust(t, p), p), t, abs_tol=1e-9)
    assert math.isclose(frames.thr_mdl_fac(p), fac, abs_tol=1e-12)


def test_thrust_saturates_at_the_motor_limits() -> None:
    p = VehicleParams()
    assert frames.thrust_to_normalized(-1.0, p) == 0.0
    assert frames.thrust_to_normalized(1e3, p) == pytest.approx(1.0, abs=1e-6)


def test_hover_thrust_is_the_weight() -> None:
    p = VehicleParams(thrust_map=(0.0, 5.0, 0.0), motor_thrust_max_n=5.0, mass_kg=1.0)
    assert math.isclose(frames.hover_thrust_normalized(p), 9.81 / 20.0)


@given(vec3, vec3, unit_q, vec3)
def test_state_round_trip(p: np.ndarray, v: np.ndarray, q: np.ndarray, w: np.ndarray) -> None:
    x = np.concatenate([p, v, q, w])
    back = frames.state_from_px4(*frames.state_to_px4(x))
    assert np.allclose(back[:6], x[:6]) and np.allclose(back[10:], x[10:])
    assert same_rotation(back[QUAT], q)


@given(vec3, unit_q)
def test_body_velocity_round_trip(v: np.ndarray, q: np.ndarray) -> None:
    frd = frames.vel_world_enu_to_body_frd(v, q)
    assert np.allclose(frames.vel_body_frd_to_world_enu(frd, frames.quat_enu_flu_to_ned_frd(q)), v, atol=1e-8)


def test_geodetic_offsets_are_metres() -> None:
    lat, lon, alt = frames.ned_to_geodetic(np.array([111.0, 0.0, -2.0]), 47.0, 8.0, 488.0)
    assert math.isclose((lat - 47.0) * math.pi / 180 * frames.EARTH_RADIUS_M, 111.0, rel_tol=1e-9)
    assert lon == 8.0 and alt == 490.0


@given(vec3, vec3, unit_q, vec3)
def test_odometry_with_body_velocity_round_trip(p: np.ndarray, v: np.ndarray, q: np.ndarray, w: np.ndarray) -> None:
    x = np.concatenate([p, v, q, w])
    pos, _, q_px4, rates = frames.state_to_px4(x)
    back = frames.state_from_odometry(pos, q_px4, frames.vel_world_enu_to_body_frd(v, q), True, rates)
    assert np.allclose(back[:6], x[:6], atol=1e-8) and same_rotation(back[QUAT], q)


@given(vec3, unit_q)
def test_mocap_local_frd_round_trip(p: np.ndarray, q: np.ndarray) -> None:
    pf, qf = frames.mocap_to_local_frd(p, q)
    assert np.allclose(pf, [p[0], -p[1], -p[2]])
    p2, q2 = frames.mocap_from_local_frd(pf, qf)
    assert np.array_equal(p2, p) and same_rotation(q2, q)


def test_frames_imports_nothing_of_the_project_but_the_core() -> None:
    import ast
    from pathlib import Path

    tree = ast.parse(Path(frames.__file__).read_text())
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    project = {m for m in mods if m.split(".")[0] in ("harness", "controller", "cli")}
    assert project == {"harness.core"}


def test_the_sih_vehicle_file_serves_px4_v1_16_defaults() -> None:
    """fixtures/vehicles/px4_sih.yaml, served by sim-vehicle, reads back as PX4's SIH_* defaults."""
    pytest.importorskip("pymavlink")
    from harness.mavlink.sim_vehicle import default_params
    from harness.scenario_io import load_vehicle

    p = {k: v for k, (v, _) in default_params(load_vehicle("px4_sih")).items()}
    expect = {"SIH_MASS": 1.0, "SIH_IXX": 0.025, "SIH_IYY": 0.025, "SIH_IZZ": 0.030, "SIH_T_MAX": 5.0,
              "SIH_Q_MAX": 0.1, "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2, "SIH_KDV": 1.0, "SIH_T_TAU": 0.05,
              "THR_MDL_FAC": 0.0}  # fmt: skip
    for k, v in expect.items():
        assert p[k] == pytest.approx(v, abs=1e-6), k
    assert p["MPC_THR_HOVER"] == pytest.approx(9.80665 / 20, abs=1e-4)
