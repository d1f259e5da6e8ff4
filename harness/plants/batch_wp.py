"""Warp functions and kernels of the batched plants (harness.plants.px4_like_batch and
harness.plants.rotorpy_batch; the layout is harness.core.batch's). Thread b is vehicle b; a
vehicle whose alive[b] is 0 is left alone (its rows of every array stay as they are).

Written once and composed by both plants:

- `px4_front_end`: PX4's front end of a rotor-level plant, px4_like's RateController.update3 (the
  PX4-structured rate PID, `rate_pid`) for a CTBR command or the torque as given for a wrench,
  then Mixer.mix4 (the quad-X mixer with PX4's desaturation priorities, `mix_quad_x`): a command
  -> four motor thrust setpoints, N. Its per-vehicle state (integral, previous rate) lives in a
  `FrontEndState` of B rows.
- `rigid_body`: Eq. (8)'s rigid body given the body force and moment (px4_like's _deriv and
  RotorPyPlant.derivative write the same equations).
- `rk4`: one RK4 step and the quaternion's renormalization, over either plant's state vector;
  `deriv` is overloaded by the plant's parameter struct (Px4Body: linear drag on the air-relative
  velocity; RotorPyBody: RotorPy's rotor wrench and aerodynamics, `rotorpy_wrench`).
- `plant_step_kernel`: one step of either plant (overloaded on the body struct array): load,
  front end, `actuate` (px4_like's lagged motors, rotorpy's rotor speed commands), rk4, `finish`.

Everything is float32 (the single-vehicle plants run float64: tests/unit/test_plant_batch.py says
how far apart they drift and where).
"""

# mypy: ignore-errors
# (Warp's annotations, wp.array(dtype=...), are Warp's type system, not Python's: as
# controller.mppi_kernels in pyproject.toml; the host side is in harness.plants.px4_like_batch)

from __future__ import annotations

from typing import Any

import warp as wp

from harness.core.rate_pid_wp import rate_pid_law

wp.config.log_level = wp.LOG_ERROR  # no init banner or module-load lines
wp.init()
wp.set_module_options({"enable_backward": False})

vec13 = wp.types.vector(length=13, dtype=wp.float32)  # px4_like: harness.core's state
vec17 = wp.types.vector(length=17, dtype=wp.float32)  # rotorpy: the state, then the four rotor speeds (rad/s)

CMD_WRENCH = 0
CMD_CTBR = 1
CMD_KINDS = {"wrench": CMD_WRENCH, "ctbr": CMD_CTBR}


@wp.struct
class FrontEnd:
    """One vehicle's rate PID (RateGains, per axis; inertia J) and mixer (Mixer: the columns of
    the allocation's inverse for thrust and tau_x, tau_y, tau_z; the motor thrust range)."""

    p: wp.vec3
    i: wp.vec3
    d: wp.vec3
    ff: wp.vec3
    i_limit: wp.vec3
    inertia: wp.vec3
    mix_t: wp.vec4
    mix_x: wp.vec4
    mix_y: wp.vec4
    mix_z: wp.vec4
    t_min: float
    t_max: float


@wp.struct
class FrontEndState:
    """B vehicles' front ends: their parameters and the rate loop's state (RateController's
    integral, previous rate, and 1 once a previous rate exists)."""

    par: wp.array(dtype=FrontEnd)
    integral: wp.array(dtype=wp.vec3)
    prev_rate: wp.array(dtype=wp.vec3)
    has_prev: wp.array(dtype=wp.int32)


@wp.struct
class Px4Body:
    """One px4_like vehicle: harness.core.dynamics' parameters, the allocation's rows (Mixer.alloc)
    and the motors (VehicleParams.thrust_map, the thrust range, motor_tau_s)."""

    mass: float
    gravity: float
    inertia: wp.vec3
    drag: wp.vec3
    alloc_t: wp.vec4
    alloc_x: wp.vec4
    alloc_y: wp.vec4
    alloc_z: wp.vec4
    c2: float
    c1: float
    c0: float
    t_min: float
    t_max: float
    motor_tau: float


@wp.struct
class RotorPyBody:
    """One rotorpy vehicle: RotorPy's quad_params (harness.plants.rotorpy_plant.rotorpy_quad_params;
    the rotor hubs r_i, body FLU, and RotorPy's rotor_directions) and RotorPy's gravity."""

    mass: float
    gravity: float
    inertia: wp.vec3
    rotor_x: wp.vec4
    rotor_y: wp.vec4
    rotor_z: wp.vec4
    rotor_dir: wp.vec4
    c_d: wp.vec3
    k_eta: float
    k_m: float
    k_d: float
    k_z: float
    k_h: float
    k_flap: float
    tau_m: float
    w_min: float
    w_max: float


