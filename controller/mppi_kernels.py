"""Warp kernels of the MPPI step (paper Eq. 2, 5-13, Algorithm 1).

Symbols: K samples, L nested rollouts per sample, N horizon steps, nu = 4 inputs
u = [f_T (N), omega_cmd (3, rad/s)] (collective thrust and body rates, what PX4 takes in offboard
mode), nx = 13 states in the layout of harness.core.

The rollout model re-expresses harness.core.dynamics.dynamics (Eq. 8 with Table I's linear drag and the
disturbance sigma_hat + w) with the body torque produced by a model of the rate loop,
tau_B = J K_w (omega_cmd - omega_B). Sampling torques directly over 0.1 s steps made the sampled
attitudes a double integral of white noise and the vehicle lost the reference (see
BENCHMARKS.md / the issue note); sampling rates keeps every sample flyable.
tests/test_mppi.py compares the rollout with the reference RK4 over the horizon.

The rollout is written once: one model step (step_model) and one stage cost (stage_cost, where
any further cost term goes), over a float or the CPU's lane vector VL; rollout_step composes them
for the kernels of a thread a rollout, controller/mppi_lanes.py for LANES rollouts a thread. The
kernels take two structs that the engine builds once over its buffers: Rollouts (the sampling's
and the rollouts') and StepEnd (the step's end's).

Random numbers: a per-thread PCG stream from wp.rand_init(seed[0], offset). seed (3,) lives on the
device: [the step's key, the step count t, the engine's seed]; at each step's end (finish_lanes,
advance_seed) t advances and the key becomes rand_init(seed, t), so a captured CUDA graph draws new
samples every replay, and engines of different seeds never share a step's key but by chance (a key
of seed + t, the old advance, gave seed s + 1 the samples of seed s one step later: a suite's
consecutive seeds flew the same sampling noise, shifted by a control period). The disturbances
w^l (L, N) are drawn once per step (draw_disturbance, in prepare_kernel) and shared by every sample
k (common random numbers: S^k then compares sequences under the same disturbances); sample noise
uses offsets past them. The
nested rollouts' model uncertainty (a thrust gain, a mass factor, a rate-tracking disturbance, an
input delay; Sampling.unc_*, off by default) is drawn the same way, rollout l's from the offset
UNC_STREAM + l (draw_uncertainty), common to every sample, and enters the model step through
model_input.
"""

from __future__ import annotations

import os
import sys
import tempfile
from typing import Any

import warp as wp

wp.config.log_level = wp.LOG_ERROR  # no init banner or module-load lines


def _init_without_the_no_cuda_warning() -> None:
    """wp.init() with its native "Could not find or load the NVIDIA CUDA driver" line dropped:
    on a CPU-only host that line is expected and, in a CI log, reads like an error. Anything else
    Warp's native code prints at init is passed through to stderr."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            wp.init()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode(errors="replace")
    kept = [ln for ln in text.splitlines() if "Could not find or load the NVIDIA CUDA driver" not in ln]
    if kept:
        print("\n".join(kept), file=sys.stderr)


_init_without_the_no_cuda_warning()
wp.set_module_options({"enable_backward": False})


@wp.struct
class Model:
    mass: float
    inv_mass: float
    inertia: wp.vec3
    inv_inertia: wp.vec3
    drag: wp.vec3
    drag_isotropic: int  # 1 when the three drag coefficients are equal
    gravity: float
    inv_inertia_gain: wp.vec3  # 1 / (J K_w), per axis
    rate_decay: wp.vec3  # exp(-K_w h) for one substep h
    dt: float  # one horizon step, s
    substeps: int  # integration substeps per horizon step


@wp.struct
class Cost:
    """Eq. (11)'s weights, and the constraints' barrier (harness.core.constraints: the lines
    margin_m inside each constraint, the gain weight / margin_m^2; every flag 0, the default of a
    new struct: no barrier)."""

    q_pos: wp.vec3
    q_vel: wp.vec3
    q_att: float
    q_rate: wp.vec3
    r: wp.vec4  # on u - u_ref
    terminal: float  # P = terminal * Q on the last state
    u_ref: wp.vec4  # hover input
    barrier_on: int  # 1: the barrier is a term of the stage cost (a constraint given, a weight > 0)
    barrier_gain: float  # weight / margin_m^2, on each relu(v)^2
    floor_on: int
    floor_z: float  # floor_m + margin_m, m
    tube_on: int
    tube_r: float  # tube_m - margin_m, m
    box_on: int
    box_lo: wp.vec3  # the box's min + margin_m, m
    box_hi: wp.vec3  # the box's max - margin_m, m


@wp.struct
class Sampling:
    sigma: wp.vec4  # std of the input noise (Sigma_u diagonal, as std)
    lo: wp.vec4
    hi: wp.vec4
    w_std_f: wp.vec3  # std of the body force disturbance w (fx, fy, fz), N
    w_std_t: wp.vec3  # std of the body torque disturbance w, N m
    noise_on: int  # 1: draw w^l in the rollouts (L > 1)
    corr: float  # AR(1) correlation of the input noise along the horizon
    # the nested rollouts' model uncertainty (uncertainty_step; every field 0, the default of a new
    # struct: none): on (L > 1 and a std > 0), the process (1: a random walk along the horizon, 0:
    # held per rollout), and the std of the raw draws z, [thrust gain (fraction), mass (fraction),
    # input delay (fraction of a horizon step), rate-tracking disturbance x, y, z (rad/s)]: the
    # stds themselves when held, a step's increment when a walk (std / sqrt(N))
    unc_on: int
    unc_walk: int
    unc_std: wp.spatial_vector


@wp.struct
class HostIo:
    """The step's float64 host-side work on the device: the one input buffer (layout below) and
    where its parts start, the observer's and the command's parameters (PAR_*), the observer's
    state (OBS_*) and the float64 output (OUT_*)."""

    inputs: wp.array(dtype=wp.float64)
    x_at: int
    ref_at: int
    sigma_at: int
    use_aux_at: int
    observe_at: int
    par: wp.array(dtype=wp.float64)
    obs: wp.array(dtype=wp.float64)
    out64: wp.array(dtype=wp.float64)
    signal_done: int  # 1 (early_output): store the input's ticket into `done` once out64 is complete
    ticket_at: int
    done: wp.array(dtype=wp.float64)  # (1,)


@wp.struct
class Rollouts:
    """The sampling's and the rollouts' buffers and parameters, one for an engine (built once):
    the nominal and U_aux (N,) vec4, use_aux (1,) and the seed (3,: advance_seed); x0 (nx,), the reference
    rows ref (N+1, nx), sigma_hat (6,) and the disturbances w^l, w_f and w_t (L, N) vec3 (what
    prepare_kernel fills), and the rollouts' model uncertainty (smp.unc_on) w_k, w_r (L, N) vec3
    (uncertainty_of), the last step's U* (N,) vec4 (the step's end's, read before it writes the
    new one) and u_before (1,) vec4, its row 0 as the step's prepare read it: u_{-1} of the
    rollouts' input delay, the command being applied when the step starts; the samples (K, N)
    vec4 and the costs J^{k,l} (K*L,); the model, the cost, the sampling and L."""

    nominal: wp.array(dtype=wp.vec4)
    aux: wp.array(dtype=wp.vec4)
    use_aux: wp.array(dtype=float)
    seed: wp.array(dtype=int)
    x0: wp.array(dtype=float)
    ref: wp.array2d(dtype=float)
    sigma_hat: wp.array(dtype=float)
    w_f: wp.array2d(dtype=wp.vec3)
    w_t: wp.array2d(dtype=wp.vec3)
    w_k: wp.array2d(dtype=wp.vec3)
    w_r: wp.array2d(dtype=wp.vec3)
    ustar: wp.array(dtype=wp.vec4)
    u_before: wp.array(dtype=wp.vec4)
    samples: wp.array2d(dtype=wp.vec4)
    costs: wp.array(dtype=float)
    m: Model
    c: Cost
    smp: Sampling
    L: int


@wp.struct
class StepEnd:
    """The step's end's parameters and buffers, one for an engine (built once): Eq. (12)-(13)'s
    gamma; Eq. (6)'s lambda, or (use_spread) the normalized temperature spread_tau on the cost
    scale that scale_quantile picks (cost_scale); the nominal's shift (control period / step
    length); per sample the costs' mean, var and total and the weights (K,); J_min, sum w and the
    step's cost scale (1,) each, sum_k w_k U^k (N,) vec4, U* (N,) vec4; the output out (8,) and
    the optimal sequence's states (N+1, nx)."""

    gamma: float
    lam: float
    spread_tau: float
    use_spread: int
    scale_quantile: float  # 0: the spread's scale (mean T - T_min); in (0, 1): the robust scale's quantile
    shift: float
    mean: wp.array(dtype=float)
    var: wp.array(dtype=float)
    total: wp.array(dtype=float)
    weights: wp.array(dtype=float)
    min_cost: wp.array(dtype=float)
    wsum: wp.array(dtype=float)
    scale: wp.array(dtype=float)
    usum: wp.array(dtype=wp.vec4)
    ustar: wp.array(dtype=wp.vec4)
    out: wp.array(dtype=float)
    states: wp.array2d(dtype=float)


@wp.func_native(
    """
#if defined(__CUDA_ARCH__)
    __threadfence_system();
#endif
"""
)
def system_fence(): ...  # CUDA: this thread's stores before it are seen by the host before those after


# The rollout is written once (step_model, stage_cost, rollout_step) over a state component's
# type: a float (a rollout a thread: the CUDA kernels, the optimal rollout) or a VL, LANES
# rollouts at once (the CPU's rollouts, controller/mppi_lanes.py: a state component a vector
# register). Where the two types need other code (the product of two components, a constant of
# the type, the square root in a normalization) an overload below gives it; the rest is one text,
# so both compute the same operations in the same order.
LANES = 8  # one AVX2 register of float32; 16 (AVX-512) was slower here (a throwaway timing)
VL = wp.types.vector(length=LANES, dtype=float)
NL = wp.constant(LANES)


@wp.func
def vmul(a: float, b: float):
    return a * b


@wp.func
def vmul(a: VL, b: VL):  # noqa: F811  (Warp overloads a function by its argument types)
    return wp.cw_mul(a, b)


@wp.func
def one(a: float):
    """1 of a's type (a float or a VL)."""
    return 1.0


@wp.func
def one(a: VL):  # noqa: F811
    return VL(1.0)


@wp.func
def vsqrt(a: float):
    return wp.sqrt(a)


@wp.func
def vsqrt(a: VL):  # noqa: F811
    out = VL()
    for j in range(NL):
        out[j] = wp.sqrt(a[j])
    return out


@wp.func
def relu_sq(v: Any):
    """relu(v)^2 of a float or a VL (wp.max of two vectors is per component)."""
    r = wp.max(v, 0.0 * one(v))
    return vmul(r, r)


@wp.func
def normalize4(w: float, x: float, y: float, z: float):
    """The quaternion (w, x, y, z) normalized: Warp's wp.normalize (the identity where the length
    is not above Warp's kEps, 0: a zero or NaN quaternion)."""
    q = wp.normalize(wp.quat(x, y, z, w))
    return q[3], q[0], q[1], q[2]


