"""harness.mavlink.frames for ULog arrays (harness.logs): every conversion there and back is the
identity, and the array forms agree with the single-sample forms the MAVLink link uses."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.core import VehicleParams, quat_mul, quat_mul_rows, quat_to_rot
from harness.mavlink import frames

unit_q = (
    st.tuples(*(st.floats(-1, 1, allow_nan=False) for _ in range(4)))
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: q / np.linalg.norm(q))
)
quats = st.lists(unit_q, min_size=1, max_size=6).map(np.array)


def same_rotations(a: np.ndarray, b: np.ndarray) -> bool:
    return all(np.allclose(quat_to_rot(x), quat_to_rot(y), atol=1e-9) for x, y in zip(a, b, strict=True))


@given(quats)
def test_quaternion_rows_there_and_back(q: np.ndarray) -> None:
    back = frames.quats_ned_frd_to_enu_flu(frames.quats_enu_flu_to_ned_frd(q))
    assert same_rotations(back, q)
    assert (back[:, 0] >= 0).all()


@given(quats)
def test_quaternion_rows_agree_with_the_mavlink_conversion(q: np.ndarray) -> None:
    rows = frames.quats_ned_frd_to_enu_flu(q)
    single = np.array([frames.quat_ned_frd_to_enu_flu(x) for x in q])
    assert np.allclose(rows, single, atol=1e-12)


@given(quats, quats)
def test_quat_mul_rows_is_quat_mul_row_by_row(a: np.ndarray, b: np.ndarray) -> None:
    n = min(len(a), len(b))
    assert np.allclose(quat_mul_rows(a[:n], b[:n]), [quat_mul(x, y) for x, y in zip(a[:n], b[:n], strict=True)])


def test_a_level_vehicle_heading_north_in_ned_is_yaw_pi_half_in_enu() -> None:
    """PX4's identity quaternion (level, nose north) is our level vehicle with its nose along +y (north)."""
    q = frames.quats_ned_frd_to_enu_flu(np.array([[1.0, 0.0, 0.0, 0.0]]))[0]
    r = quat_to_rot(q)
    assert np.allclose(r[:, 0], [0, 1, 0], atol=1e-12)  # body x (forward) -> north
    assert np.allclose(r[:, 2], [0, 0, 1], atol=1e-12)  # body z (FLU up) -> world up


@settings(max_examples=50)
@given(st.lists(st.floats(-10 * math.pi, 10 * math.pi, allow_nan=False), min_size=1, max_size=8).map(np.array))
def test_headings_there_and_back(yaw: np.ndarray) -> None:
    back = frames.yaws_ned_from_enu(frames.yaws_enu_from_ned(yaw))
    assert np.allclose(np.cos(back), np.cos(yaw)) and np.allclose(np.sin(back), np.sin(yaw))
    assert np.allclose(frames.yaws_enu_from_ned(yaw), [frames.yaw_ned_from_enu(float(y)) for y in yaw])


@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=1, max_size=8).map(np.array))
def test_thrust_body_there_and_back(z: np.ndarray) -> None:
    assert np.array_equal(frames.thrust_body_frd_from_collective(frames.collective_from_thrust_body_frd(z)), z)


def test_thrust_body_up_is_a_positive_collective() -> None:
    """vehicle_thrust_setpoint's xyz[2] is along FRD z (down): -0.49 is 0.49 of thrust upwards."""
    assert frames.collective_from_thrust_body_frd(np.array([-0.49]))[0] == 0.49


@given(st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=8).map(np.array))
def test_normalized_thrust_arrays_agree_with_the_scalar_form(u: np.ndarray) -> None:
    p = VehicleParams()
    assert np.allclose(frames.normalized_to_thrust_n(u, p), [frames.normalized_to_thrust(float(x), p) for x in u])
    assert np.isnan(frames.normalized_to_thrust_n(np.array([np.nan]), p)).all()
