"""The one place that knows NED/FRD: conversions between the harness's frames and PX4's.

The harness is ENU (world: x east, y north, z up) and FLU (body: x forward, y left, z up), with
q_WB = (w, x, y, z) mapping body vectors to world vectors. PX4 is NED (world: x north, y east,
z down) and FRD (body: x forward, y right, z down), with q = (w, x, y, z) mapping FRD body
vectors to NED world vectors (MAVLink's ATTITUDE_QUATERNION and ODOMETRY.q).

    p_NED = C p_ENU,  C = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]      (C = C^T = C^-1)
    v_FRD = F v_FLU,  F = diag(1, -1, -1)                          (F = F^-1)
    R_NED_FRD = C R_ENU_FLU F     i.e. q_NED_FRD = q_C (x) q_WB (x) q_F
    q_C = (0, 1/sqrt2, 1/sqrt2, 0) (180 deg about the NE bisector), q_F = (0, 1, 0, 0)

A mocap world frame is taken to be ENU-like (x forward, y left, z up, any heading); PX4 takes it
as MAV_FRAME_LOCAL_FRD: the same flip F on the world axes.

Thrust: PX4's offboard thrust is normalized in [0, 1]. With its linear thrust model
(THR_MDL_FAC = 0, the SIH's) each motor gives thrust_map(u) for command u, so the collective
thrust of a level, torque-free command t is 4 thrust_map(t). This module inverts that with the
vehicle file's thrust map: collective N <-> normalized t.
"""

from __future__ import annotations

import math

import numpy as np

from harness.core import NX, POS, QUAT, RATE, VEL, Array, VehicleParams, quat_mul, quat_mul_rows, quat_to_rot

N_MOTORS = 4
_S = 1.0 / math.sqrt(2.0)
Q_NED_ENU = np.array([0.0, _S, _S, 0.0])  # rotates ENU vectors into NED (and back: its own inverse)
Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x
_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLIP = np.array([1.0, -1.0, -1.0])


def enu_to_ned(v_enu: Array) -> Array:
    """A world vector (3,) or (M, 3), ENU -> NED."""
    v = np.asarray(v_enu, dtype=float)
    return v[..., [1, 0, 2]] * np.array([1.0, 1.0, -1.0])


ned_to_enu = enu_to_ned  # the swap is its own inverse


def flu_to_frd(v_flu: Array) -> Array:
    """A body vector or body rates (3,) or (M, 3), FLU -> FRD."""
    return np.asarray(v_flu, dtype=float) * _FLIP


frd_to_flu = flu_to_frd
local_flu_to_frd = flu_to_frd  # an ENU-like mocap world frame -> MAV_FRAME_LOCAL_FRD (same flip)
local_frd_to_flu = flu_to_frd


def _canonical(q: Array) -> Array:
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quat_enu_flu_to_ned_frd(q_wb: Array) -> Array:
    """Our q_WB (w, x, y, z; ENU <- FLU) -> PX4's q (w, x, y, z; NED <- FRD), with w >= 0."""
    return _canonical(quat_mul(quat_mul(Q_NED_ENU, np.asarray(q_wb, dtype=float)), Q_FLU_FRD))


def quat_ned_frd_to_enu_flu(q_ned_frd: Array) -> Array:
    """PX4's q (NED <- FRD) -> our q_WB (ENU <- FLU), with w >= 0."""
    return _canonical(quat_mul(quat_mul(Q_NED_ENU, np.asarray(q_ned_frd, dtype=float)), Q_FLU_FRD))


def quat_flu_to_local_frd(q_wb: Array) -> Array:
    """Our q_WB in an ENU-like mocap frame -> the quaternion of MAV_FRAME_LOCAL_FRD (w >= 0)."""
    return _canonical(quat_mul(quat_mul(Q_FLU_FRD, np.asarray(q_wb, dtype=float)), Q_FLU_FRD))


quat_local_frd_to_flu = quat_flu_to_local_frd


def yaw_ned_from_enu(yaw_enu_rad: float) -> float:
    """Heading: ENU yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise), in (-pi, pi]."""
    return math.remainder(math.pi / 2 - yaw_enu_rad, 2 * math.pi)


def euler_from_quat(q: Array) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad, ZYX, of a quaternion (w, x, y, z): PX4's ATTITUDE angles of its q."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def thrust_to_normalized(thrust_n: float, params: VehicleParams) -> float:
    """Collective thrust (N) -> PX4's normalized thrust in [0, 1] (each motor at thrust_n / 4)."""
    return float(params.command_from_thrust(thrust_n / N_MOTORS))


def normalized_to_thrust(thrust_norm: float, params: VehicleParams) -> float:
    """PX4's normalized thrust in [0, 1] -> collective thrust (N)."""
    return float(N_MOTORS * params.thrust_from_command(thrust_norm))


