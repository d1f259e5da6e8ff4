"""`px4_pid`: a PX4-style cascaded controller (position P -> velocity PID -> thrust vector ->
attitude P) that outputs collective thrust plus body rates. The baseline, and the safe fallback.

Structure and default gains follow PX4's multicopter position and attitude controllers
(MPC_XY_P, MPC_XY_VEL_*_ACC, MPC_Z_*, MC_*_P, MPC_TILTMAX_AIR), expressed in ENU/FLU.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from harness.core import (
    CTBR,
    POS,
    QUAT,
    VEL,
    Array,
    Command,
    ControllerConfigBase,
    RefWindow,
    VehicleParams,
    attitude_from_acc,
    quat_mul,
    quat_to_rot,
)


class PX4PIDConfig(ControllerConfigBase):
    type: Literal["px4_pid"] = "px4_pid"
    xy_p: float = Field(0.95, ge=0, description="MPC_XY_P, 1/s")
    z_p: float = Field(1.0, ge=0, description="MPC_Z_P, 1/s")
    xy_vel_p: float = Field(1.8, ge=0, description="MPC_XY_VEL_P_ACC, 1/s")
    xy_vel_i: float = Field(0.4, ge=0, description="MPC_XY_VEL_I_ACC, 1/s^2")
    xy_vel_d: float = Field(0.2, ge=0, description="MPC_XY_VEL_D_ACC")
    z_vel_p: float = Field(4.0, ge=0, description="MPC_Z_VEL_P_ACC, 1/s")
    z_vel_i: float = Field(2.0, ge=0, description="MPC_Z_VEL_I_ACC, 1/s^2")
    z_vel_d: float = Field(0.0, ge=0, description="MPC_Z_VEL_D_ACC")
    vel_i_limit_mps2: float = Field(3.0, gt=0)
    xy_vel_max_mps: float = Field(12.0, gt=0)
    z_vel_max_mps: float = Field(3.0, gt=0)
    tilt_max_rad: float = Field(np.deg2rad(45.0), gt=0, lt=np.pi / 2)
    att_p: tuple[float, float, float] = (6.5, 6.5, 2.8)
    rate_max_radps: tuple[float, float, float] = (np.deg2rad(220.0), np.deg2rad(220.0), np.deg2rad(200.0))


class PX4PID:
    """Cascaded PX4-style controller. Uses only row 0 of the reference window."""

    name = "px4_pid"
    ref_steps = 0
    realtime = False

    def __init__(self, cfg: PX4PIDConfig, params: VehicleParams, control_dt_s: float) -> None:
        self.cfg = cfg
        self.params = params
        self.ref_dt_s = control_dt_s
        self.dt_s = control_dt_s
        self.vel_int = np.zeros(3)
        self.prev_vel_err: Array | None = None
        self._thrust_n = params.hover_thrust_n

    def reset(self, t_s: float, state: Array) -> None:
        self.vel_int = np.zeros(3)
        self.prev_vel_err = None

    def telemetry(self) -> dict[str, float]:
        return {}

    def info(self) -> dict[str, object]:
        return {"output": "ctbr"}

    def close(self) -> None:
        pass

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command:
        c = self.cfg
        g = self.params.gravity_mps2
        pos, vel = state[POS], state[VEL]
        kp = np.array([c.xy_p, c.xy_p, c.z_p])
        vel_sp = ref.vel_w_mps[0] + kp * (ref.pos_w_m[0] - pos)
        xy = np.linalg.norm(vel_sp[:2])
        if xy > c.xy_vel_max_mps:
            vel_sp[:2] *= c.xy_vel_max_mps / xy
        vel_sp[2] = np.clip(vel_sp[2], -c.z_vel_max_mps, c.z_vel_max_mps)

        err = vel_sp - vel
        derr = np.zeros(3) if self.prev_vel_err is None else (err - self.prev_vel_err) / self.dt_s
        self.prev_vel_err = err
        ki = np.array([c.xy_vel_i, c.xy_vel_i, c.z_vel_i])
        self.vel_int = np.clip(self.vel_int + ki * err * self.dt_s, -c.vel_i_limit_mps2, c.vel_i_limit_mps2)
        kv = np.array([c.xy_vel_p, c.xy_vel_p, c.z_vel_p])
        kd = np.array([c.xy_vel_d, c.xy_vel_d, c.z_vel_d])
        acc_sp = ref.acc_w_mps2[0] + kv * err + self.vel_int + kd * derr

        # Thrust vector (specific force) with PX4's tilt limit: keep the vertical part.
        f = acc_sp + np.array([0.0, 0.0, g])
        f[2] = max(f[2], 0.1 * g)
        max_xy = f[2] * np.tan(c.tilt_max_rad)
        fxy = np.linalg.norm(f[:2])
        if fxy > max_xy:
            f[:2] *= max_xy / fxy

        r = quat_to_rot(state[QUAT])
        thrust = self.params.mass_kg * float(f @ r[:, 2])
        thrust = float(np.clip(thrust, 0.0, 0.95 * self.params.collective_max_n))

        q_des = attitude_from_acc(f - np.array([0.0, 0.0, g]), float(ref.yaw_rad[0]), g)

        q = state[QUAT]
        q_err = quat_mul(np.array([q[0], -q[1], -q[2], -q[3]]), q_des)
        if q_err[0] < 0:
            q_err = -q_err
        rate_sp = 2.0 * np.asarray(c.att_p) * q_err[1:]
        rate_sp = np.clip(rate_sp, -np.asarray(c.rate_max_radps), np.asarray(c.rate_max_radps))
        return CTBR(thrust_n=thrust, rate_b_radps=rate_sp)