@wp.func
def normalize4(w: VL, x: VL, y: VL, z: VL):  # noqa: F811
    """wp.normalize of LANES quaternions: q / |q| (|q|^2 summed as Warp does, x first), the
    identity where |q| is not above 0 (a NaN quaternion stays NaN here)."""
    n2 = wp.cw_mul(x, x) + wp.cw_mul(y, y) + wp.cw_mul(z, z) + wp.cw_mul(w, w)
    inv = VL()
    ident = VL()
    for j in range(NL):
        length = wp.sqrt(n2[j])
        ok = length > 0.0
        inv[j] = wp.where(ok, 1.0 / length, 0.0)
        ident[j] = wp.where(ok, 0.0, 1.0)
    return wp.cw_mul(w, inv) + ident, wp.cw_mul(x, inv), wp.cw_mul(y, inv), wp.cw_mul(z, inv)


@wp.func
def rotate(qw: Any, qx: Any, qy: Any, qz: Any, x: Any, y: Any, z: Any, s: float):
    """(x, y, z) rotated by the unit quaternion q (s = 1: wp.quat_rotate) or by its inverse (s =
    -1: wp.quat_rotate_inv): their formula, term for term (the factor 2 s is exact)."""
    c = 2.0 * vmul(qw, qw) - one(qw)
    d = 2.0 * (vmul(qx, x) + vmul(qy, y) + vmul(qz, z))
    t = 2.0 * s
    rx = vmul(x, c) + vmul(qx, d) + t * vmul(vmul(qy, z) - vmul(qz, y), qw)
    ry = vmul(y, c) + vmul(qy, d) + t * vmul(vmul(qz, x) - vmul(qx, z), qw)
    rz = vmul(z, c) + vmul(qz, d) + t * vmul(vmul(qx, y) - vmul(qy, x), qw)
    return rx, ry, rz


@wp.func
def step_model(
    px: Any, py: Any, pz: Any, vx: Any, vy: Any, vz: Any, qw: Any, qx: Any, qy: Any, qz: Any, wx: Any, wy: Any,
    wz: Any, uf: Any, u1: Any, u2: Any, u3: Any, dfx: Any, dfy: Any, dfz: Any, dtx: Any, dty: Any, dtz: Any,
    inv_mass: Any, h: float, m: Model,
):  # fmt: skip
    """One step h of Eq. (8) with drag, the input u = [f_T, omega_cmd] passing through the rate
    loop tau_B = J K_w (omega_cmd - omega_B), the body force df and torque dtau added, on a
    vehicle of inverse mass inv_mass (m.inv_mass, or a nested rollout's: model_input): the state
    (p, v, q as w x y z, omega) after it. omega is integrated exactly for the step (a linear ODE
    once the gyroscopic and disturbance terms are frozen), q by a step with the mean omega,
    renormalized, then v with the thrust rotated by the mid-step attitude, and p by the
    trapezoid rule."""
    # omega' = K (omega_cmd - omega) + J^-1 (dtau - omega x J omega) = K (omega_ss - omega)
    jx = m.inertia[0] * wx
    jy = m.inertia[1] * wy
    jz = m.inertia[2] * wz
    sx = u1 + m.inv_inertia_gain[0] * (dtx - (vmul(wy, jz) - vmul(wz, jy)))
    sy = u2 + m.inv_inertia_gain[1] * (dty - (vmul(wz, jx) - vmul(wx, jz)))
    sz = u3 + m.inv_inertia_gain[2] * (dtz - (vmul(wx, jy) - vmul(wy, jx)))
    nwx = sx + m.rate_decay[0] * (wx - sx)
    nwy = sy + m.rate_decay[1] * (wy - sy)
    nwz = sz + m.rate_decay[2] * (wz - sz)
    # q_new = normalize(q + q (h_w, 0)), h_w = h/4 (omega + omega_new)
    hx = (0.25 * h) * (wx + nwx)
    hy = (0.25 * h) * (wy + nwy)
    hz = (0.25 * h) * (wz + nwz)
    nqw, nqx, nqy, nqz = normalize4(
        qw - (vmul(qx, hx) + vmul(qy, hy) + vmul(qz, hz)),
        qx + (vmul(qw, hx) + vmul(qy, hz) - vmul(hy, qz)),
        qy + (vmul(qw, hy) + vmul(qz, hx) - vmul(hz, qx)),
        qz + (vmul(qw, hz) + vmul(qx, hy) - vmul(hx, qy)),
    )
    mw, mx, my, mz = normalize4(qw + nqw, qx + nqx, qy + nqy, qz + nqz)  # the mid-step attitude carries the thrust
    fx = dfx
    fy = dfy
    fz = uf + dfz
    drx = 0.0 * one(vx)
    dry = drx
    drz = drx
    if m.drag_isotropic != 0:  # R D R^T v = d v: no second rotation (24% of the CPU step)
        drx = m.drag[0] * vx
        dry = m.drag[0] * vy
        drz = m.drag[0] * vz
    else:
        bx, by, bz = rotate(mw, mx, my, mz, vx, vy, vz, -1.0)
        fx = fx - m.drag[0] * bx
        fy = fy - m.drag[1] * by
        fz = fz - m.drag[2] * bz
    rx, ry, rz = rotate(mw, mx, my, mz, fx, fy, fz, 1.0)
    nvx = vx + h * vmul(rx - drx, inv_mass)
    nvy = vy + h * vmul(ry - dry, inv_mass)
    nvz = vz + h * (vmul(rz - drz, inv_mass) - m.gravity * one(vz))
    npx = px + (0.5 * h) * (vx + nvx)
    npy = py + (0.5 * h) * (vy + nvy)
    npz = pz + (0.5 * h) * (vz + nvz)
    return npx, npy, npz, nvx, nvy, nvz, nqw, nqx, nqy, nqz, nwx, nwy, nwz


@wp.func
def stage_cost(
    px: Any, py: Any, pz: Any, vx: Any, vy: Any, vz: Any, qw: Any, qx: Any, qy: Any, qz: Any, wx: Any, wy: Any,
    wz: Any, uf: Any, u1: Any, u2: Any, u3: Any, p_r: wp.vec3, v_r: wp.vec3, q_r: wp.quat, w_r: wp.vec3,
    last: bool, c: Cost,
):  # fmt: skip
    """Eq. (11)'s cost of one horizon step: the state cost of the state after it against the
    reference p_r, v_r, q_r (Warp's x, y, z, w), w_r (the last step's times 1 + terminal), plus
    the input cost on u - u_ref, and (c.barrier_on) the constraints' barrier of the position
    (barrier). These terms, in this order, are the whole cost of a step in every kernel: a further
    one is one more term in the returned sum."""
    o = one(px)
    ex = px - p_r[0] * o
    ey = py - p_r[1] * o
    ez = pz - p_r[2] * o
    evx = vx - v_r[0] * o
    evy = vy - v_r[1] * o
    evz = vz - v_r[2] * o
    ewx = wx - w_r[0] * o
    ewy = wy - w_r[1] * o
    ewz = wz - w_r[2] * o
    d = vmul(qx, q_r[0] * o) + vmul(qy, q_r[1] * o) + vmul(qz, q_r[2] * o) + vmul(qw, q_r[3] * o)
    sc = (
        c.q_pos[0] * vmul(ex, ex) + c.q_pos[1] * vmul(ey, ey) + c.q_pos[2] * vmul(ez, ez)
        + c.q_vel[0] * vmul(evx, evx) + c.q_vel[1] * vmul(evy, evy) + c.q_vel[2] * vmul(evz, evz)
        + c.q_att * (o - vmul(d, d))
        + c.q_rate[0] * vmul(ewx, ewx) + c.q_rate[1] * vmul(ewy, ewy) + c.q_rate[2] * vmul(ewz, ewz)
    )  # fmt: skip
    if last:
        sc = sc * (1.0 + c.terminal)
    e0 = uf - c.u_ref[0] * o
    e1 = u1 - c.u_ref[1] * o
    e2 = u2 - c.u_ref[2] * o
    e3 = u3 - c.u_ref[3] * o
    ic = c.r[0] * vmul(e0, e0) + c.r[1] * vmul(e1, e1) + c.r[2] * vmul(e2, e2) + c.r[3] * vmul(e3, e3)
    total = sc + ic
    if c.barrier_on != 0:  # (off: the sum above, its operations and their order, is the whole cost)
        total = total + barrier(px, py, pz, p_r, c)
    return total


@wp.func
def barrier(px: Any, py: Any, pz: Any, p_r: wp.vec3, c: Cost):
    """The constraints' soft barrier of a position against the reference position p_r (the
    docstring of harness.core.constraints): gain * the sum of relu(v)^2, v the distance past each
    line margin_m inside a constraint: the floor's (z below floor_z), the tube's (|p - p_r| beyond
    tube_r), each of the box's six faces (shrunk to box_lo, box_hi). Exactly 0 inside them all."""
    o = one(px)
    b = 0.0 * o
    if c.floor_on != 0:
        b = b + relu_sq(c.floor_z * o - pz)
    if c.tube_on != 0:
        ex = px - p_r[0] * o
        ey = py - p_r[1] * o
        ez = pz - p_r[2] * o
        b = b + relu_sq(vsqrt(vmul(ex, ex) + vmul(ey, ey) + vmul(ez, ez)) - c.tube_r * o)
    if c.box_on != 0:
        b = b + relu_sq(c.box_lo[0] * o - px) + relu_sq(c.box_lo[1] * o - py) + relu_sq(c.box_lo[2] * o - pz)
        b = b + relu_sq(px - c.box_hi[0] * o) + relu_sq(py - c.box_hi[1] * o) + relu_sq(pz - c.box_hi[2] * o)
    return c.barrier_gain * b


@wp.func
def rollout_step(
    px: Any, py: Any, pz: Any, vx: Any, vy: Any, vz: Any, qw: Any, qx: Any, qy: Any, qz: Any, wx: Any, wy: Any,
    wz: Any, uf: Any, u1: Any, u2: Any, u3: Any, af: Any, a1: Any, a2: Any, a3: Any, dfx: Any, dfy: Any, dfz: Any,
    dtx: Any, dty: Any, dtz: Any, inv_mass: Any, ref: Any, row: int, last: bool, m: Model, c: Cost,
):  # fmt: skip
    """One horizon step of a rollout (Eq. 10): m.substeps model steps (step_model) under the
    input a the rollout's vehicle gets (the sample's u, or with the nested rollouts' model
    uncertainty model_input's), the disturbance df, dtau and the inverse mass inv_mass, then the
    step's cost (stage_cost, on the sample's own u) against the reference row `row` of ref
    (reference_at: the reference rows, or the float64 inputs themselves): the state after it and
    the cost. The reference is read after the model steps (read before, its values would be live
    across them). The CPU's lanes (mppi_lanes.rollout_lanes_kernel) compose the same functions
    in the same order themselves."""
    h = m.dt / float(m.substeps)
    for _s in range(m.substeps):
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = step_model(
            px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, af, a1, a2, a3, dfx, dfy, dfz, dtx, dty, dtz,
            inv_mass, h, m,
        )  # fmt: skip
    p_r, v_r, q_r, w_r = reference_at(ref, row, m)
    cost = stage_cost(px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, uf, u1, u2, u3, p_r, v_r, q_r, w_r, last, c)
    return px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, cost


