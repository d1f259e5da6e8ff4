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

Random numbers: a per-thread PCG stream from wp.rand_init(seed[0], offset). seed[0] lives on the
device and advances once per step (advance_seed), so a captured CUDA graph draws new samples
every replay. The disturbances w^l (L, N) are drawn once per step (disturbance_kernel) and shared
by every sample k (common random numbers: S^k then compares sequences under the same
disturbances); sample noise uses offsets past them.
"""

from __future__ import annotations

import os
import sys
import tempfile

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
    q_pos: wp.vec3
    q_vel: wp.vec3
    q_att: float
    q_rate: wp.vec3
    r: wp.vec4  # on u - u_ref
    terminal: float  # P = terminal * Q on the last state
    u_ref: wp.vec4  # hover input


@wp.struct
class Sampling:
    sigma: wp.vec4  # std of the input noise (Sigma_u diagonal, as std)
    lo: wp.vec4
    hi: wp.vec4
    w_std_f: wp.vec3  # std of the body force disturbance w (fx, fy, fz), N
    w_std_t: wp.vec3  # std of the body torque disturbance w, N m
    noise_on: int  # 1: draw w^l in the rollouts (L > 1)
    corr: float  # AR(1) correlation of the input noise along the horizon


@wp.func
def step_model(
    p: wp.vec3, v: wp.vec3, q: wp.quat, w: wp.vec3, u: wp.vec4, df: wp.vec3, dtau: wp.vec3, h: float, m: Model
):
    """One step of Eq. (8) with drag, the input u = [f_T, omega_cmd] passing through the rate loop
    tau_B = J K_w (omega_cmd - omega_B). omega is integrated exactly for the step (a linear ODE
    once the gyroscopic and disturbance terms are frozen), q by a step with the mean omega,
    renormalized, then v with the thrust rotated by the mid-step attitude, and p by the
    trapezoid rule. q is Warp's (x, y, z, w) quaternion."""
    jw = wp.cw_mul(m.inertia, w)
    w_cmd = wp.vec3(u[1], u[2], u[3])
    # omega' = K (omega_cmd - omega) + J^-1 (dtau - omega x J omega) = K (omega_ss - omega)
    w_ss = w_cmd + wp.cw_mul(m.inv_inertia_gain, dtau - wp.cross(w, jw))
    w_new = w_ss + wp.cw_mul(w - w_ss, m.rate_decay)
    hw = (0.25 * h) * (w + w_new)
    q_new = wp.normalize(q + q * wp.quat(hw[0], hw[1], hw[2], 0.0))
    q_mid = wp.normalize(q + q_new)  # the attitude at mid-step carries the thrust
    f_b = wp.vec3(0.0, 0.0, u[0]) + df
    drag_w = wp.vec3(0.0)
    if m.drag_isotropic != 0:  # R D R^T v = d v: no second rotation (24% of the CPU step)
        drag_w = m.drag[0] * v
    else:
        f_b = f_b - wp.cw_mul(m.drag, wp.quat_rotate_inv(q_mid, v))
    a = (wp.quat_rotate(q_mid, f_b) - drag_w) * m.inv_mass - wp.vec3(0.0, 0.0, m.gravity)
    v_new = v + h * a
    p_new = p + (0.5 * h) * (v + v_new)
    return p_new, v_new, q_new, w_new


@wp.func
def state_cost(p: wp.vec3, v: wp.vec3, q: wp.quat, w: wp.vec3, ref: wp.array2d(dtype=float), row: int, c: Cost):
    ep = p - wp.vec3(ref[row, 0], ref[row, 1], ref[row, 2])
    ev = v - wp.vec3(ref[row, 3], ref[row, 4], ref[row, 5])
    qr = wp.quat(ref[row, 7], ref[row, 8], ref[row, 9], ref[row, 6])
    d = wp.dot(q, qr)
    ew = w - wp.vec3(ref[row, 10], ref[row, 11], ref[row, 12])
    return (
        wp.dot(wp.cw_mul(c.q_pos, ep), ep)
        + wp.dot(wp.cw_mul(c.q_vel, ev), ev)
        + c.q_att * (1.0 - d * d)
        + wp.dot(wp.cw_mul(c.q_rate, ew), ew)
    )


