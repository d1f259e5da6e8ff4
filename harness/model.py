"""The quadrotor model: the 13-state layout, the vehicle parameters and the reference dynamics.

This module is the single source of the model. The plant integrates these dynamics; the Warp
rollout kernels and the CasADi NMPC re-express them, and tests compare each against this one.

State layout (nx = 13), world frame ENU (z up), body frame FLU::

    x = [p_W (3), v_W (3), q_WB (4: w, x, y, z), omega_B (3)]

Input u = [f_T, tau_B] (nu = 4): collective thrust along body z (N) and body torques (N m).

Dynamics, paper Eq. (4) with the disturbance augmentation of Eq. (8) and Table I's linear drag::

    p_W'     = v_W
    v_W'     = g + (1/m) R(q_WB) ([0, 0, f_T] + delta_f - D R(q_WB)^T v_W)
    q_WB'    = 0.5 q_WB (x) [0, omega_B]
    omega_B' = J^-1 (tau_B + delta_tau - omega_B x J omega_B)

delta_f and delta_tau are body-frame force and torque disturbances; D = diag(drag).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator

Array = NDArray[np.float64]

NX = 13
NU = 4
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATE = slice(10, 13)
STATE_NAMES = (
    "x_m", "y_m", "z_m",
    "vx_mps", "vy_mps", "vz_mps",
    "qw", "qx", "qy", "qz",
    "wx_radps", "wy_radps", "wz_radps",
)  # fmt: skip

FIXTURES_DIR = Path(__file__).resolve().parent.parent / "fixtures"


class VehicleParams(BaseModel):
    """Physical parameters of a quadrotor (defaults: the paper's Table I)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "table1"
    mass_kg: float = Field(0.772, gt=0)
    inertia_kgm2: tuple[float, float, float] = (2.5e-3, 2.1e-3, 4.3e-3)
    drag_n_per_mps: tuple[float, float, float] = (0.1, 0.1, 0.1)
    motor_tau_s: float = Field(0.033, gt=0)
    arm_length_m: float = Field(0.08, gt=0)
    torque_constant_m: float = Field(0.016, ge=0)
    thrust_map: tuple[float, float, float] = (1e-6, 8.0, 0.0)
    motor_thrust_min_n: float = Field(0.0, ge=0)
    motor_thrust_max_n: float = Field(8.0, gt=0)
    gravity_mps2: float = Field(9.81, gt=0)

    @field_validator("inertia_kgm2")
    @classmethod
    def _positive_inertia(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(v) <= 0:
            raise ValueError("every principal inertia must be > 0")
        return v

    @property
    def inertia(self) -> Array:
        return np.asarray(self.inertia_kgm2, dtype=float)

    @property
    def drag(self) -> Array:
        return np.asarray(self.drag_n_per_mps, dtype=float)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def collective_max_n(self) -> float:
        return 4.0 * self.motor_thrust_max_n

    def thrust_from_command(self, t: Array | float) -> Array:
        """Motor thrust (N) from the normalized motor command t in [0, 1] (paper Eq. 14)."""
        c2, c1, c0 = self.thrust_map
        t = np.clip(t, 0.0, 1.0)
        return np.clip(c2 * t * t + c1 * t + c0, self.motor_thrust_min_n, self.motor_thrust_max_n)

    def command_from_thrust(self, thrust_n: Array | float) -> Array:
        """Inverse of the thrust map: the normalized command t in [0, 1] for a motor thrust."""
        c2, c1, c0 = self.thrust_map
        thrust = np.clip(np.asarray(thrust_n, dtype=float), self.motor_thrust_min_n, self.motor_thrust_max_n)
        # the cancellation-free root of c2 t^2 + c1 t + (c0 - T) = 0
        disc = np.sqrt(np.maximum(c1 * c1 + 4 * c2 * (thrust - c0), 0.0))
        t = 2 * (thrust - c0) / (c1 + disc)
        return np.clip(t, 0.0, 1.0)


def load_vehicle(name_or_path: str) -> VehicleParams:
    """Load vehicle parameters from `fixtures/vehicles/<name>.yaml` or from a YAML path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = FIXTURES_DIR / "vehicles" / f"{name_or_path}.yaml"
    with path.open() as f:
        data = yaml.safe_load(f)
    return VehicleParams.model_validate(data)


# --- rotor geometry -------------------------------------------------------------------------

# PX4 quad-X numbering: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right (body FLU).
# Spin (viewed from above, +1 = counter-clockwise): 1 and 2 CCW, 3 and 4 CW. A CCW rotor's
# reaction torque on the body is about -z.
ROTOR_DIRS_XY = np.array([[1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0]]) / np.sqrt(2.0)
ROTOR_SPIN = np.array([1.0, 1.0, -1.0, -1.0])


def allocation_matrix(params: VehicleParams) -> Array:
    """A (4, 4): [f_T, tau_x, tau_y, tau_z] = A @ [T1, T2, T3, T4] for the quad-X layout."""
    xy = ROTOR_DIRS_XY * params.arm_length_m
    return np.vstack(
        [
            np.ones(4),
            xy[:, 1],  # tau_x = sum y_i T_i
            -xy[:, 0],  # tau_y = -sum x_i T_i
            -ROTOR_SPIN * params.torque_constant_m,
        ]
    )


# --- quaternion helpers (w, x, y, z; Hamilton product) -------------------------------------


def quat_mul(a: Array, b: Array) -> Array:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_to_rot(q: Array) -> Array:
    """R(q_WB) (3, 3): maps body vectors to world vectors."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_rot(r: Array) -> Array:
    """Unit quaternion (w, x, y, z) with w >= 0 from a rotation matrix (3, 3)."""
    r = np.asarray(r, dtype=float)
    return _quat_from_axes(r[None, :, 0], r[None, :, 1], r[None, :, 2])[0]


def quat_from_yaw(yaw_rad: float) -> Array:
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


def attitude_from_acc(acc_w_mps2: Array, yaw_rad: Array | float, gravity_mps2: float) -> Array:
    """The attitudes q_WB (w, x, y, z) whose body z points along the specific force acc + g e3
    and whose heading is yaw_rad (differential flatness of Eq. 4). acc (3,) or (M, 3) and yaw
    scalar or (M,) give (4,) or (M, 4)."""
    acc = np.asarray(acc_w_mps2, dtype=float)
    single = acc.ndim == 1
    acc = np.atleast_2d(acc)
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=float), (len(acc),))
    f = acc + np.array([0.0, 0.0, gravity_mps2])
    n = np.linalg.norm(f, axis=1, keepdims=True)
    z_b = np.where(n > 1e-6, f / np.maximum(n, 1e-12), np.array([0.0, 0.0, 1.0]))
    x_c = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)])
    y_b = np.cross(z_b, x_c)
    ny = np.linalg.norm(y_b, axis=1, keepdims=True)
    y_fallback = np.column_stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)])
    y_b = np.where(ny > 1e-6, y_b / np.maximum(ny, 1e-12), y_fallback)
    x_b = np.cross(y_b, z_b)
    q = _quat_from_axes(x_b, y_b, z_b)
    return q[0] if single else q