# --- the front end ----------------------------------------------------------------------------


@wp.func
def rate_pid(sp: wp.vec3, w: wp.vec3, rate_dot: wp.vec3, dt: float, fe: FrontEnd, integral: wp.vec3):
    """RateController.update3_with_rate_dot (harness.core.rate_pid_wp's law, the rig's inner loop's
    too): the torque setpoint (N m) and the new integral."""
    tau, integ = rate_pid_law(sp, w, rate_dot, dt, fe.p, fe.i, fe.d, fe.ff, fe.i_limit, fe.inertia, integral)
    return tau, integ


@wp.func
def mix_quad_x(thrust: float, tau: wp.vec3, fe: FrontEnd):
    """Mixer.mix4: four motor thrusts (N) within [t_min, t_max]; roll and pitch first, then the
    collective (shifted), then yaw (scaled to what is left)."""
    lo = fe.t_min
    hi = fe.t_max
    r = fe.mix_x * tau[0] + fe.mix_y * tau[1]
    spread = wp.max(r) - wp.min(r)
    if spread > hi - lo:
        r = r * ((hi - lo) / spread)
    m = fe.mix_t * thrust + r
    top = wp.max(m)
    if top > hi:
        m = m - wp.vec4(top - hi)
    bottom = wp.min(m)
    if bottom < lo:
        m = m + wp.vec4(lo - bottom)
    yaw = fe.mix_z * tau[2]
    scale = 1.0
    for k in range(4):
        if yaw[k] > 0.0:
            scale = wp.min(scale, wp.max(hi - m[k], 0.0) / yaw[k])
        elif yaw[k] < 0.0:
            scale = wp.min(scale, wp.max(m[k] - lo, 0.0) / -yaw[k])
    out = m + yaw * scale
    return wp.min(wp.max(out, wp.vec4(lo)), wp.vec4(hi))


@wp.func
def px4_front_end(fs: FrontEndState, b: int, kind: int, thrust: float, c: wp.vec3, rate: wp.vec3, dt: float):
    """Vehicle b's command [thrust (N), c] -> its four motor thrust setpoints (N): for CTBR (kind
    CMD_CTBR, c the body rates, rad/s) the rate PID at the body rates `rate` (the derivative term
    from the previous rate, none before there is one), for a wrench (c the torque, N m) the torque
    as given; then the mixer. Updates vehicle b's rate-loop state (CTBR only, as px4_like)."""
    fe = fs.par[b]
    tau = c
    if kind == CMD_CTBR:
        rate_dot = wp.vec3(0.0)
        if fs.has_prev[b] != 0:
            rate_dot = (rate - fs.prev_rate[b]) / dt
        out = rate_pid(c, rate, rate_dot, dt, fe, fs.integral[b])
        tau = out[0]
        fs.integral[b] = out[1]
        fs.prev_rate[b] = rate
        fs.has_prev[b] = 1
    return mix_quad_x(thrust, tau, fe)


# --- the rigid body and the integrator ---------------------------------------------------------


@wp.func
def rot_of(qw: float, qx: float, qy: float, qz: float):
    """R_WB of the quaternion (w, x, y, z) as written (not normalized here)."""
    return wp.mat33(
        1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy),
    )  # fmt: skip


@wp.func
def rigid_body(s: Any, r: wp.mat33, f_b: wp.vec3, m_b: wp.vec3, mass: float, gravity: float, j: wp.vec3):
    """d/dt of the first 13 entries of s (harness.core's layout) under the body force f_b and
    moment m_b: p' = v, v' = R f_b / m - g e_z, q' = q (0, w) / 2, J w' = m_b - w x J w (J
    diagonal); the other entries' derivatives are 0."""
    out = s * 0.0
    qw = s[6]
    qx = s[7]
    qy = s[8]
    qz = s[9]
    wx = s[10]
    wy = s[11]
    wz = s[12]
    a = r * f_b / mass
    out[0] = s[3]
    out[1] = s[4]
    out[2] = s[5]
    out[3] = a[0]
    out[4] = a[1]
    out[5] = a[2] - gravity
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    out[10] = (m_b[0] - (wy * j[2] * wz - wz * j[1] * wy)) / j[0]
    out[11] = (m_b[1] - (wz * j[0] * wx - wx * j[2] * wz)) / j[1]
    out[12] = (m_b[2] - (wx * j[1] * wy - wy * j[0] * wx)) / j[2]
    return out