@wp.func
def step_state(
    p: wp.vec3, v: wp.vec3, q: wp.quat, w: wp.vec3, u: wp.vec4, df: wp.vec3, dtau: wp.vec3, h: float, m: Model
):
    """step_model on one rollout's state as vectors (q: Warp's x, y, z, w quaternion)."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = step_model(
        p[0], p[1], p[2], v[0], v[1], v[2], q[3], q[0], q[1], q[2], w[0], w[1], w[2], u[0], u[1], u[2], u[3],
        df[0], df[1], df[2], dtau[0], dtau[1], dtau[2], m.inv_mass, h, m,
    )  # fmt: skip
    return wp.vec3(px, py, pz), wp.vec3(vx, vy, vz), wp.quat(qx, qy, qz, qw), wp.vec3(wx, wy, wz)


@wp.func
def load_state(x0: wp.array(dtype=float)):
    p = wp.vec3(x0[0], x0[1], x0[2])
    v = wp.vec3(x0[3], x0[4], x0[5])
    q = wp.quat(x0[7], x0[8], x0[9], x0[6])
    w = wp.vec3(x0[10], x0[11], x0[12])
    return p, v, q, w


@wp.func
def load_sigma(sigma_hat: wp.array(dtype=float)):
    """sigma_hat (6,) as the body force and the body torque."""
    return wp.vec3(sigma_hat[0], sigma_hat[1], sigma_hat[2]), wp.vec3(sigma_hat[3], sigma_hat[4], sigma_hat[5])


@wp.func
def box_muller(u1: float, u2: float):
    """Two independent standard normals from two uniforms in [0, 1). (Random states are only
    advanced by Warp's built-ins called in the kernel itself: a wp.func gets a copy.)"""
    r = wp.sqrt(-2.0 * wp.log(wp.max(u1, 1.0e-12)))
    t = 6.283185307179586 * u2
    return wp.vec2(r * wp.cos(t), r * wp.sin(t))


def seed_words(seed: int) -> list[int]:
    """An engine's device seed (3,) at its start: [the first step's key (the seed itself), t = 0, the
    seed] (as int32: a seed past 2**31 wraps)."""
    word = (int(seed) + 2**31) % 2**32 - 2**31
    return [word, 0, word]


@wp.func
def advance_seed(seed: wp.array(dtype=int)):
    """The step's end: seed (3,) = [key, t, the engine's seed] to the next step's key, rand_init(seed, t + 1)
    (a hash of the pair, not key + 1: see the module's docstring)."""
    t = seed[1] + 1
    seed[1] = t
    seed[0] = int(wp.rand_init(seed[2], t))


@wp.func
def disturbance_of(seed0: int, smp: Sampling, l: int, i: int, n_steps: int):
    """w^l_i: the body force (N) and torque (N m) disturbance of rollout l at horizon step i, from
    its own random stream (the same for every sample k)."""
    rng = wp.rand_init(seed0, l * n_steps + i)
    a = box_muller(wp.randf(rng), wp.randf(rng))
    b = box_muller(wp.randf(rng), wp.randf(rng))
    c = box_muller(wp.randf(rng), wp.randf(rng))
    return wp.cw_mul(smp.w_std_f, wp.vec3(a[0], a[1], b[0])), wp.cw_mul(smp.w_std_t, wp.vec3(b[1], c[0], c[1]))


@wp.func
def draw_disturbance(
    seed: wp.array(dtype=int), smp: Sampling, l: int, i: int, w_f: wp.array2d(dtype=wp.vec3),
    w_t: wp.array2d(dtype=wp.vec3),
):  # fmt: skip
    f, t = disturbance_of(seed[0], smp, l, i, w_f.shape[1])
    w_f[l, i] = f
    w_t[l, i] = t


# The nested rollouts' model uncertainty (Sampling.unc_*): rollout l's own random stream (offset
# UNC_STREAM + l, past the disturbances' L N and the samples' K), the same for every sample k
# (common random numbers, as w^l), drawn along the horizon: z_0 = s n_0, then z_i = z_0 (held) or
# z_{i-1} + s n_i (walk), n_i ~ N(0, I_6), s = Sampling.unc_std. uncertainty_of turns z_i into
# what the rollout's model step takes (model_input).
UNC_STREAM = wp.constant(1 << 30)
FACTOR_MIN = wp.constant(0.2)  # the least thrust gain 1 + g and mass factor 1 + mu (a draw past -0.8 is clipped)


@wp.func
def uncertainty_step(rng: wp.uint32, i: int, z: wp.spatial_vector, smp: Sampling):
    """z_i from z_{i-1} (any value at i = 0) and the stream's next six normals, which every step
    draws, held or not: z_i and the advanced random state (a wp.func advances a copy)."""
    a = box_muller(wp.randf(rng), wp.randf(rng))
    b = box_muller(wp.randf(rng), wp.randf(rng))
    c = box_muller(wp.randf(rng), wp.randf(rng))
    dz = wp.cw_mul(smp.unc_std, wp.spatial_vector(a[0], a[1], b[0], b[1], c[0], c[1]))
    out = z
    if i == 0:
        out = dz
    elif smp.unc_walk != 0:
        out = z + dz
    return out, rng


@wp.func
def uncertainty_of(z: wp.spatial_vector):
    """What a rollout's model takes from its raw draw z = [g, mu, delay, rate (3)]: w_k = [the
    thrust gain 1 + g, the inverse-mass factor 1 / (1 + mu) (each of 1 + g and 1 + mu at least
    FACTOR_MIN), the delay as a fraction of a horizon step clipped to [-1, 1]] and w_r, the
    rate-tracking disturbance (rad/s)."""
    gain = wp.max(1.0 + z[0], FACTOR_MIN)
    inv_mass_factor = 1.0 / wp.max(1.0 + z[1], FACTOR_MIN)
    return wp.vec3(gain, inv_mass_factor, wp.clamp(z[2], -1.0, 1.0)), wp.vec3(z[3], z[4], z[5])


@wp.func
def draw_uncertainty(
    seed: wp.array(dtype=int), smp: Sampling, l: int, w_k: wp.array2d(dtype=wp.vec3),
    w_r: wp.array2d(dtype=wp.vec3),
):  # fmt: skip
    """Rollout l's uncertainty along the horizon, w_k[l, :] and w_r[l, :] (one thread a rollout)."""
    rng = wp.rand_init(seed[0], UNC_STREAM + l)
    z = wp.spatial_vector()
    for i in range(w_k.shape[1]):
        z, rng = uncertainty_step(rng, i, z, smp)
        k, r = uncertainty_of(z)
        w_k[l, i] = k
        w_r[l, i] = r


@wp.func
def model_input(
    uf: Any, u1: Any, u2: Any, u3: Any, pf: Any, p1: Any, p2: Any, p3: Any, gain: Any, delay: Any, rx: Any,
    ry: Any, rz: Any, lo: wp.vec4, hi: wp.vec4,
):  # fmt: skip
    """The input a nested rollout's vehicle gets at a horizon step for the sample's u there,
    after the sample's u at the step before, p (at the first step the last step's U*_0, the
    command being applied): the input delay d to first order, u + (d / dt) (u_prev - u) (delay =
    d / dt in [-1, 1]: d > 0, later, blends the two steps' inputs; d < 0, earlier, extrapolates
    the backward slope), clamped to the input limits as the samples are; then the collective
    thrust times the thrust gain 1 + g and the rate-tracking disturbance (rad/s) added to the
    commanded rates (the rate loop tracks omega_cmd + w_r). Floats or VLs."""
    o = one(uf)
    ef = wp.max(wp.min(uf + vmul(delay, pf - uf), hi[0] * o), lo[0] * o)
    e1 = wp.max(wp.min(u1 + vmul(delay, p1 - u1), hi[1] * o), lo[1] * o)
    e2 = wp.max(wp.min(u2 + vmul(delay, p2 - u2), hi[2] * o), lo[2] * o)
    e3 = wp.max(wp.min(u3 + vmul(delay, p3 - u3), hi[3] * o), lo[3] * o)
    return vmul(gain, ef), e1 + rx, e2 + ry, e3 + rz


@wp.func
def applied_input(u: wp.vec4, u_prev: wp.vec4, k: wp.vec3, r: wp.vec3, smp: Sampling, m: Model):
    """model_input of one rollout (w_k = k, w_r = r): the input its vehicle gets and its inverse
    mass."""
    af, a1, a2, a3 = model_input(
        u[0], u[1], u[2], u[3], u_prev[0], u_prev[1], u_prev[2], u_prev[3], k[0], k[2], r[0], r[1], r[2], smp.lo,
        smp.hi,
    )  # fmt: skip
    return wp.vec4(af, a1, a2, a3), m.inv_mass * k[1]


@wp.func
def reference_pose(pv: wp.spatial_vector, acc: wp.vec3, yaw: float, gravity: float):
    """A reference row's position and velocity (pv) and the flatness attitude from acc and yaw
    (Warp's x, y, z, w quaternion)."""
    f = wp.vec3(acc[0], acc[1], acc[2] + gravity)
    z = wp.vec3(0.0, 0.0, 1.0)
    if wp.length(f) > 1.0e-6:
        z = wp.normalize(f)
    x_c = wp.vec3(wp.cos(yaw), wp.sin(yaw), 0.0)
    y = wp.cross(z, x_c)
    if wp.length(y) > 1.0e-6:
        y = wp.normalize(y)
    else:
        y = wp.vec3(-wp.sin(yaw), wp.cos(yaw), 0.0)
    x = wp.cross(y, z)
    return wp.vec3(pv[0], pv[1], pv[2]), wp.vec3(pv[3], pv[4], pv[5]), wp.quat_from_matrix(wp.matrix_from_cols(x, y, z))


@wp.func
def reference_of(io: HostIo, i: int, gravity: float):
    """Reference row i from the float64 input buffer's row i (rounded to float32 first): its
    position, velocity and attitude (reference_pose)."""
    r = io.ref_at + 10 * i
    inputs = io.inputs
    pv = wp.spatial_vector(
        float(inputs[r]), float(inputs[r + 1]), float(inputs[r + 2]),
        float(inputs[r + 3]), float(inputs[r + 4]), float(inputs[r + 5]),
    )  # fmt: skip
    acc = wp.vec3(float(inputs[r + 6]), float(inputs[r + 7]), float(inputs[r + 8]))
    return reference_pose(pv, acc, float(inputs[r + 9]), gravity)


@wp.func
def reference_row(io: HostIo, i: int, gravity: float, ref: wp.array2d(dtype=float)):
    """Row i of ref (N+1, 13): position and velocity, the flatness attitude (reference_of), zero
    rates."""
    p, v, q = reference_of(io, i, gravity)
    for j in range(3):
        ref[i, j] = p[j]
        ref[i, 3 + j] = v[j]
    ref[i, 6] = q[3]
    ref[i, 7] = q[0]
    ref[i, 8] = q[1]
    ref[i, 9] = q[2]
    for j in range(3):
        ref[i, 10 + j] = 0.0


@wp.func
def store_state(states: wp.array2d(dtype=float), row: int, p: wp.vec3, v: wp.vec3, q: wp.quat, w: wp.vec3):
    """Row `row` of states (., 13) in harness.core's layout (q as w, x, y, z)."""
    for j in range(3):
        states[row, j] = p[j]
        states[row, 3 + j] = v[j]
        states[row, 7 + j] = q[j]
        states[row, 10 + j] = w[j]
    states[row, 6] = q[3]


@wp.func
def noisy_input(rng: wp.uint32, i: int, base: wp.vec4, eps: wp.vec4, smp: Sampling):
    """Step i of a noisy sample around `base`: the AR(1) noise eps_i = rho eps_{i-1} + sqrt(1 -
    rho^2) n_i (eps_0 = n_0), n_i ~ N(0, I) from four uniforms of rng. Returns u = base + Sigma_u
    eps_i, eps_i and the advanced random state (a wp.func advances a copy: the caller keeps it)."""
    a = box_muller(wp.randf(rng), wp.randf(rng))
    b = box_muller(wp.randf(rng), wp.randf(rng))
    n = wp.vec4(a[0], a[1], b[0], b[1])
    e = n
    if i > 0:
        e = smp.corr * eps + wp.sqrt(1.0 - smp.corr * smp.corr) * n
    return base + wp.cw_mul(smp.sigma, e), e, rng


@wp.func
def sample_mean(guided: bool, i: int, nominal: wp.array(dtype=wp.vec4), aux: wp.array(dtype=wp.vec4)):
    """The mean of sample step i: the guidance's U_aux (guided) or the nominal."""
    if guided:
        return aux[i]
    return nominal[i]


@wp.kernel
def sample_kernel(ro: Rollouts, offset: int):
    """samples[k, i] (K, N): Eq. (5) and (9). Even k around U_aux when use_aux[0], odd k (or all,
    without guidance) around the nominal. k = 0 and k = 1 carry no noise (the nominal and U_aux).
    Thread ids start at `offset` (the CPU splits the launch).
    The noise is N(0, Sigma_u) at every step, correlated along the horizon by an AR(1) filter
    eps_i = rho eps_{i-1} + sqrt(1 - rho^2) n_i (rho = smp.corr; 0 gives white noise)."""
    sample_thread(ro, wp.tid() + offset)


@wp.func
def sample_thread(ro: Rollouts, k: int):
    """Sample k of sample_kernel (samples[k, :])."""
    samples = ro.samples
    n_steps = samples.shape[1]
    guided = ro.use_aux[0] != 0.0 and k % 2 == 0
    rng = wp.rand_init(ro.seed[0], ro.L * n_steps + k)
    eps = wp.vec4(0.0)
    base_next = sample_mean(guided, 0, ro.nominal, ro.aux)
    for i in range(n_steps):
        base = base_next
        # the next step's mean, loaded before this step's store (which it would wait for)
        base_next = sample_mean(guided, wp.min(i + 1, n_steps - 1), ro.nominal, ro.aux)
        u = base
        if k >= 2:
            u, eps, rng = noisy_input(rng, i, base, eps, ro.smp)
        samples[k, i] = wp.max(wp.min(u, ro.smp.hi), ro.smp.lo)


@wp.func
def reference_at(ref: wp.array2d(dtype=float), row: int, m: Model):
    """Row `row` of ref (N+1, 13): the reference position, velocity, attitude (Warp's x, y, z, w
    quaternion) and rates."""
    p_r = wp.vec3(ref[row, 0], ref[row, 1], ref[row, 2])
    v_r = wp.vec3(ref[row, 3], ref[row, 4], ref[row, 5])
    q_r = wp.quat(ref[row, 7], ref[row, 8], ref[row, 9], ref[row, 6])
    w_r = wp.vec3(ref[row, 10], ref[row, 11], ref[row, 12])
    return p_r, v_r, q_r, w_r


@wp.func
def reference_at(io: HostIo, row: int, m: Model):  # noqa: F811
    """Reference row `row` straight from the float64 inputs (reference_of; the values
    reference_row stores): position, velocity, attitude, zero rates."""
    p_r, v_r, q_r = reference_of(io, row, m.gravity)
    return p_r, v_r, q_r, wp.vec3(0.0)


@wp.func
def rollout_step_at(
    p: wp.vec3, v: wp.vec3, q: wp.quat, w: wp.vec3, u: wp.vec4, u_prev: wp.vec4, df_hat: wp.vec3, dt_hat: wp.vec3,
    l: int, i: int, n_steps: int, ro: Rollouts,
):  # fmt: skip
    """Horizon step i of rollout l under input u (Eq. 10, disturbance sigma_hat + w^l_i; with
    the model uncertainty, smp.unc_on, the input and mass model_input gives from w_k, w_r and
    u_prev, the sample's input at step i - 1) against ref's row i + 1 (rollout_step_of)."""
    smp = ro.smp
    df = df_hat
    dtau = dt_hat
    if smp.noise_on != 0:
        df = df + ro.w_f[l, i]
        dtau = dtau + ro.w_t[l, i]
    a = u
    inv_mass = ro.m.inv_mass
    if smp.unc_on != 0:
        a, inv_mass = applied_input(u, u_prev, ro.w_k[l, i], ro.w_r[l, i], smp, ro.m)
    return rollout_step_of(p, v, q, w, u, a, inv_mass, df, dtau, ro.ref, i + 1, i == n_steps - 1, ro.m, ro.c)


@wp.func
def rollout_step_of(
    p: wp.vec3, v: wp.vec3, q: wp.quat, w: wp.vec3, u: wp.vec4, a: wp.vec4, inv_mass: float, df: wp.vec3,
    dtau: wp.vec3, ref: Any, row: int, last: bool, m: Model, c: Cost,
):  # fmt: skip
    """rollout_step on one rollout's state as vectors (q: Warp's x, y, z, w quaternion), the
    sample's input u (its cost) and the input a the vehicle gets, of inverse mass inv_mass: the
    state after the horizon step and its cost against reference row `row` of ref."""
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, cost = rollout_step(
        p[0], p[1], p[2], v[0], v[1], v[2], q[3], q[0], q[1], q[2], w[0], w[1], w[2], u[0], u[1], u[2], u[3],
        a[0], a[1], a[2], a[3], df[0], df[1], df[2], dtau[0], dtau[1], dtau[2], inv_mass, ref, row, last, m, c,
    )  # fmt: skip
    return wp.vec3(px, py, pz), wp.vec3(vx, vy, vz), wp.quat(qx, qy, qz, qw), wp.vec3(wx, wy, wz), cost


@wp.kernel
def rollout_kernel(ro: Rollouts, offset: int):
    """costs[k * L + l] (K*L,): J^{k,l} of Eq. (11) for the rollout of Eq. (10), x_t^{k,l} = x_t,
    disturbance sigma_hat + w^l_i. Thread ids start at `offset` (the CPU splits the launch)."""
    rollout_thread(ro, wp.tid() + offset)


@wp.func
def rollout_thread(ro: Rollouts, tid: int):
    """Rollout tid = k L + l of rollout_kernel: costs[tid]."""
    k = tid // ro.L
    l = tid - k * ro.L
    p, v, q, w = load_state(ro.x0)
    df_hat, dt_hat = load_sigma(ro.sigma_hat)
    n_steps = ro.samples.shape[1]
    u_prev = first_prev_input(ro)
    total = float(0.0)
    for i in range(n_steps):
        u = ro.samples[k, i]
        p, v, q, w, sc = rollout_step_at(p, v, q, w, u, u_prev, df_hat, dt_hat, l, i, n_steps, ro)
        u_prev = u
        total += sc
    ro.costs[tid] = total


@wp.func
def first_prev_input(ro: Rollouts):
    """u_{-1} of the rollouts' input delay (model_input): the last step's U*_0, the command being
    applied when this step starts, as prepare_kernel stored it (read only with the model
    uncertainty on)."""
    u = wp.vec4(0.0)
    if ro.smp.unc_on != 0:
        u = ro.u_before[0]
    return u


@wp.kernel
def sample_rollout_kernel(ro: Rollouts):
    """sample_kernel and rollout_kernel in one launch (CUDA: one graph node less): the thread of
    rollout (k, l) draws sample k itself, step by step, as sample_kernel does (the L threads of a
    sample draw the same numbers; l = 0 stores them for the weighted sum), and rolls it out.
    Samples and costs are the two kernels', bit for bit."""
    sample_rollout_thread(ro, wp.tid())


@wp.kernel
def sample_rollout_batch_kernel(ros: wp.array(dtype=Rollouts), alive: wp.array(dtype=wp.int32)):
    """sample_rollout_kernel of B vehicles (dim (B, K L)): vehicle b's rollouts over its buffers."""
    b, tid = wp.tid()
    if alive[b] != 0:
        sample_rollout_thread(ros[b], tid)


@wp.func
def sample_rollout_thread(ro: Rollouts, tid: int):
    """Rollout tid = k L + l of sample_rollout_kernel: its sample drawn, stored (l = 0), rolled out."""
    k = tid // ro.L
    l = tid - k * ro.L
    samples = ro.samples
    n_steps = samples.shape[1]
    guided = ro.use_aux[0] != 0.0 and k % 2 == 0
    rng = wp.rand_init(ro.seed[0], ro.L * n_steps + k)
    eps = wp.vec4(0.0)
    p, v, q, w = load_state(ro.x0)
    df_hat, dt_hat = load_sigma(ro.sigma_hat)
    u_prev = first_prev_input(ro)
    total = float(0.0)
    for i in range(n_steps):
        u = sample_mean(guided, i, ro.nominal, ro.aux)
        if k >= 2:
            u, eps, rng = noisy_input(rng, i, u, eps, ro.smp)
        u = wp.max(wp.min(u, ro.smp.hi), ro.smp.lo)
        if l == 0:
            samples[k, i] = u
        p, v, q, w, sc = rollout_step_at(p, v, q, w, u, u_prev, df_hat, dt_hat, l, i, n_steps, ro)
        u_prev = u
        total += sc
    ro.costs[tid] = total


@wp.kernel
def stats_kernel(ro: Rollouts, se: StepEnd):
    """Eq. (12) and (13): mean, unbiased variance (0 when L = 1) and J_total = mean + gamma var."""
    sample_stats(wp.tid(), ro.costs, ro.L, se.gamma, se.mean, se.var, se.total)


@wp.func
def sample_stats(
    k: int,
    costs: wp.array(dtype=float),
    L: int,
    gamma: float,
    mean: wp.array(dtype=float),
    var: wp.array(dtype=float),
    total: wp.array(dtype=float),
):
    s = float(0.0)
    for l in range(L):
        s += costs[k * L + l]
    mu = s / float(L)
    v = float(0.0)
    if L > 1:
        for l in range(L):
            d = costs[k * L + l] - mu
            v += d * d
        v = v / float(L - 1)
    mean[k] = mu
    var[k] = v
    t = finite_cost(mu + gamma * v)
    total[k] = t
    return t


@wp.func
def finite_cost(c: float):
    """c, or 3e38 where it is not finite (a rollout that blew up): J_total's clamp, which the
    robust scale applies to J-bar too."""
    if wp.isfinite(c):
        return c
    return 3.0e38


@wp.func
def eq6_weight(total: float, min_cost: float, lam: float, tau: float, scale: float, use_spread: int):
    """Eq. (6)'s unnormalized weight with the minimum subtracted, in (0, 1]: exp(-(J - J_min) /
    lambda), or on the normalized cost exp(-tau (J - J_min) / scale) (use_spread; scale:
    cost_scale's, the spread or the robust scale)."""
    if use_spread != 0:
        return wp.exp(-tau * (total - min_cost) / scale)
    return wp.exp(-(total - min_cost) / lam)


@wp.func
def spread_of(total_sum: float, min_cost: float, n: int):
    """mean J - J_min over the n samples: the cost scale of the spread-normalized Eq. (6)."""
    return wp.max(total_sum / float(n) - min_cost, 1.0e-12)


@wp.func
def cost_scale(lane: int, nb: int, se: StepEnd, total_sum: float, min_cost: float, n: int):
    """The cost scale of Eq. (6)'s normalized temperature this step (cost_scale): spread
    (se.scale_quantile 0) the mean excess of J_total over its minimum (spread_of, from the n
    samples' sum and min); robust (se.scale_quantile in (0, 1)) the scale_quantile-quantile of
    the mean cost's excess J-bar - J-bar_min over the K samples (excess_quantile of se.mean, which
    the block's lanes have stored), which gamma does not move. Both floored at 1e-12. Every lane
    of the block calls it (the robust scale's tile reductions)."""
    if se.scale_quantile > 0.0:
        return wp.max(excess_quantile(lane, nb, se.mean, se.scale_quantile), 1.0e-12)
    return spread_of(total_sum, min_cost, n)


@wp.func_native(
    """
union { int i; float f; } u;
u.i = bits;
return u.f;
"""
)
def float_of_bits(bits: int) -> float: ...  # the float32 whose IEEE 754 bit pattern is `bits`


@wp.func
def count_at_most(lane: int, nb: int, x: wp.array(dtype=float), x_min: float, t: float):
    """How many of the samples k have finite_cost(x_k) - x_min <= t, counted by the block (every
    lane calls it: a tile reduction)."""
    c = wp.int32(0)
    for k in range(lane, x.shape[0], nb):
        if finite_cost(x[k]) - x_min <= t:
            c += 1
    return wp.tile_sum(wp.tile(c))[0]


@wp.func
def excess_quantile(lane: int, nb: int, x: wp.array(dtype=float), q: float):
    """The q-quantile of the excesses e_k = x_k - min x over the K samples (x_k not finite read as
    3e38, finite_cost), as numpy.quantile's default computes it: h = q (K - 1), the order
    statistics e_(j), e_(j+1) at j = floor h, linearly interpolated. Exact, and computed by the
    block together (every lane calls it; tile reductions, nothing stored): e_(j) by bisection over
    the IEEE 754 bit patterns of the non-negative float32 excesses (ordered as the floats are),
    the least pattern with more than j excesses at or below it (31 rounds of a count), then
    e_(j+1) from one count and one min at e_(j)."""
    K = x.shape[0]
    lmin = float(3.4e38)
    for k in range(lane, K, nb):
        lmin = wp.min(lmin, finite_cost(x[k]))
    x_min = wp.tile_min(wp.tile(lmin))[0]
    h = q * float(K - 1)
    j = int(h)
    t = h - float(j)
    lo = wp.int32(-1)  # at most j excesses at or below lo's float (-1: below every float)
    hi = wp.int32(2139095039)  # 0x7F7FFFFF, FLT_MAX's pattern: every excess at or below it
    for _r in range(31):  # hi - lo from 2^31 - 2^23 down to 1
        mid = lo + (hi - lo) // 2
        if count_at_most(lane, nb, x, x_min, float_of_bits(mid)) > j:
            hi = mid
        else:
            lo = mid
    a = float_of_bits(hi)  # e_(j)
    c = wp.int32(0)
    above = float(3.4e38)
    for k in range(lane, K, nb):
        e = finite_cost(x[k]) - x_min
        if e <= a:
            c += 1
        else:
            above = wp.min(above, e)
    n_at_most = wp.tile_sum(wp.tile(c))[0]
    b = wp.tile_min(wp.tile(above))[0]
    if n_at_most > j + 1:  # e_(j+1) ties with e_(j)
        b = a
    # numpy's _lerp: a + (b - a) t, from b's side for t >= 0.5
    d = b - a
    if t >= 0.5:
        return b - d * (1.0 - t)
    return a + d * t


@wp.kernel
def normalized_weights_kernel(se: StepEnd):
    """Eq. (6)'s normalized weights on the raw cost with lambda for given J_total (K,), one block
    (launch_tiled): J_min and the sum as tile reductions, each lane its samples' eq6_weight
    (MPPIEngine.weights_of; the step computes the same weights inside post_kernel)."""
    _blk, lane = wp.tid()
    nb = wp.block_dim()
    total = se.total
    weights = se.weights
    K = total.shape[0]
    lmin = float(3.4e38)
    for k in range(lane, K, nb):
        lmin = wp.min(lmin, total[k])
    mn = wp.tile_min(wp.tile(lmin))[0]
    lw = float(0.0)
    for k in range(lane, K, nb):
        w = eq6_weight(total[k], mn, se.lam, 0.0, 1.0, 0)
        weights[k] = w
        lw += w
    ws = wp.tile_sum(wp.tile(lw))[0]
    for k in range(lane, K, nb):  # the lane's own samples: no other lane's writes read
        weights[k] = weights[k] / ws


@wp.func
def finalize_values(
    i: int, a_sum: wp.vec4, b_sum: wp.vec4, w_sum: float, c: Cost, shift: float, ustar: wp.array(dtype=wp.vec4),
    nominal: wp.array(dtype=wp.vec4),
):  # fmt: skip
    """Eq. (7), row i: U*_i = sum_k w_k U^k_i / sum_k w_k, and the nominal for the next step: U*
    shifted by `shift` horizon steps (control period / step length; 1 gives the paper's
    {u*_1, ..., u*_{N-1}, u_ref}), interpolating linearly, with u_ref past the end. From the sums
    themselves: a_sum = sum_k w_k U^k_i, b_sum the same of row i + 1 (unused for the last row),
    w_sum = sum_k w_k (finish_rows reads them from usum)."""
    inv = 1.0 / w_sum
    ustar[i] = a_sum * inv
    a = a_sum * inv
    b = c.u_ref
    if i < ustar.shape[0] - 1:
        b = b_sum * inv
    nominal[i] = a + shift * (b - a)


@wp.kernel
def nominal_rollout_kernel(ro: Rollouts, se: StepEnd):
    """The optimal sequence's rollout (no w): states (N+1, 13) and out (8,) =
    [f_T, omega_cmd (3) of u*_0, the predicted omega at the end of step 0 (3), min J_total]."""
    optimal_rollout(ro.x0, se.ustar, ro.sigma_hat, ro.m, se.states)
    first_step_out(ro.x0, se.ustar[0], ro.sigma_hat, se.min_cost[0], ro.m, se.out)


@wp.func
def optimal_rollout(
    x0: wp.array(dtype=float),
    ustar: wp.array(dtype=wp.vec4),
    sigma_hat: wp.array(dtype=float),
    m: Model,
    states: wp.array2d(dtype=float),
):
    """The optimal sequence's rollout (no w): states (N+1, 13)."""
    p, v, q, w = load_state(x0)
    df, dtau = load_sigma(sigma_hat)
    h = m.dt / float(m.substeps)
    for j in range(13):
        states[0, j] = x0[j]
    for i in range(ustar.shape[0]):
        for _s in range(m.substeps):
            p, v, q, w = step_state(p, v, q, w, ustar[i], df, dtau, h, m)
        store_state(states, i + 1, p, v, q, w)


@wp.func
def first_step_out(
    x0: wp.array(dtype=float), u0: wp.vec4, sigma_hat: wp.array(dtype=float), min_cost: float, m: Model,
    out: wp.array(dtype=float),
):  # fmt: skip
    """out (8,) = [f_T, omega_cmd (3) of u*_0, the predicted omega at the end of step 0 (3), min
    J_total]: the first step of optimal_rollout again (the same operations, so states[1]'s rates)."""
    p, v, q, w = load_state(x0)
    df, dtau = load_sigma(sigma_hat)
    h = m.dt / float(m.substeps)
    for _s in range(m.substeps):
        p, v, q, w = step_state(p, v, q, w, u0, df, dtau, h, m)
    for j in range(4):
        out[j] = u0[j]
    out[4] = w[0]
    out[5] = w[1]
    out[6] = w[2]
    out[7] = min_cost


# --- the host's work on the device: inputs, the L1 observer, the command ----------------------
# In float64, with controller/l1_observer.py's and the controller's operations in their order,
# so that the device gives the host's numbers (tests/unit/test_device_observer.py).

# the float64 input buffer: [aux (N nu) | x0 (nx) | ref_pva ((N+1) 10) | sigma (6) | use_aux | observe | ticket]
# the float64 output: [u*_0 (4) | predicted omega (3) | min J | rate_f (3) | tau (3) | sigma_hat (6) |
#   the L1 input augmentation's command: thrust, rates (3), torque (3)]
OUT_U, OUT_W, OUT_MIN, OUT_RATE_F, OUT_TAU, OUT_SIGMA, OUT_AUG, OUT_SIZE = (
    wp.constant(v) for v in (0, 4, 7, 8, 11, 14, 20, 27)
)
# observer state (float64): [v_hat (3) | w_hat (3) | sigma_v (3) | sigma_w (3) | sigma_hat (6) |
#   prev state (13) | have_prev | last thrust | last tau (3) | rate_f (3) | the augmentation's filters:
#   f_z (1), moments first stage (3), moments (3)]
OBS_VHAT, OBS_WHAT, OBS_SV, OBS_SW, OBS_SIG, OBS_PREV, OBS_HAVE, OBS_THRUST, OBS_TAU, OBS_RATE_F = (
    wp.constant(v) for v in (0, 3, 6, 9, 12, 18, 31, 32, 33, 36)
)
OBS_FZ, OBS_M1, OBS_M2, OBS_SIZE = (wp.constant(v) for v in (39, 40, 43, 46))
# parameters (float64): [mass, g, J (3), drag (3), dt, a_v, a_omega, gain_v, gain_w, alpha_f,
#   alpha_t, estimate_torque, J K_w (3), alpha_rate, augment (1: the estimate is cancelled at the
#   input, not fed to the rollouts), the augmentation's filter gains (thrust, moments 1 and 2),
#   the collective thrust limit]
PAR_M, PAR_G, PAR_J, PAR_D, PAR_DT, PAR_AV, PAR_AW, PAR_GV, PAR_GW, PAR_AF, PAR_AT, PAR_ET, PAR_JK, PAR_AR = (
    wp.constant(v) for v in (0, 1, 2, 5, 8, 9, 10, 11, 12, 13, 14, 15, 16, 19)
)
PAR_AUG, PAR_A_FZ, PAR_A_M1, PAR_A_M2, PAR_FMAX, PAR_SIZE = (wp.constant(v) for v in (20, 21, 22, 23, 24, 25))


@wp.func
def input_aux_row(io: HostIo, i: int):
    """U_aux's row i from the float64 input buffer (which starts with it), rounded to float32."""
    a = 4 * i
    inputs = io.inputs
    return wp.vec4(float(inputs[a]), float(inputs[a + 1]), float(inputs[a + 2]), float(inputs[a + 3]))


@wp.func
def input_state(io: HostIo):
    """x0 from the float64 input buffer, rounded to float32: what unpack stores and load_state
    loads (q as Warp's x, y, z, w)."""
    inputs = io.inputs
    xa = io.x_at
    p = wp.vec3(float(inputs[xa]), float(inputs[xa + 1]), float(inputs[xa + 2]))
    v = wp.vec3(float(inputs[xa + 3]), float(inputs[xa + 4]), float(inputs[xa + 5]))
    q = wp.quat(float(inputs[xa + 7]), float(inputs[xa + 8]), float(inputs[xa + 9]), float(inputs[xa + 6]))
    w = wp.vec3(float(inputs[xa + 10]), float(inputs[xa + 11]), float(inputs[xa + 12]))
    return p, v, q, w


@wp.func
def unpack(
    tid: int,
    nt: int,
    io: HostIo,
    aux: wp.array(dtype=wp.vec4),
    x0: wp.array(dtype=float),
    use_aux: wp.array(dtype=float),
):
    """Thread tid's share (of nt threads) of the float32 inputs of the rollouts from the one
    float64 input buffer (rounded to nearest, as numpy's float64 -> float32 assignment): aux rows
    tid, tid + nt, ..., the same of x0, use_aux on thread 0; sigma_hat is observe()'s, the
    reference rows reference_row's."""
    inputs = io.inputs
    for r in range(tid, aux.shape[0], nt):
        aux[r] = input_aux_row(io, r)
    for j in range(tid, 13, nt):
        x0[j] = float(inputs[io.x_at + j])
    if tid == 0:
        use_aux[0] = float(inputs[io.use_aux_at])


@wp.func
def rot_f64(qw: wp.float64, qx: wp.float64, qy: wp.float64, qz: wp.float64):
    """harness.core.quat_to_rot, element by element, in its order."""
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    return wp.mat33d(
        one - two * (qy * qy + qz * qz), two * (qx * qy - qw * qz), two * (qx * qz + qw * qy),
        two * (qx * qy + qw * qz), one - two * (qx * qx + qz * qz), two * (qy * qz - qw * qx),
        two * (qx * qz - qw * qy), two * (qy * qz + qw * qx), one - two * (qx * qx + qy * qy),
    )  # fmt: skip


@wp.func
def observe(io: HostIo, sigma_hat: wp.array(dtype=float)):
    """controller/l1_observer.py's L1Observer.update(x, last thrust, last tau) when the input
    flag `observe` is set (else sigma_hat stays the input's): the predictor over the last
    interval with harness.core.dynamics, the piecewise-constant adaptation, the low-pass; sigma_hat
    (float32, for the rollouts; the input's when the estimate is cancelled at the input instead,
    PAR_AUG) and obs[OBS_SIG:] (float64). observed_sigma gives the same sigma_hat without the
    stores."""
    inputs = io.inputs
    obs = io.obs
    if inputs[io.observe_at] == wp.float64(0.0):
        for j in range(6):
            obs[OBS_SIG + j] = inputs[io.sigma_at + j]
            sigma_hat[j] = float(inputs[io.sigma_at + j])
    elif obs[OBS_HAVE] == wp.float64(0.0):  # the first update resets (L1Observer.update with no prev)
        for j in range(3):
            obs[OBS_VHAT + j] = inputs[io.x_at + 3 + j]
            obs[OBS_WHAT + j] = inputs[io.x_at + 10 + j]
            obs[OBS_SV + j] = wp.float64(0.0)
            obs[OBS_SW + j] = wp.float64(0.0)
        for j in range(6):
            obs[OBS_SIG + j] = wp.float64(0.0)
        for j in range(13):
            obs[OBS_PREV + j] = inputs[io.x_at + j]
        obs[OBS_HAVE] = wp.float64(1.0)
        for j in range(6):
            sigma_hat[j] = float(obs[OBS_SIG + j])
    else:
        update_observer(io, sigma_hat)
    if io.par[PAR_AUG] != wp.float64(0.0):  # the estimate goes to the input, not to the rollouts
        for j in range(6):
            sigma_hat[j] = float(inputs[io.sigma_at + j])


@wp.func
def observed_sigma(io: HostIo):
    """The sigma_hat (force, torque; float64, before its rounding to float32) that observe()
    would give now, without its stores: every rollout thread of prepare_rollout_kernel computes
    it; the step's end runs observe() itself once (post_kernel's observe_lane)."""
    inputs = io.inputs
    sig_f = load3d(inputs, io.sigma_at)
    sig_t = load3d(inputs, io.sigma_at + 3)
    if io.par[PAR_AUG] == wp.float64(0.0) and inputs[io.observe_at] != wp.float64(0.0):
        if io.obs[OBS_HAVE] == wp.float64(0.0):
            sig_f = wp.vec3d()
            sig_t = wp.vec3d()
        else:
            _v, _w, _sv, _sw, sig_f, sig_t = observer_update(io)
    return sig_f, sig_t


@wp.func
def load3d(a: wp.array(dtype=wp.float64), at: int):
    return wp.vec3d(a[at], a[at + 1], a[at + 2])


@wp.func
def observer_update(io: HostIo):
    """L1Observer.update's arithmetic in its operations' order, from the previous state, the
    parameters, the observer's state and the measured state: v_hat, w_hat, sigma_v, sigma_w and
    the low-passed sigma_hat (force, torque), float64, nothing stored."""
    inputs = io.inputs
    obs = io.obs
    par = io.par
    vp = load3d(obs, OBS_PREV + 3)
    wx = obs[OBS_PREV + 10]
    wy = obs[OBS_PREV + 11]
    wz = obs[OBS_PREV + 12]
    r = rot_f64(obs[OBS_PREV + 6], obs[OBS_PREV + 7], obs[OBS_PREV + 8], obs[OBS_PREV + 9])
    m = par[PAR_M]
    g = par[PAR_G]
    jx = par[PAR_J]
    jy = par[PAR_J + 1]
    jz = par[PAR_J + 2]
    dr = load3d(par, PAR_D)
    dt = par[PAR_DT]
    a_v = par[PAR_AV]
    a_w = par[PAR_AW]
    gain_v = par[PAR_GV]
    gain_w = par[PAR_GW]
    alpha_f = par[PAR_AF]
    alpha_t = par[PAR_AT]
    est_torque = par[PAR_ET]
    thrust = obs[OBS_THRUST]
    tau = load3d(obs, OBS_TAU)
    v_hat = load3d(obs, OBS_VHAT)
    w_hat = load3d(obs, OBS_WHAT)
    s_v = load3d(obs, OBS_SV)
    s_w = load3d(obs, OBS_SW)
    sig_f = load3d(obs, OBS_SIG)
    sig_t = load3d(obs, OBS_SIG + 3)
    x_at = io.x_at
    v_m = load3d(inputs, x_at + 3)
    w_m = load3d(inputs, x_at + 10)
    # the model's derivative at the previous state (harness.core.dynamics, still air)
    vx = vp[0]
    vy = vp[1]
    vz = vp[2]
    fx = -dr[0] * (r[0, 0] * vx + r[1, 0] * vy + r[2, 0] * vz)
    fy = -dr[1] * (r[0, 1] * vx + r[1, 1] * vy + r[2, 1] * vz)
    fz = thrust - dr[2] * (r[0, 2] * vx + r[1, 2] * vy + r[2, 2] * vz)
    acc = wp.vec3d(
        (r[0, 0] * fx + r[0, 1] * fy + r[0, 2] * fz) / m,
        (r[1, 0] * fx + r[1, 1] * fy + r[1, 2] * fz) / m,
        (r[2, 0] * fx + r[2, 1] * fy + r[2, 2] * fz) / m - g,
    )
    w_dot = wp.vec3d(
        (tau[0] - (wy * jz * wz - wz * jy * wy)) / jx,
        (tau[1] - (wz * jx * wx - wx * jz * wz)) / jy,
        (tau[2] - (wx * jy * wy - wy * jx * wx)) / jz,
    )
    wp_prev = wp.vec3d(wx, wy, wz)
    err_v = wp.vec3d()
    err_w = wp.vec3d()
    for j in range(3):
        v_hat[j] = v_hat[j] + dt * (acc[j] + s_v[j] + a_v * (v_hat[j] - vp[j]))
        w_hat[j] = w_hat[j] + dt * (w_dot[j] + s_w[j] + a_w * (w_hat[j] - wp_prev[j]))
        err_v[j] = v_hat[j] - v_m[j]
        err_w[j] = w_hat[j] - w_m[j]
        s_v[j] = -gain_v * err_v[j]
        s_w[j] = -gain_w * err_w[j]
    rn = rot_f64(inputs[x_at + 6], inputs[x_at + 7], inputs[x_at + 8], inputs[x_at + 9])
    bal = wp.vec3d()
    for j in range(3):
        bal[j] = s_v[j] + a_v * err_v[j]
    jv = wp.vec3d(jx, jy, jz)
    for j in range(3):
        force = m * (rn[0, j] * bal[0] + rn[1, j] * bal[1] + rn[2, j] * bal[2])
        torque = wp.float64(0.0)
        if est_torque != wp.float64(0.0):
            torque = jv[j] * (s_w[j] + a_w * err_w[j])
        sig_f[j] = sig_f[j] + alpha_f * (force - sig_f[j])
        sig_t[j] = sig_t[j] + alpha_t * (torque - sig_t[j])
    return v_hat, w_hat, s_v, s_w, sig_f, sig_t


@wp.func
def update_observer(io: HostIo, sigma_hat: wp.array(dtype=float)):
    """L1Observer.update (observer_update) and its stores. Every value is loaded before the
    first store (a load after a store to a buffer that might alias it waits for the store: one
    round trip to memory each)."""
    x = wp.vector(dtype=wp.float64, length=13)
    for j in range(13):
        x[j] = io.inputs[io.x_at + j]
    v_hat, w_hat, s_v, s_w, sig_f, sig_t = observer_update(io)
    obs = io.obs
    for j in range(3):
        obs[OBS_VHAT + j] = v_hat[j]
        obs[OBS_WHAT + j] = w_hat[j]
        obs[OBS_SV + j] = s_v[j]
        obs[OBS_SW + j] = s_w[j]
        obs[OBS_SIG + j] = sig_f[j]
        obs[OBS_SIG + 3 + j] = sig_t[j]
        sigma_hat[j] = float(sig_f[j])
        sigma_hat[3 + j] = float(sig_t[j])
    for j in range(13):
        obs[OBS_PREV + j] = x[j]


@wp.func
def command(io: HostIo, out: wp.array(dtype=float)):
    """The controller's outputs from u*_0 (out): the rate loop's torque for it,
    tau = (J K_w) (omega_cmd - omega) (harness.core.rate_loop_torque), the low-pass on the rate
    command, rate_f += alpha (omega_cmd - rate_f); the thrust and torque the observer is told
    were applied; and the float64 output (OUT_*). out64 is only stored to (on CUDA it may be
    host memory)."""
    inputs = io.inputs
    obs = io.obs
    par = io.par
    out64 = io.out64
    rf = wp.vec3d()
    tau = wp.vec3d()
    for j in range(3):
        w_cmd = wp.float64(out[1 + j])
        tau[j] = par[PAR_JK + j] * (w_cmd - inputs[io.x_at + 10 + j])
        r = obs[OBS_RATE_F + j]
        rf[j] = r + par[PAR_AR] * (w_cmd - r)
    thrust = wp.float64(out[0])
    sig = wp.spatial_vectord()
    for j in range(6):
        sig[j] = obs[OBS_SIG + j]
    for j in range(4):
        out64[OUT_U + j] = wp.float64(out[j])
    for j in range(3):
        out64[OUT_W + j] = wp.float64(out[4 + j])
        obs[OBS_RATE_F + j] = rf[j]
        obs[OBS_TAU + j] = tau[j]
        out64[OUT_RATE_F + j] = rf[j]
        out64[OUT_TAU + j] = tau[j]
    obs[OBS_THRUST] = thrust
    out64[OUT_MIN] = wp.float64(out[7])
    for j in range(6):
        out64[OUT_SIGMA + j] = sig[j]
    if par[PAR_AUG] != wp.float64(0.0):
        augment(io, thrust, rf, tau, sig)


@wp.func
def augment(io: HostIo, thrust: wp.float64, rate_f: wp.vec3d, tau: wp.vec3d, sig: wp.spatial_vectord):
    """controller/l1_augment.py's L1InputAugmentation (its update()'s filters, then augment()), in
    its operations' order: L1Quad's filters on the matched estimate sig (f_z, the moments), the
    command (thrust, the filtered rates, the rate loop's torque) with them cancelled (thrust - f_z
    clipped to [0, f_max], rates - tau_f / (J K_w), and torque - tau_f for a wrench output) into
    out64[OUT_AUG:], and the observer told that input."""
    obs = io.obs
    par = io.par
    out64 = io.out64
    fz = obs[OBS_FZ]
    fz = fz + par[PAR_A_FZ] * (sig[2] - fz)
    obs[OBS_FZ] = fz
    t = wp.clamp(thrust - fz, wp.float64(0.0), par[PAR_FMAX])
    obs[OBS_THRUST] = t
    out64[OUT_AUG] = t
    for j in range(3):
        m1 = obs[OBS_M1 + j]
        m1 = m1 + par[PAR_A_M1] * (sig[3 + j] - m1)
        m2 = obs[OBS_M2 + j]
        m2 = m2 + par[PAR_A_M2] * (m1 - m2)
        obs[OBS_M1 + j] = m1
        obs[OBS_M2 + j] = m2
        out64[OUT_AUG + 1 + j] = rate_f[j] - m2 / par[PAR_JK + j]
        tq = tau[j] - m2
        out64[OUT_AUG + 4 + j] = tq
        obs[OBS_TAU + j] = tq


@wp.kernel
def observer_kernel(io: HostIo, sigma_hat: wp.array(dtype=float)):
    """observe() alone (for a caller that needs sigma_hat before the step)."""
    observe(io, sigma_hat)


@wp.kernel
def prepare_kernel(io: HostIo, nt: int, run_observer: int, ro: Rollouts):
    """Everything before the sampling in one launch (one graph node on CUDA): prepare_thread."""
    prepare_thread(wp.tid(), nt, io, run_observer, ro)


@wp.kernel
def prepare_batch_kernel(
    ios: wp.array(dtype=HostIo), ros: wp.array(dtype=Rollouts), alive: wp.array(dtype=wp.int32), nt: int
):
    """prepare_kernel of B vehicles (dim (B, nt)): vehicle b's thread tid is prepare_thread over
    its own buffers, the observer on (its input flag `observe` says whether it estimates)."""
    b, tid = wp.tid()
    if alive[b] != 0:
        prepare_thread(tid, nt, ios[b], 1, ros[b])


@wp.func
def prepare_thread(tid: int, nt: int, io: HostIo, run_observer: int, ro: Rollouts):
    """Thread tid of prepare_kernel's launch over nt threads: every thread its
    share of the inputs (unpack), thread 0 the observer (run_observer), thread i <= N the
    reference row i (reference_row, from the float32 values of the inputs), thread j < L N the
    disturbance w^l_i (draw_disturbance) when they are drawn, thread l < L rollout l's model
    uncertainty along the horizon (draw_uncertainty, smp.unc_on) and thread 0 its u_{-1}, the last
    step's U*_0, into u_before. The launch has nt threads: at least N + 1 and (with the
    disturbances) L N."""
    unpack(tid, nt, io, ro.aux, ro.x0, ro.use_aux)
    if tid == 0 and run_observer != 0:
        observe(io, ro.sigma_hat)
    if tid < ro.ref.shape[0]:
        reference_row(io, tid, ro.m.gravity, ro.ref)
    n_steps = ro.w_f.shape[1]
    if ro.smp.noise_on != 0 and tid < ro.w_f.shape[0] * n_steps:
        l = tid // n_steps
        draw_disturbance(ro.seed, ro.smp, l, tid - l * n_steps, ro.w_f, ro.w_t)
    if ro.smp.unc_on != 0:
        if tid < ro.w_k.shape[0]:
            draw_uncertainty(ro.seed, ro.smp, tid, ro.w_k, ro.w_r)
        if tid == 0:
            ro.u_before[0] = ro.ustar[0]


@wp.kernel
def prepare_rollout_kernel(io: HostIo, run_observer: int, ro: Rollouts):
    """prepare_kernel and sample_rollout_kernel in one launch (CUDA: one graph node less), K L
    threads: the thread of rollout (k, l) reads the float64 inputs itself (x0, U_aux, the
    reference rows: reference_of, step by step), computes the observer's sigma_hat without
    storing anything of the observer (observed_sigma; the step's end runs observe() once, so no
    thread here reads a state another has stored), draws its disturbances w^l_i (disturbance_of)
    and its model uncertainty (uncertainty_step, the stream of draw_uncertainty's row l) and its
    sample k as sample_rollout_kernel, and rolls it out. The arrays prepare_kernel fills
    for the step's end and the diagnostics (x0, aux, use_aux, ref, w, w_k, w_r, u_before) are
    stored by the first threads and those of sample 0. Samples and costs are the two launches': on the CPU bit for
    bit, on CUDA to float32 rounding (with the reference and w in registers nvcc may contract
    multiply-adds differently; tests/unit/test_mppi_device.py)."""
    tid = wp.tid()
    L = ro.L
    smp = ro.smp
    samples = ro.samples
    nt = samples.shape[0] * L
    unpack(tid, nt, io, ro.aux, ro.x0, ro.use_aux)
    for r in range(tid, ro.ref.shape[0], nt):
        reference_row(io, r, ro.m.gravity, ro.ref)
    k = tid // L
    l = tid - k * L
    n_steps = samples.shape[1]
    df_hat, dt_hat = load_sigma(ro.sigma_hat)
    if run_observer != 0:
        sf, st = observed_sigma(io)
        df_hat = wp.vec3(float(sf[0]), float(sf[1]), float(sf[2]))
        dt_hat = wp.vec3(float(st[0]), float(st[1]), float(st[2]))
    p, v, q, w = input_state(io)
    guided = float(io.inputs[io.use_aux_at]) != 0.0 and k % 2 == 0
    rng = wp.rand_init(ro.seed[0], L * n_steps + k)
    eps = wp.vec4(0.0)
    rng_unc = wp.rand_init(ro.seed[0], UNC_STREAM + l)
    z = wp.spatial_vector()
    u_prev = wp.vec4(0.0)
    if smp.unc_on != 0:  # prepare_kernel's u_before, read by every thread itself
        u_prev = ro.ustar[0]
        if tid == 0:
            ro.u_before[0] = u_prev
    total = float(0.0)
    for i in range(n_steps):
        u = ro.nominal[i]
        if guided:
            u = input_aux_row(io, i)
        if k >= 2:
            u, eps, rng = noisy_input(rng, i, u, eps, smp)
        u = wp.max(wp.min(u, smp.hi), smp.lo)
        if l == 0:
            samples[k, i] = u
        df = df_hat
        dtau = dt_hat
        if smp.noise_on != 0:
            f, t = disturbance_of(ro.seed[0], smp, l, i, n_steps)
            df = df + f
            dtau = dtau + t
            if k == 0:
                ro.w_f[l, i] = f
                ro.w_t[l, i] = t
        a = u
        inv_mass = ro.m.inv_mass
        if smp.unc_on != 0:  # draw_uncertainty's row l, step by step
            z, rng_unc = uncertainty_step(rng_unc, i, z, smp)
            wk, wr = uncertainty_of(z)
            if k == 0:
                ro.w_k[l, i] = wk
                ro.w_r[l, i] = wr
            a, inv_mass = applied_input(u, u_prev, wk, wr, smp, ro.m)
        p, v, q, w, sc = rollout_step_of(p, v, q, w, u, a, inv_mass, df, dtau, io, i + 1, i == n_steps - 1, ro.m,
                                         ro.c)  # fmt: skip
        u_prev = u
        total += sc
    ro.costs[tid] = total


@wp.kernel
def post_kernel(
    ro: Rollouts, se: StepEnd, io: HostIo, observe_lane: int, chunk: int, chunk_u: wp.array2d(dtype=wp.vec4)
):
    """Everything after the rollouts in one block (launch_tiled, dim 1; one graph node on CUDA):
    Eq. (12)-(13) per sample (sample_stats), J_min and sum J (tile reductions), the step's cost
    scale (cost_scale, stored in se.scale), Eq. (6)'s weights (lambda, or the normalized
    temperature spread_tau on that scale when use_spread), the weighted sum
    of Eq. (7) over chunks of `chunk` samples (chunk_u (ceil(K / chunk), N): a (chunk, row) sum a
    lane, then a row's chunks a lane), then U* and the next nominal a row a lane (finish_rows),
    the optimal sequence's rollout beside the command and the seed's advance (finish_lanes). The
    lanes stride over the samples, then over the (chunk, row) pairs and the rows; on CUDA the
    block has at least two warps (the barriers are tile reductions, which synchronize the block
    only then); on the CPU the block is one lane, which visits everything in order: the sums are
    the separate kernels' atomics in their order, bit for bit. Lane observe_lane (none when
    negative) first runs the observer (observe(): prepare_rollout_kernel computed its sigma_hat
    without storing it), beside the others' statistics."""
    _blk, lane = wp.tid()
    post_block(lane, wp.block_dim(), ro, se, io, observe_lane, chunk, chunk_u)


@wp.kernel
def post_batch_kernel(
    ros: wp.array(dtype=Rollouts), ses: wp.array(dtype=StepEnd), ios: wp.array(dtype=HostIo),
    alive: wp.array(dtype=wp.int32), chunk: int, chunk_us: wp.array3d(dtype=wp.vec4), wrench: int,
    cmd: wp.array2d(dtype=float),
):  # fmt: skip
    """post_kernel of B vehicles (launch_tiled, dim [B]: a block a vehicle, over its buffers and its
    chunk_us[b]), then the vehicle's command into cmd[b] (command_row, lane 0, which stored it)."""
    b, lane = wp.tid()
    if alive[b] != 0:
        io = ios[b]
        post_block(lane, wp.block_dim(), ros[b], ses[b], io, -1, chunk, chunk_us[b])
        if lane == 0:
            command_row(io, wrench, cmd, b)


@wp.func
def command_row(io: HostIo, wrench: int, cmd: wp.array2d(dtype=float), b: int):
    """Row b of a batch's cmd (B, 4) from a vehicle's float64 output (rounded to float32): what
    MPPIController.update returns, [thrust, x, y, z], the rate-filtered rates (CTBR) or the rate
    loop's torque (wrench), or with the L1 input augmentation (PAR_AUG) its command."""
    out64 = io.out64
    t_at = OUT_U
    x_at = OUT_RATE_F
    if wrench != 0:
        x_at = OUT_TAU
    if io.par[PAR_AUG] != wp.float64(0.0):
        t_at = OUT_AUG
        x_at = OUT_AUG + 1
        if wrench != 0:
            x_at = OUT_AUG + 4
    cmd[b, 0] = float(out64[t_at])
    for j in range(3):
        cmd[b, 1 + j] = float(out64[x_at + j])


@wp.kernel
def gather_batch_kernel(
    ios: wp.array(dtype=HostIo), alive: wp.array(dtype=wp.int32), tick: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=float), ref: wp.array3d(dtype=float), stride: int,
    rows: int, observes: wp.array(dtype=wp.int32),
):  # fmt: skip
    """The batch's inputs into each vehicle's float64 input buffer (what MPPIController.update
    writes there; dim (B, max(13, rows))): x0 from state[b], the rows reference rows i = 0 .. N at
    t = (tick + i stride) control periods (the ref table's row tick + i stride, the last where it
    ends), no U_aux, and the observer's flag observes[b]."""
    b, t = wp.tid()
    if alive[b] == 0:
        return
    io = ios[b]
    inputs = io.inputs
    if t < 13:
        inputs[io.x_at + t] = wp.float64(state[b, t])
    if t < rows:
        row = wp.min(tick[0] + t * stride, ref.shape[1] - 1)
        for j in range(10):
            inputs[io.ref_at + 10 * t + j] = wp.float64(ref[b, row, j])
    if t == 0:
        inputs[io.use_aux_at] = wp.float64(0.0)
        inputs[io.observe_at] = wp.float64(float(observes[b]))