@wp.func
def input_cost(u: wp.vec4, c: Cost):
    du = u - c.u_ref
    return wp.dot(wp.cw_mul(c.r, du), du)


@wp.func
def load_state(x0: wp.array(dtype=float)):
    p = wp.vec3(x0[0], x0[1], x0[2])
    v = wp.vec3(x0[3], x0[4], x0[5])
    q = wp.quat(x0[7], x0[8], x0[9], x0[6])
    w = wp.vec3(x0[10], x0[11], x0[12])
    return p, v, q, w


@wp.func
def box_muller(u1: float, u2: float):
    """Two independent standard normals from two uniforms in [0, 1). (Random states are only
    advanced by Warp's built-ins called in the kernel itself: a wp.func gets a copy.)"""
    r = wp.sqrt(-2.0 * wp.log(wp.max(u1, 1.0e-12)))
    t = 6.283185307179586 * u2
    return wp.vec2(r * wp.cos(t), r * wp.sin(t))


@wp.kernel
def disturbance_kernel(
    seed: wp.array(dtype=int), smp: Sampling, w_f: wp.array2d(dtype=wp.vec3), w_t: wp.array2d(dtype=wp.vec3)
):
    """w^l_i (L, N): the residual disturbance of rollout l at step i (Eq. 10), drawn once per step
    and shared by every sample k."""
    l, i = wp.tid()
    rng = wp.rand_init(seed[0], l * w_f.shape[1] + i)
    a = box_muller(wp.randf(rng), wp.randf(rng))
    b = box_muller(wp.randf(rng), wp.randf(rng))
    c = box_muller(wp.randf(rng), wp.randf(rng))
    w_f[l, i] = wp.cw_mul(smp.w_std_f, wp.vec3(a[0], a[1], b[0]))
    w_t[l, i] = wp.cw_mul(smp.w_std_t, wp.vec3(b[1], c[0], c[1]))


@wp.kernel
def reference_kernel(ref_pva: wp.array2d(dtype=float), gravity: float, ref: wp.array2d(dtype=float)):
    """ref (N+1, 13) from ref_pva (N+1, 10) = [p, v, a, yaw]: position, velocity, the flatness
    attitude (body z along a + g e3, heading yaw; harness.core.rotations.attitude_from_acc) and zero
    rates. Done on the device, in the graph, instead of in numpy on the host."""
    i = wp.tid()
    f = wp.vec3(ref_pva[i, 6], ref_pva[i, 7], ref_pva[i, 8] + gravity)
    z = wp.vec3(0.0, 0.0, 1.0)
    if wp.length(f) > 1.0e-6:
        z = wp.normalize(f)
    yaw = ref_pva[i, 9]
    x_c = wp.vec3(wp.cos(yaw), wp.sin(yaw), 0.0)
    y = wp.cross(z, x_c)
    if wp.length(y) > 1.0e-6:
        y = wp.normalize(y)
    else:
        y = wp.vec3(-wp.sin(yaw), wp.cos(yaw), 0.0)
    x = wp.cross(y, z)
    q = wp.quat_from_matrix(wp.matrix_from_cols(x, y, z))
    for j in range(6):
        ref[i, j] = ref_pva[i, j]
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