@wp.func
def deriv(s: vec13, u: wp.vec4, fd: wp.vec3, td: wp.vec3, air: wp.vec3, pb: Px4Body):
    """px4_like's _deriv: the wrench u = [f_T, tau] of the motors, linear drag on the air-relative
    velocity in the body frame (R of q as it is), plus the disturbances' body wrench (fd, td)."""
    r = rot_of(s[6], s[7], s[8], s[9])
    rel_b = wp.transpose(r) * (wp.vec3(s[3], s[4], s[5]) - air)
    f_b = wp.vec3(0.0, 0.0, u[0]) - wp.cw_mul(pb.drag, rel_b) + fd
    m_b = wp.vec3(u[1], u[2], u[3]) + td
    return rigid_body(s, r, f_b, m_b, pb.mass, pb.gravity, pb.inertia)


@wp.func
def rotorpy_wrench(rate: wp.vec3, rotor: wp.vec4, air_b: wp.vec3, rb: RotorPyBody):
    """RotorPy's Multirotor.compute_body_wrench (aero on): at each hub the local air velocity
    v_i = air_b + w x r_i; thrust k_eta w_i^2 + k_h (v_i,x^2 + v_i,y^2) along z; rotor drag and
    inflow -w_i diag(k_d, k_d, k_z) v_i; flapping -k_flap w_i (v_i x e_z); yaw dir_i k_m w_i^2;
    parasitic drag -|air_b| diag(c_D) air_b at the centre of mass. The body force and moment."""
    f = -wp.length(air_b) * wp.cw_mul(rb.c_d, air_b)
    m = wp.vec3(0.0)
    for k in range(4):
        hub = wp.vec3(rb.rotor_x[k], rb.rotor_y[k], rb.rotor_z[k])
        loc = air_b + wp.cross(rate, hub)
        wk = rotor[k]
        thrust = rb.k_eta * wk * wk + rb.k_h * (loc[0] * loc[0] + loc[1] * loc[1])
        f_k = wp.vec3(-wk * rb.k_d * loc[0], -wk * rb.k_d * loc[1], thrust - wk * rb.k_z * loc[2])
        f = f + f_k
        flap = (-rb.k_flap * wk) * wp.vec3(loc[1], -loc[0], 0.0)
        m = m + wp.cross(hub, f_k) + wp.vec3(flap[0], flap[1], rb.rotor_dir[k] * rb.k_m * wk * wk)
    return f, m


@wp.func
def deriv(s: vec17, u: wp.vec4, fd: wp.vec3, td: wp.vec3, air: wp.vec3, rb: RotorPyBody):  # noqa: F811
    """RotorPyPlant.derivative: RotorPy's body wrench on the air-relative velocity R^T (v - air)
    (R of the normalized q), the disturbances' body wrench, the rigid body, and the rotor speeds'
    lag towards the held commands u (rad/s)."""
    q = wp.normalize(wp.vec4(s[6], s[7], s[8], s[9]))
    r = rot_of(q[0], q[1], q[2], q[3])
    air_b = wp.transpose(r) * (wp.vec3(s[3], s[4], s[5]) - air)
    rotor = wp.vec4(s[13], s[14], s[15], s[16])
    w = rotorpy_wrench(wp.vec3(s[10], s[11], s[12]), rotor, air_b, rb)
    out = rigid_body(s, r, w[0] + fd, w[1] + td, rb.mass, rb.gravity, rb.inertia)
    for k in range(4):
        out[13 + k] = (u[k] - rotor[k]) / rb.tau_m
    return out


@wp.func
def rk4(x: Any, u: wp.vec4, fd: wp.vec3, td: wp.vec3, air: wp.vec3, dt: float, body: Any):
    """One RK4 step dt of `deriv` (the plant's, by its parameter struct) with u, fd, td and air
    held over the step, then the quaternion (entries 6..9) renormalized."""
    h = 0.5 * dt
    k1 = deriv(x, u, fd, td, air, body)
    k2 = deriv(x + h * k1, u, fd, td, air, body)
    k3 = deriv(x + h * k2, u, fd, td, air, body)
    k4 = deriv(x + dt * k3, u, fd, td, air, body)
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    n = wp.sqrt(((xn[6] * xn[6] + xn[7] * xn[7]) + xn[8] * xn[8]) + xn[9] * xn[9])
    for j in range(4):
        xn[6 + j] = xn[6 + j] / n
    return xn


@wp.func
def effect_of(effect: wp.array2d(dtype=float), b: int, col: int):
    return wp.vec3(effect[b, col], effect[b, col + 1], effect[b, col + 2])


# --- the kernel (one for both plants; the plant's parts overloaded by its parameter struct) ----


@wp.func
def load(state: wp.array2d(dtype=float), b: int, act: wp.vec4, pb: Px4Body):
    """px4_like's integrated state: harness.core's 13."""
    x = vec13()
    for j in range(13):
        x[j] = state[b, j]
    return x