@wp.func
def post_block(
    lane: int, nb: int, ro: Rollouts, se: StepEnd, io: HostIo, observe_lane: int, chunk: int,
    chunk_u: wp.array2d(dtype=wp.vec4),
):  # fmt: skip
    """Lane `lane` of post_kernel's block of nb lanes."""
    total = se.total
    weights = se.weights
    samples = ro.samples
    K = total.shape[0]
    if lane == observe_lane:
        observe(io, ro.sigma_hat)
    lmin = float(3.4e38)
    lsum = float(0.0)
    for k in range(lane, K, nb):
        t = sample_stats(k, ro.costs, ro.L, se.gamma, se.mean, se.var, total)
        lmin = wp.min(lmin, t)
        lsum += t
    mn = wp.tile_min(wp.tile(lmin))[0]
    ts = wp.tile_sum(wp.tile(lsum))[0]
    scale = cost_scale(lane, nb, se, ts, mn, K)
    if lane == 0:
        se.scale[0] = scale
    lw = float(0.0)
    for k in range(lane, K, nb):
        w = eq6_weight(total[k], mn, se.lam, se.spread_tau, scale, se.use_spread)
        weights[k] = w
        lw += w
    ws = wp.tile_sum(wp.tile(lw))[0]
    # the weighted sum: a lane a (row, chunk) pair (the block sees the weights: tile_sum above
    # was a barrier), then a lane a row over its chunks, in order
    n_steps = se.ustar.shape[0]
    n_chunks = chunk_u.shape[0]
    for t in range(lane, n_chunks * n_steps, nb):
        i = t // n_chunks
        ch = t - i * n_chunks
        part = wp.vec4(0.0)
        k0 = ch * chunk
        for j in range(chunk):
            k = k0 + j
            if k < K:
                part += weights[k] * samples[k, i]
        chunk_u[ch, i] = part
    wp.tile_sum(wp.tile(float(0.0)))  # a barrier (with two warps or more): the block sees the chunks' sums
    for i in range(lane, n_steps, nb):
        acc = wp.vec4(0.0)
        for ch in range(n_chunks):
            acc += chunk_u[ch, i]
        se.usum[i] = acc
    wp.tile_sum(wp.tile(float(0.0)))  # a barrier (with two warps or more): the block sees usum
    finish_rows(lane, nb, ws, ro, se)
    wp.tile_sum(wp.tile(float(0.0)))  # a barrier (with two warps or more): the block sees U*
    finish_lanes(lane, nb, io, mn, ws, ro, se)


