"""`px4_pid` for B vehicles at once (harness.core.batch's BatchController): controller.px4_pid's
cascade (position P -> velocity PID -> thrust vector with the tilt limit -> attitude P -> body
rates) as one Warp kernel, a thread a vehicle, each with its own gains and vehicle.

Shapes: gains (B, 21) float32 (columns in GAIN_NAMES' order), vel_int / prev_err (B, 3), has_prev
(B,) int32; the loop's state (B, 13), ref (B, T, 10), alive (B,), cmd (B, 4) = [thrust_n, rate_b_radps].
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from controller.mppi_kernels import reference_pose
from controller.px4_pid import PX4PIDConfig
from harness.core import VehicleParams

wp.set_module_options({"enable_backward": False})  # forward only: nothing differentiates the PID

GAIN_NAMES = (
    "xy_p", "z_p", "xy_vel_p", "xy_vel_i", "xy_vel_d", "z_vel_p", "z_vel_i", "z_vel_d", "vel_i_limit_mps2",
    "xy_vel_max_mps", "z_vel_max_mps", "tilt_max_rad", "att_p_x", "att_p_y", "att_p_z", "rate_max_x", "rate_max_y",
    "rate_max_z", "mass_kg", "gravity_mps2", "thrust_max_n",
)  # fmt: skip
N_GAINS = len(GAIN_NAMES)


def gains_row(cfg: PX4PIDConfig, params: VehicleParams) -> list[float]:
    return [
        cfg.xy_p, cfg.z_p, cfg.xy_vel_p, cfg.xy_vel_i, cfg.xy_vel_d, cfg.z_vel_p, cfg.z_vel_i, cfg.z_vel_d,
        cfg.vel_i_limit_mps2, cfg.xy_vel_max_mps, cfg.z_vel_max_mps, cfg.tilt_max_rad, *cfg.att_p,
        *cfg.rate_max_radps, params.mass_kg, params.gravity_mps2, 0.95 * params.collective_max_n,
    ]  # fmt: skip


@wp.kernel
def px4_pid_kernel(
    tick: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=float),
    ref: wp.array3d(dtype=float),
    alive: wp.array(dtype=wp.int32),
    gains: wp.array2d(dtype=float),
    dt_s: float,
    vel_int: wp.array2d(dtype=float),
    prev_err: wp.array2d(dtype=float),
    has_prev: wp.array(dtype=wp.int32),
    cmd: wp.array2d(dtype=float),
):
    b = wp.tid()
    if alive[b] == 0:
        return
    k = tick[0]
    pos = wp.vec3(state[b, 0], state[b, 1], state[b, 2])
    vel = wp.vec3(state[b, 3], state[b, 4], state[b, 5])
    r_pos = wp.vec3(ref[b, k, 0], ref[b, k, 1], ref[b, k, 2])
    r_vel = wp.vec3(ref[b, k, 3], ref[b, k, 4], ref[b, k, 5])
    r_acc = wp.vec3(ref[b, k, 6], ref[b, k, 7], ref[b, k, 8])
    yaw = ref[b, k, 9]
    xy_p = gains[b, 0]
    kp = wp.vec3(xy_p, xy_p, gains[b, 1])
    vel_sp = r_vel + wp.cw_mul(kp, r_pos - pos)
    xy = wp.sqrt(vel_sp[0] * vel_sp[0] + vel_sp[1] * vel_sp[1])
    xy_max = gains[b, 9]
    if xy > xy_max:
        vel_sp = wp.vec3(vel_sp[0] * xy_max / xy, vel_sp[1] * xy_max / xy, vel_sp[2])
    z_max = gains[b, 10]
    vel_sp = wp.vec3(vel_sp[0], vel_sp[1], wp.clamp(vel_sp[2], -z_max, z_max))

    err = vel_sp - vel
    derr = wp.vec3(0.0, 0.0, 0.0)
    if has_prev[b] != 0:
        derr = (err - wp.vec3(prev_err[b, 0], prev_err[b, 1], prev_err[b, 2])) / dt_s
    has_prev[b] = 1
    ki = wp.vec3(gains[b, 3], gains[b, 3], gains[b, 6])
    kv = wp.vec3(gains[b, 2], gains[b, 2], gains[b, 5])
    kd = wp.vec3(gains[b, 4], gains[b, 4], gains[b, 7])
    lim = gains[b, 8]
    for i in range(3):
        prev_err[b, i] = err[i]
        vel_int[b, i] = wp.clamp(vel_int[b, i] + ki[i] * err[i] * dt_s, -lim, lim)
    integ = wp.vec3(vel_int[b, 0], vel_int[b, 1], vel_int[b, 2])
    acc_sp = r_acc + wp.cw_mul(kv, err) + integ + wp.cw_mul(kd, derr)

    g = gains[b, 19]
    f = acc_sp + wp.vec3(0.0, 0.0, g)
    f = wp.vec3(f[0], f[1], wp.max(f[2], 0.1 * g))
    max_xy = f[2] * wp.tan(gains[b, 11])
    fxy = wp.sqrt(f[0] * f[0] + f[1] * f[1])
    if fxy > max_xy:
        f = wp.vec3(f[0] * max_xy / fxy, f[1] * max_xy / fxy, f[2])

    q = wp.quat(state[b, 7], state[b, 8], state[b, 9], state[b, 6])  # Warp's (x, y, z, w)
    body_z = wp.quat_rotate(q, wp.vec3(0.0, 0.0, 1.0))
    thrust = wp.clamp(gains[b, 18] * wp.dot(f, body_z), 0.0, gains[b, 20])

    # the flatness attitude of the specific force f (mppi_kernels' reference_pose: the reference's own)
    _p, _v, q_des = reference_pose(wp.spatial_vector(), f - wp.vec3(0.0, 0.0, g), yaw, g)
    q_err = wp.mul(wp.quat_inverse(q), q_des)
    if q_err[3] < 0.0:
        q_err = -q_err
    cmd[b, 0] = thrust
    for i in range(3):
        rmax = gains[b, 15 + i]
        cmd[b, 1 + i] = wp.clamp(2.0 * gains[b, 12 + i] * q_err[i], -rmax, rmax)


class PX4PIDBatch:
    """B px4_pid controllers (controller.px4_pid.PX4PID's law, float32 on the device)."""

    name = "px4_pid"
    ref_steps = 0
    cmd_kind = "ctbr"

    def __init__(self, cfgs: list[PX4PIDConfig], params: list[VehicleParams], control_dt_s: float, device: str) -> None:
        self.B, self.device = len(cfgs), device
        self.ref_dt_s = self.dt_s = control_dt_s
        with wp.ScopedDevice(device):
            rows = [gains_row(c, p) for c, p in zip(cfgs, params, strict=True)]
            self.gains = wp.array(np.array(rows, dtype=np.float32), dtype=float)
            self.vel_int = wp.zeros((self.B, 3), dtype=float)
            self.prev_err = wp.zeros((self.B, 3), dtype=float)
            self.has_prev = wp.zeros(self.B, dtype=wp.int32)

    def reset(self, state0: Any) -> None:
        self.vel_int.zero_()
        self.prev_err.zero_()
        self.has_prev.zero_()

    def update(self, tick: Any, state: Any, ref: Any, alive: Any, cmd: Any) -> None:
        wp.launch(px4_pid_kernel, dim=self.B, device=self.device,
                  inputs=[tick, state, ref, alive, self.gains, self.dt_s, self.vel_int, self.prev_err, self.has_prev,
                          cmd])  # fmt: skip

    def info(self) -> list[dict[str, object]]:
        return [{"output": "ctbr"} for _ in range(self.B)]

    def memory_bytes_per_vehicle(self) -> int:
        return 4 * (N_GAINS + 3 + 3 + 1)


def build(cfgs: list[Any], ctxs: list[Any], device: str) -> PX4PIDBatch:
    """The registry's batched builder (controller.registry)."""
    return PX4PIDBatch(cfgs, [c.params for c in ctxs], ctxs[0].control_dt_s, device)