@wp.kernel
def sample_kernel(
    nominal: wp.array(dtype=wp.vec4),
    aux: wp.array(dtype=wp.vec4),
    use_aux: wp.array(dtype=float),
    seed: wp.array(dtype=int),
    smp: Sampling,
    L: int,
    samples: wp.array2d(dtype=wp.vec4),
):
    """samples[k, i] (K, N): Eq. (5) and (9). Even k around U_aux when use_aux[0], odd k (or all,
    without guidance) around the nominal. k = 0 and k = 1 carry no noise (the nominal and U_aux).
    The noise is N(0, Sigma_u) at every step, correlated along the horizon by an AR(1) filter
    eps_i = rho eps_{i-1} + sqrt(1 - rho^2) n_i (rho = smp.corr; 0 gives white noise)."""
    k = wp.tid()
    n_steps = samples.shape[1]
    guided = use_aux[0] != 0.0 and k % 2 == 0
    rng = wp.rand_init(seed[0], L * n_steps + k)
    rho = smp.corr
    c = wp.sqrt(1.0 - rho * rho)
    eps = wp.vec4(0.0)
    for i in range(n_steps):
        base = nominal[i]
        if guided:
            base = aux[i]
        u = base
        if k >= 2:
            a = box_muller(wp.randf(rng), wp.randf(rng))
            b = box_muller(wp.randf(rng), wp.randf(rng))
            n = wp.vec4(a[0], a[1], b[0], b[1])
            if i == 0:
                eps = n
            else:
                eps = rho * eps + c * n
            u = base + wp.cw_mul(smp.sigma, eps)
        samples[k, i] = wp.max(wp.min(u, smp.hi), smp.lo)


@wp.kernel
def rollout_kernel(
    x0: wp.array(dtype=float),
    ref: wp.array2d(dtype=float),
    samples: wp.array2d(dtype=wp.vec4),
    sigma_hat: wp.array(dtype=float),
    w_f: wp.array2d(dtype=wp.vec3),
    w_t: wp.array2d(dtype=wp.vec3),
    m: Model,
    c: Cost,
    smp: Sampling,
    L: int,
    offset: int,
    costs: wp.array(dtype=float),
):
    """costs[k * L + l] (K*L,): J^{k,l} of Eq. (11) for the rollout of Eq. (10), x_t^{k,l} = x_t,
    disturbance sigma_hat + w^l_i. Thread ids start at `offset` (the CPU splits the launch)."""
    tid = wp.tid() + offset
    k = tid // L
    l = tid - k * L
    p, v, q, w = load_state(x0)
    df_hat = wp.vec3(sigma_hat[0], sigma_hat[1], sigma_hat[2])
    dt_hat = wp.vec3(sigma_hat[3], sigma_hat[4], sigma_hat[5])
    h = m.dt / float(m.substeps)
    n_steps = samples.shape[1]
    total = float(0.0)
    for i in range(n_steps):
        u = samples[k, i]
        df = df_hat
        dtau = dt_hat
        if smp.noise_on != 0:
            df = df + w_f[l, i]
            dtau = dtau + w_t[l, i]
        for _s in range(m.substeps):
            p, v, q, w = step_model(p, v, q, w, u, df, dtau, h, m)
        sc = state_cost(p, v, q, w, ref, i + 1, c)
        if i == n_steps - 1:
            sc = sc * (1.0 + c.terminal)
        total += sc + input_cost(u, c)
    costs[tid] = total


@wp.kernel
def stats_kernel(
    costs: wp.array(dtype=float),
    L: int,
    gamma: float,
    mean: wp.array(dtype=float),
    var: wp.array(dtype=float),
    total: wp.array(dtype=float),
):
    """Eq. (12) and (13): mean, unbiased variance (0 when L = 1) and J_total = mean + gamma var."""
    k = wp.tid()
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
    t = mu + gamma * v
    if not wp.isfinite(t):
        t = 3.0e38
    total[k] = t


@wp.kernel
def reset_kernel(min_cost: wp.array(dtype=float), wsum: wp.array(dtype=float), usum: wp.array(dtype=wp.vec4)):
    i = wp.tid()
    usum[i] = wp.vec4(0.0)
    if i == 0:
        min_cost[0] = 3.4e38
        wsum[0] = 0.0