@wp.func
def finish_rows(lane: int, nb: int, w_sum: float, ro: Rollouts, se: StepEnd):
    """After the weighted sum (usum stored and the block synchronized): U* and the next nominal,
    row i on lane i mod nb (finalize_values, from usum's rows i and i + 1 and w_sum = sum w)."""
    usum = se.usum
    n = usum.shape[0]
    for i in range(lane, n, nb):
        b_sum = wp.vec4(0.0)
        if i < n - 1:
            b_sum = usum[i + 1]
        finalize_values(i, usum[i], b_sum, w_sum, ro.c, se.shift, se.ustar, ro.nominal)


@wp.func
def finish_lanes(lane: int, nb: int, io: HostIo, min_cost: float, w_sum: float, ro: Rollouts, se: StepEnd):
    """After U* (stored and the block synchronized), side by side: the optimal sequence's
    rollout (optimal_rollout) on lane min(32, nb - 1), a warp of its own when the block has two;
    on lane 0 J_min and sum w stored, the output from u*_0 and its first step (first_step_out),
    the command (command()) and the seed's advance. With one lane (the CPU) lane 0 does both, in
    that order."""
    if lane == wp.min(32, nb - 1):
        optimal_rollout(ro.x0, se.ustar, ro.sigma_hat, ro.m, se.states)
    if lane == 0:
        se.min_cost[0] = min_cost
        se.wsum[0] = w_sum
        first_step_out(ro.x0, se.ustar[0], ro.sigma_hat, min_cost, ro.m, se.out)
        command(io, se.out)
        if io.signal_done != 0:  # out64 is complete (MPPIEngine's early_output waits for it)
            system_fence()
            io.done[0] = io.inputs[io.ticket_at]
        advance_seed(ro.seed)


