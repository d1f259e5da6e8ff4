"""The controllers' model of the quadrotor: paper Eq. (4) with the disturbance augmentation of
Eq. (8), Table I's linear drag, and the rate-loop model. The one definition of each law; the Warp
rollout kernels (controller/mppi_kernels.py) and the CasADi NMPC (controller/nmpc.py) re-express
them and tests compare each against this module.

    p_W'     = v_W
    v_W'     = g + (1/m) R(q_WB) ([0, 0, f_T] + delta_f + f_drag)
    q_WB'    = 0.5 q_WB (x) [0, omega_B]
    omega_B' = J^-1 (tau_B + delta_tau - omega_B x J omega_B)

    f_drag   = -D R^T (v_W - v_air_W)           (drag_force_b; D = diag(drag))
    tau_B    = J K_w (omega_cmd - omega_B)       (rate_loop_torque: PX4's rate loop, as the
                                                  predictive models see it)

delta_f and delta_tau are body-frame force and torque disturbances. The controllers predict with
v_air = 0; the native plant passes the air velocity of the disturbances.
"""

from __future__ import annotations

import math

import numpy as np

from harness.core.rotations import Array, quat_to_rot
from harness.core.state import NX, QUAT
from harness.core.vehicle import VehicleParams


def rate_loop_torque(inertia_kgm2: Array, rate_gain: Array, rate_cmd_b_radps: Array, rate_b_radps: Array) -> Array:
    """tau_B = J K_w (omega_cmd - omega) (3,), N m: the rate-loop model of every predictor."""
    return np.asarray(inertia_kgm2) * np.asarray(rate_gain) * (np.asarray(rate_cmd_b_radps) - rate_b_radps)


def drag_force_b(drag_n_per_mps: Array, r_wb: Array, vel_air_rel_w_mps: Array) -> Array:
    """Linear body drag (3,), N: -D R^T v_rel, v_rel the velocity relative to the air (world)."""
    return -np.asarray(drag_n_per_mps) * (r_wb.T @ vel_air_rel_w_mps)


def lowpass_alpha(dt_s: float, cutoff_hz: float | None) -> float:
    """The gain of a discrete first-order low-pass, y += alpha (x - y), at step dt_s: 1 - e^{-2 pi f dt}
    (1 when cutoff_hz is None: no filter)."""
    return 1.0 if cutoff_hz is None else 1.0 - math.exp(-2 * math.pi * cutoff_hz * dt_s)


def lag_alpha(dt_s: float, tau_s: float) -> float:
    """The same filter written with a time constant: 1 - e^{-dt / tau}."""
    return 1.0 - math.exp(-dt_s / tau_s)


def dynamics(
    x: Array,
    thrust_n: float,
    torque_b_nm: Array,
    params: VehicleParams,
    force_dist_b_n: Array | None = None,
    torque_dist_b_nm: Array | None = None,
    air_vel_w_mps: Array | None = None,
) -> Array:
    """State derivative (nx,) of Eq. (8) with linear drag on the air-relative velocity (still air
    when air_vel_w_mps is None). Written out in scalars: the plant calls it 4000 times a simulated
    second; the drag terms are drag_force_b's."""
    vx, vy, vz = float(x[3]), float(x[4]), float(x[5])
    if air_vel_w_mps is not None:
        ax, ay, az = float(air_vel_w_mps[0]), float(air_vel_w_mps[1]), float(air_vel_w_mps[2])
    else:
        ax = ay = az = 0.0
    rx, ry, rz = vx - ax, vy - ay, vz - az
    qw, qx, qy, qz = float(x[6]), float(x[7]), float(x[8]), float(x[9])
    wx, wy, wz = float(x[10]), float(x[11]), float(x[12])
    r = quat_to_rot(x[QUAT])
    dx, dy, dz = params.drag_n_per_mps
    # body-frame force: thrust, drag on R^T v_rel, disturbance
    fx = -dx * (r[0, 0] * rx + r[1, 0] * ry + r[2, 0] * rz)
    fy = -dy * (r[0, 1] * rx + r[1, 1] * ry + r[2, 1] * rz)
    fz = thrust_n - dz * (r[0, 2] * rx + r[1, 2] * ry + r[2, 2] * rz)
    if force_dist_b_n is not None:
        fx += float(force_dist_b_n[0])
        fy += float(force_dist_b_n[1])
        fz += float(force_dist_b_n[2])
    m = params.mass_kg
    tx, ty, tz = float(torque_b_nm[0]), float(torque_b_nm[1]), float(torque_b_nm[2])
    if torque_dist_b_nm is not None:
        tx += float(torque_dist_b_nm[0])
        ty += float(torque_dist_b_nm[1])
        tz += float(torque_dist_b_nm[2])
    jx, jy, jz = params.inertia_kgm2
    out = np.empty(NX)
    out[0], out[1], out[2] = vx, vy, vz
    out[3] = (r[0, 0] * fx + r[0, 1] * fy + r[0, 2] * fz) / m
    out[4] = (r[1, 0] * fx + r[1, 1] * fy + r[1, 2] * fz) / m
    out[5] = (r[2, 0] * fx + r[2, 1] * fy + r[2, 2] * fz) / m - params.gravity_mps2
    # q' = 0.5 q (x) [0, w]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # J w' = tau - w x (J w)
    out[10] = (tx - (wy * jz * wz - wz * jy * wy)) / jx
    out[11] = (ty - (wz * jx * wx - wx * jz * wz)) / jy
    out[12] = (tz - (wx * jy * wy - wy * jx * wx)) / jz
    return out


def rk4_step(
    x: Array,
    dt_s: float,
    thrust_n: float,
    torque_b_nm: Array,
    params: VehicleParams,
    force_dist_b_n: Array | None = None,
    torque_dist_b_nm: Array | None = None,
    air_vel_w_mps: Array | None = None,
) -> Array:
    """One RK4 step of `dynamics` with the input held; the quaternion is renormalized."""

    def f(s: Array) -> Array:
        return dynamics(s, thrust_n, torque_b_nm, params, force_dist_b_n, torque_dist_b_nm, air_vel_w_mps)

    k1 = f(x)
    k2 = f(x + 0.5 * dt_s * k1)
    k3 = f(x + 0.5 * dt_s * k2)
    k4 = f(x + dt_s * k3)
    xn = x + (dt_s / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    xn[QUAT] /= np.linalg.norm(xn[QUAT])
    return xn