@wp.kernel
def min_kernel(total: wp.array(dtype=float), min_cost: wp.array(dtype=float)):
    k = wp.tid()
    wp.atomic_min(min_cost, 0, total[k])


@wp.kernel
def weights_kernel(
    total: wp.array(dtype=float),
    min_cost: wp.array(dtype=float),
    lam: float,
    weights: wp.array(dtype=float),
    wsum: wp.array(dtype=float),
):
    """Unnormalized Eq. (6) with the minimum subtracted: exp(-(J - J_min) / lambda) in (0, 1]."""
    k = wp.tid()
    w = wp.exp(-(total[k] - min_cost[0]) / lam)
    weights[k] = w
    wp.atomic_add(wsum, 0, w)


@wp.kernel
def weighted_sum_kernel(
    weights: wp.array(dtype=float), samples: wp.array2d(dtype=wp.vec4), chunk: int, usum: wp.array(dtype=wp.vec4)
):
    """usum[i] += sum over a chunk of k of w_k U^k_i (chunks keep atomics few)."""
    c, i = wp.tid()
    n_samples = samples.shape[0]
    acc = wp.vec4(0.0)
    k0 = c * chunk
    for j in range(chunk):
        k = k0 + j
        if k < n_samples:
            acc += weights[k] * samples[k, i]
    wp.atomic_add(usum, i, acc)


@wp.kernel
def finalize_kernel(
    wsum: wp.array(dtype=float),
    usum: wp.array(dtype=wp.vec4),
    c: Cost,
    shift: float,
    ustar: wp.array(dtype=wp.vec4),
    nominal: wp.array(dtype=wp.vec4),
):
    """Eq. (7): U* = sum_k w_k U^k / sum_k w_k, and the nominal for the next step: U* shifted by
    `shift` horizon steps (control period / step length; 1 gives the paper's
    {u*_1, ..., u*_{N-1}, u_ref}), interpolating linearly, with u_ref past the end."""
    i = wp.tid()
    n = ustar.shape[0]
    inv = 1.0 / wsum[0]
    ustar[i] = usum[i] * inv
    a = usum[i] * inv
    b = c.u_ref
    if i < n - 1:
        b = usum[i + 1] * inv
    nominal[i] = a + shift * (b - a)


@wp.kernel
def normalize_weights_kernel(wsum: wp.array(dtype=float), weights: wp.array(dtype=float)):
    k = wp.tid()
    weights[k] = weights[k] / wsum[0]


@wp.kernel
def nominal_rollout_kernel(
    x0: wp.array(dtype=float),
    ustar: wp.array(dtype=wp.vec4),
    sigma_hat: wp.array(dtype=float),
    min_cost: wp.array(dtype=float),
    m: Model,
    out: wp.array(dtype=float),
    states: wp.array2d(dtype=float),
):
    """The optimal sequence's rollout (no w): states (N+1, 13) and out (8,) =
    [f_T, omega_cmd (3) of u*_0, the predicted omega at the end of step 0 (3), min J_total]."""
    p, v, q, w = load_state(x0)
    df = wp.vec3(sigma_hat[0], sigma_hat[1], sigma_hat[2])
    dtau = wp.vec3(sigma_hat[3], sigma_hat[4], sigma_hat[5])
    h = m.dt / float(m.substeps)
    n_steps = ustar.shape[0]
    for j in range(13):
        states[0, j] = x0[j]
    for i in range(n_steps):
        for _s in range(m.substeps):
            p, v, q, w = step_model(p, v, q, w, ustar[i], df, dtau, h, m)
        store_state(states, i + 1, p, v, q, w)
    u0 = ustar[0]
    for j in range(4):
        out[j] = u0[j]
    out[4] = states[1, 10]
    out[5] = states[1, 11]
    out[6] = states[1, 12]
    out[7] = min_cost[0]


@wp.kernel
def advance_seed_kernel(seed: wp.array(dtype=int)):
    seed[0] = seed[0] + 1