# --- the step's end for a large K on CUDA: three launches of several blocks, then one ----------
# (post_kernel's one block is slower there: a lane would take K / 256 samples one after another)


@wp.kernel
def partials_kernel(ro: Rollouts, se: StepEnd, part_min: wp.array(dtype=float), part_sum: wp.array(dtype=float)):
    """Stage 1 of 3 (launch_tiled, B blocks): Eq. (12)-(13) for sample k = block * lanes + lane
    (sample_stats), and each block's min and sum of J_total (tile reductions)."""
    blk, lane = wp.tid()
    k = blk * wp.block_dim() + lane
    t_min = float(3.4e38)
    t_sum = float(0.0)
    if k < se.total.shape[0]:
        t = sample_stats(k, ro.costs, ro.L, se.gamma, se.mean, se.var, se.total)
        t_min = t
        t_sum = t
    mn = wp.tile_min(wp.tile(t_min))[0]
    ts = wp.tile_sum(wp.tile(t_sum))[0]
    if lane == 0:
        part_min[blk] = mn
        part_sum[blk] = ts


@wp.kernel
def block_weights_kernel(
    ro: Rollouts, se: StepEnd, part_min: wp.array(dtype=float), part_sum: wp.array(dtype=float),
    part_w: wp.array(dtype=float), part_u: wp.array2d(dtype=wp.vec4),
):  # fmt: skip
    """Stage 2 of 3 (launch_tiled, B blocks): every block reduces the B partials to J_min and
    sum J (the same values in every block) and the cost scale (cost_scale: the robust scale's
    quantile over all K samples' J-bar, which stage 1 stored, in every block; block 0 stores it),
    then Eq. (6)'s weight of its samples (eq6_weight), the block's sum of the weights and of
    w_k U^k_i for each step i (tile reductions)."""
    blk, lane = wp.tid()
    nb = wp.block_dim()
    samples = ro.samples
    K = se.total.shape[0]
    lmin = float(3.4e38)
    lsum = float(0.0)
    for j in range(lane, part_min.shape[0], nb):
        lmin = wp.min(lmin, part_min[j])
        lsum += part_sum[j]
    mn = wp.tile_min(wp.tile(lmin))[0]
    ts = wp.tile_sum(wp.tile(lsum))[0]
    scale = cost_scale(lane, nb, se, ts, mn, K)  # every block the same (robust: each over all K)
    if blk == 0 and lane == 0:
        se.scale[0] = scale
    k = blk * nb + lane
    w = float(0.0)
    if k < K:
        w = eq6_weight(se.total[k], mn, se.lam, se.spread_tau, scale, se.use_spread)
        se.weights[k] = w
    ws = wp.tile_sum(wp.tile(w))[0]
    if lane == 0:
        part_w[blk] = ws
    for i in range(samples.shape[1]):
        uw = wp.vec4(0.0)
        if k < K:
            uw = w * samples[k, i]
        u_i = wp.tile_sum(wp.tile(uw, preserve_type=True))[0]
        if lane == 0:
            part_u[blk, i] = u_i