def _quat_from_axes(x_b: Array, y_b: Array, z_b: Array) -> Array:
    """(M, 4) unit quaternions, w >= 0, of the rotations with columns x_b, y_b, z_b (M, 3)."""
    r00, r10, r20 = x_b[:, 0], x_b[:, 1], x_b[:, 2]
    r01, r11, r21 = y_b[:, 0], y_b[:, 1], y_b[:, 2]
    r02, r12, r22 = z_b[:, 0], z_b[:, 1], z_b[:, 2]
    # Shepperd: build from the largest of (w, x, y, z)^2, chosen per row
    cands = np.stack(
        [
            np.stack([1 + r00 + r11 + r22, r21 - r12, r02 - r20, r10 - r01], axis=1),
            np.stack([r21 - r12, 1 + r00 - r11 - r22, r01 + r10, r02 + r20], axis=1),
            np.stack([r02 - r20, r01 + r10, 1 - r00 + r11 - r22, r12 + r21], axis=1),
            np.stack([r10 - r01, r02 + r20, r12 + r21, 1 - r00 - r11 + r22], axis=1),
        ]
    )  # (4, M, 4): candidate j is 4 q_j q
    pick = np.argmax(
        np.stack([1 + r00 + r11 + r22, 1 + r00 - r11 - r22, 1 - r00 + r11 - r22, 1 - r00 - r11 + r22]), axis=0
    )
    q = cands[pick, np.arange(len(pick))]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, :1] < 0, -q, q)


def hover_state(pos_w_m: Array, yaw_rad: float = 0.0) -> Array:
    """A state at rest at pos_w_m, level, with the given yaw. Shape (nx,)."""
    x = np.zeros(NX)
    x[POS] = pos_w_m
    x[QUAT] = quat_from_yaw(yaw_rad)
    return x


# --- dynamics -------------------------------------------------------------------------------


def dynamics(
    x: Array,
    thrust_n: float,
    torque_b_nm: Array,
    params: VehicleParams,
    force_dist_b_n: Array | None = None,
    torque_dist_b_nm: Array | None = None,
) -> Array:
    """State derivative (nx,) of Eq. (8) with linear drag on the ground-relative velocity.

    Wind enters as a body force disturbance (see harness.disturbances.Wind), so the drag here
    acts on v_W alone. Written out in scalars: the plant calls it 4000 times a simulated second.
    """
    vx, vy, vz = float(x[3]), float(x[4]), float(x[5])
    qw, qx, qy, qz = float(x[6]), float(x[7]), float(x[8]), float(x[9])
    wx, wy, wz = float(x[10]), float(x[11]), float(x[12])
    r = quat_to_rot(x[QUAT])
    dx, dy, dz = params.drag_n_per_mps
    # body-frame force: thrust, drag on R^T v, disturbance
    fx = -dx * (r[0, 0] * vx + r[1, 0] * vy + r[2, 0] * vz)
    fy = -dy * (r[0, 1] * vx + r[1, 1] * vy + r[2, 1] * vz)
    fz = thrust_n - dz * (r[0, 2] * vx + r[1, 2] * vy + r[2, 2] * vz)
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
) -> Array:
    """One RK4 step of `dynamics` with the input held; the quaternion is renormalized."""

    def f(s: Array) -> Array:
        return dynamics(s, thrust_n, torque_b_nm, params, force_dist_b_n, torque_dist_b_nm)

    k1 = f(x)
    k2 = f(x + 0.5 * dt_s * k1)
    k3 = f(x + 0.5 * dt_s * k2)
    k4 = f(x + dt_s * k3)
    xn = x + (dt_s / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    xn[QUAT] /= np.linalg.norm(xn[QUAT])
    return xn