def thr_mdl_fac(params: VehicleParams) -> float:
    """PX4's THR_MDL_FAC for the vehicle's thrust map: T / T_max = (1 - f) u + f u^2 per motor, so
    f = c2 / (c1 + c2) (c0 = 0). Raises ValueError for a map PX4 cannot express (c0 != 0)."""
    c2, c1, c0 = params.thrust_map
    if abs(c0) > 1e-9 * max(abs(c1), 1.0):
        raise ValueError(f"thrust_map c0 = {c0}: PX4's thrust model has no offset")
    return float(c2 / (c1 + c2))


def hover_thrust_normalized(params: VehicleParams) -> float:
    """MPC_THR_HOVER predicted from the vehicle file: the normalized thrust holding m g."""
    return thrust_to_normalized(params.hover_thrust_n, params)


def state_to_px4(x: Array) -> tuple[Array, Array, Array, Array]:
    """Our 13-state (nx,) -> (pos_ned_m (3,), vel_ned_mps (3,), q_ned_frd (4,), rate_frd_radps (3,))."""
    x = np.asarray(x, dtype=float)
    return enu_to_ned(x[POS]), enu_to_ned(x[VEL]), quat_enu_flu_to_ned_frd(x[QUAT]), flu_to_frd(x[RATE])


def state_from_px4(pos_ned_m: Array, vel_ned_mps: Array, q_ned_frd: Array, rate_frd_radps: Array) -> Array:
    """PX4's position, velocity (world NED), attitude and body rates -> our 13-state (nx,)."""
    x = np.empty(NX)
    x[POS] = ned_to_enu(pos_ned_m)
    x[VEL] = ned_to_enu(vel_ned_mps)
    x[QUAT] = quat_ned_frd_to_enu_flu(q_ned_frd)
    x[RATE] = frd_to_flu(rate_frd_radps)
    return x


def vel_body_frd_to_world_enu(vel_frd_mps: Array, q_ned_frd: Array) -> Array:
    """ODOMETRY's velocity in MAV_FRAME_BODY_FRD (3,) -> world ENU (3,)."""
    r_wb = quat_to_rot(quat_ned_frd_to_enu_flu(q_ned_frd))
    return r_wb @ frd_to_flu(vel_frd_mps)


def vel_world_enu_to_body_frd(vel_enu_mps: Array, q_wb: Array) -> Array:
    """World ENU velocity (3,) -> the body FRD velocity PX4 sends in ODOMETRY (3,)."""
    return flu_to_frd(quat_to_rot(np.asarray(q_wb, dtype=float)).T @ np.asarray(vel_enu_mps, dtype=float))


EARTH_RADIUS_M = 6371000.0


def ned_to_geodetic(pos_ned_m: Array, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> Array:
    """Local NED (3,) -> (lat_deg, lon_deg, alt_m) on a local tangent plane at home (for
    GLOBAL_POSITION_INT; good to centimetres over a flight arena)."""
    n, e, d = (float(v) for v in pos_ned_m)
    lat = home_lat_deg + math.degrees(n / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg))))
    return np.array([lat, lon, home_alt_m - d])


def state_from_odometry(
    pos_ned_m: Array, q_ned_frd: Array, vel_mps: Array, vel_in_body_frd: bool, rate_frd_radps: Array,
    local: str = "ned",
) -> Array:
    """An ODOMETRY message (position in LOCAL_NED; velocity in BODY_FRD when vel_in_body_frd, else
    LOCAL_NED) -> our 13-state (nx,). With local = "mocap_frd" PX4's local frame is a mocap's
    (EKF2 fusing the vision yaw takes the vision frame, MAV_FRAME_LOCAL_FRD, as its own): what PX4
    calls NED is then the mocap's FRD, and the state comes back in the mocap's ENU-like frame."""
    if local == "ned":
        vel_ned = enu_to_ned(vel_body_frd_to_world_enu(vel_mps, q_ned_frd)) if vel_in_body_frd else vel_mps
        return state_from_px4(pos_ned_m, vel_ned, q_ned_frd, rate_frd_radps)
    if local != "mocap_frd":
        raise ValueError(f"unknown local frame {local!r}")
    x = np.empty(NX)
    x[POS], x[QUAT] = mocap_from_local_frd(np.asarray(pos_ned_m, dtype=float), q_ned_frd)
    r_wb = quat_to_rot(x[QUAT])
    vel = np.asarray(vel_mps, dtype=float)
    x[VEL] = r_wb @ frd_to_flu(vel) if vel_in_body_frd else local_frd_to_flu(vel)
    x[RATE] = frd_to_flu(rate_frd_radps)
    return x


def state_to_local_frd(x: Array) -> tuple[Array, Array, Array, Array]:
    """Our 13-state in a mocap's ENU-like frame -> (pos, vel, q, rate) as PX4 reports them when its
    local frame is the mocap's MAV_FRAME_LOCAL_FRD (state_from_odometry's local = "mocap_frd")."""
    x = np.asarray(x, dtype=float)
    p, q = mocap_to_local_frd(x[POS], x[QUAT])
    return p, local_flu_to_frd(x[VEL]), q, flu_to_frd(x[RATE])