@wp.kernel
def combine_kernel(
    ro: Rollouts, se: StepEnd, io: HostIo, observe_lane: int, part_min: wp.array(dtype=float),
    part_w: wp.array(dtype=float), part_u: wp.array2d(dtype=wp.vec4),
):  # fmt: skip
    """Stage 3 of 3 (launch_tiled, one block): J_min, sum w and sum w U_i from the B blocks'
    partials, U* and the next nominal a row a lane (finalize_values), then post_kernel's end
    (finish_lanes); lane observe_lane (none when negative) first runs the observer, as in
    post_kernel."""
    _blk, lane = wp.tid()
    nb = wp.block_dim()
    if lane == observe_lane:
        observe(io, ro.sigma_hat)
    n_parts = part_min.shape[0]
    n_steps = se.ustar.shape[0]
    # every lane reduces the B = ceil(K / 256) partials itself, in order, without tile reductions
    # (B = 20 for K = 5000; a large K would want a tile reduction here again)
    mn = float(3.4e38)
    ws = float(0.0)
    for j in range(n_parts):
        mn = wp.min(mn, part_min[j])
        ws += part_w[j]
    for i in range(lane, n_steps, nb):  # row i on lane i mod nb: its sum and the next row's
        a_sum = wp.vec4(0.0)
        b_sum = wp.vec4(0.0)
        for j in range(n_parts):
            a_sum += part_u[j, i]
            if i < n_steps - 1:
                b_sum += part_u[j, i + 1]
        se.usum[i] = a_sum
        finalize_values(i, a_sum, b_sum, ws, ro.c, se.shift, se.ustar, ro.nominal)
    wp.tile_sum(wp.tile(float(0.0)))  # a barrier (with two warps or more): the block sees U*
    finish_lanes(lane, nb, io, mn, ws, ro, se)