@wp.func
def load(state: wp.array2d(dtype=float), b: int, act: wp.vec4, rb: RotorPyBody):  # noqa: F811
    """rotorpy's integrated state: harness.core's 13, then the rotor speeds (act)."""
    x = vec17()
    for j in range(13):
        x[j] = state[b, j]
    for k in range(4):
        x[13 + k] = act[k]
    return x


@wp.func
def actuate(sp: wp.vec4, act: wp.vec4, dt: float, pb: Px4Body):
    """px4_like's motors: each normalized command (act) one lag step towards the command of its
    thrust setpoint (VehicleParams.command_from_thrust), and their thrusts (thrust_from_command):
    what RK4 holds (the wrench [f_T, tau] of the allocation), the new commands, the thrusts."""
    alpha = 1.0 - wp.exp(-dt / pb.motor_tau)
    mu = act
    thr = wp.vec4()
    for k in range(4):
        f = wp.min(wp.max(sp[k], pb.t_min), pb.t_max)
        disc = wp.sqrt(wp.max(pb.c1 * pb.c1 + 4.0 * pb.c2 * (f - pb.c0), 0.0))
        u = wp.min(wp.max(2.0 * (f - pb.c0) / (pb.c1 + disc), 0.0), 1.0)
        mc = mu[k] + alpha * (u - mu[k])
        mu[k] = mc
        v = wp.min(wp.max(mc, 0.0), 1.0)
        thr[k] = wp.min(wp.max(pb.c2 * v * v + pb.c1 * v + pb.c0, pb.t_min), pb.t_max)
    w = wp.vec4(wp.dot(pb.alloc_t, thr), wp.dot(pb.alloc_x, thr), wp.dot(pb.alloc_y, thr), wp.dot(pb.alloc_z, thr))
    return w, mu, thr


@wp.func
def actuate(sp: wp.vec4, act: wp.vec4, dt: float, rb: RotorPyBody):  # noqa: F811
    """rotorpy's rotor speed commands sqrt(T_i / k_eta) within [w_min, w_max] (what RK4 holds);
    the rotor speeds (act) are integrated by RK4 itself."""
    w_cmd = wp.vec4()
    for k in range(4):
        w_cmd[k] = wp.min(wp.max(wp.sqrt(wp.max(sp[k], 0.0) / rb.k_eta), rb.w_min), rb.w_max)
    return w_cmd, act, act


@wp.func
def finish(xn: vec13, act: wp.vec4, thr: wp.vec4, pb: Px4Body):
    """px4_like after RK4: the motor commands and thrusts of actuate."""
    return act, thr


@wp.func
def finish(xn: vec17, act: wp.vec4, thr: wp.vec4, rb: RotorPyBody):  # noqa: F811
    """rotorpy after RK4: the rotor speeds clipped to [w_min, w_max], their thrusts k_eta w^2."""
    rotor = wp.vec4()
    for k in range(4):
        rotor[k] = wp.min(wp.max(xn[13 + k], rb.w_min), rb.w_max)
    return rotor, rb.k_eta * wp.cw_mul(rotor, rotor)


@wp.kernel
def plant_step_kernel(
    dt: float, kind: int, cmd: wp.array2d(dtype=float), effect: wp.array2d(dtype=float),
    alive: wp.array(dtype=wp.int32), fs: FrontEndState, body: wp.array(dtype=Any), state: wp.array2d(dtype=float),
    act: wp.array(dtype=wp.vec4), motors_n: wp.array2d(dtype=float),
):  # fmt: skip
    """One step dt of every living vehicle b, its plant's by body's struct (PX4LikePlant.step for
    Px4Body, RotorPyPlant.step for RotorPyBody): the front end's motor thrust setpoints, the
    actuators (act: px4_like's normalized motor commands, rotorpy's rotor speeds), RK4 of the
    plant's derivative with the actuators' output held, then state, act and motors_n (N)."""
    b = wp.tid()
    if alive[b] == 0:
        return
    pb = body[b]
    x = load(state, b, act[b], pb)
    sp = px4_front_end(fs, b, kind, cmd[b, 0], wp.vec3(cmd[b, 1], cmd[b, 2], cmd[b, 3]),
                       wp.vec3(x[10], x[11], x[12]), dt)  # fmt: skip
    u, act_new, thr = actuate(sp, act[b], dt, pb)
    xn = rk4(x, u, effect_of(effect, b, 0), effect_of(effect, b, 3), effect_of(effect, b, 6), dt, pb)
    for j in range(13):
        state[b, j] = xn[j]
    act_out, thrusts = finish(xn, act_new, thr, pb)
    act[b] = act_out
    for k in range(4):
        motors_n[b, k] = thrusts[k]


wp.overload(plant_step_kernel, {"body": wp.array(dtype=Px4Body)})
wp.overload(plant_step_kernel, {"body": wp.array(dtype=RotorPyBody)})