def geodetic_to_ned(lla: tuple[float, float, float], origin_lla: tuple[float, float, float]) -> Array:
    """(lat_deg, lon_deg, alt_m) -> local NED (3,) at origin_lla: ned_to_geodetic's inverse."""
    lat, lon, alt = lla
    lat0, lon0, alt0 = origin_lla
    n = math.radians(lat - lat0) * EARTH_RADIUS_M
    e = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.array([n, e, alt0 - alt])


def state_from_hil_state(
    lla: tuple[float, float, float], origin_lla: tuple[float, float, float], ground_alt_m: float,
    q_ned_frd: Array, vel_ned_mps: Array, rate_frd_radps: Array,
) -> Array:
    """HIL_STATE_QUATERNION (SITL's ground truth: geodetic position, NED velocity, NED<-FRD
    attitude, FRD rates; the caller scales its integers: 1e-7 deg, mm, cm/s) -> our 13-state in the
    local ENU frame at origin_lla, z measured from ground_alt_m (the take-off point)."""
    ned = geodetic_to_ned(lla, origin_lla)
    ned[2] = ground_alt_m - lla[2]
    return state_from_px4(ned, vel_ned_mps, q_ned_frd, rate_frd_radps)


PWM_MIN_US, PWM_MAX_US = 1000.0, 2000.0  # PX4's default PWM_MAIN_MIN / MAX


def motor_outputs_normalized(raw: Array) -> tuple[str, Array]:
    """ACTUATOR_OUTPUT_STATUS' first four outputs -> (how they read, normalized [0, 1]). PX4 sends
    its raw outputs: PWM in microseconds on hardware (taken with PX4's default 1000-2000 us range),
    or already normalized values; a value above 2 is read as PWM."""
    raw = np.asarray(raw, dtype=float)
    if np.nanmax(np.abs(raw), initial=0.0) > 2.0:
        return "pwm_us", np.clip((raw - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US), 0.0, 1.0)
    return "normalized", np.clip(raw, 0.0, 1.0)


def mocap_to_local_frd(pos_w_m: Array, q_wb: Array) -> tuple[Array, Array]:
    """A mocap pose in its ENU-like world frame -> (position, quaternion) in MAV_FRAME_LOCAL_FRD."""
    return local_flu_to_frd(pos_w_m), quat_flu_to_local_frd(q_wb)


def mocap_from_local_frd(pos_frd_m: Array, q_frd: Array) -> tuple[Array, Array]:
    """MAV_FRAME_LOCAL_FRD (position, quaternion) -> the mocap's ENU-like pose."""
    return local_frd_to_flu(pos_frd_m), quat_local_frd_to_flu(q_frd)


# --- ULog samples (harness.logs): arrays of PX4 topic fields, (M, k) -------------------------------
# PX4's uORB topics use the same frames as MAVLink: vehicle_local_position and trajectory_setpoint
# in NED, vehicle_attitude's q NED <- FRD, body rates and thrust_body (and vehicle_thrust_setpoint's
# xyz) in FRD, the collective thrust along -z of FRD, yaw from north clockwise.


def _canonical_rows(q: Array) -> Array:
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, :1] < 0, -q, q)


def quats_ned_frd_to_enu_flu(q_ned_frd: Array) -> Array:
    """PX4 quaternions (M, 4) (w, x, y, z; NED <- FRD) -> our q_WB (M, 4) (ENU <- FLU), w >= 0."""
    return _canonical_rows(quat_mul_rows(quat_mul_rows(Q_NED_ENU, np.asarray(q_ned_frd, dtype=float)), Q_FLU_FRD))


def quats_enu_flu_to_ned_frd(q_wb: Array) -> Array:
    """Our q_WB (M, 4) -> PX4's quaternions (M, 4) (NED <- FRD), w >= 0."""
    return _canonical_rows(quat_mul_rows(quat_mul_rows(Q_NED_ENU, np.asarray(q_wb, dtype=float)), Q_FLU_FRD))


def collective_from_thrust_body_frd(thrust_body_z: Array) -> Array:
    """vehicle_thrust_setpoint.xyz[2] / vehicle_rates_setpoint.thrust_body[2] (FRD z, normalized,
    negative up) -> the normalized collective thrust (M,), positive up."""
    return -np.asarray(thrust_body_z, dtype=float)


thrust_body_frd_from_collective = collective_from_thrust_body_frd  # the sign flip is its own inverse


def yaws_enu_from_ned(yaw_ned_rad: Array) -> Array:
    """Headings (M,): NED yaw (from north, clockwise) <-> ENU yaw (from east, counter-clockwise),
    wrapped to [-pi, pi); its own inverse (up to the wrap)."""
    y = math.pi / 2 - np.asarray(yaw_ned_rad, dtype=float)
    return (y + math.pi) % (2 * math.pi) - math.pi


yaws_ned_from_enu = yaws_enu_from_ned


def normalized_to_thrust_n(thrust_norm: Array, params: VehicleParams) -> Array:
    """normalized_to_thrust for arrays (M,): PX4's normalized thrust -> collective N (NaN stays NaN)."""
    u = np.asarray(thrust_norm, dtype=float)
    return np.where(np.isfinite(u), N_MOTORS * params.thrust_from_command(np.nan_to_num(u)), np.nan)
