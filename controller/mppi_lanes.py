"""The CPU's rollouts and samples, LANES at a time. rollout_lanes_kernel composes the rollout of
mppi_kernels (its model step, step_model, the nested rollouts' model uncertainty, model_input,
and its stage cost, stage_cost: what rollout_step and rollout_step_at compose for a thread a
rollout) over LANES rollouts at once, every state component a
mppi_kernels.VL (a LANES-vector, structure of arrays), so that the compiler puts the lanes in one
vector register; sample_lanes_kernel does sample_kernel's sampling over LANES samples. Both give,
bit for bit, what the kernels of a thread a rollout or a sample (rollout_kernel, sample_kernel)
give on the CPU (tests/unit/test_mppi_lanes.py): the model step and the stage cost are one text
for a float and for a VL, and each lane runs its sample's own random chain through the same math
calls. The CUDA step keeps rollout_kernel and sample_kernel (a thread a rollout, a thread a
sample).

A module of its own because it is compiled without the cap that Warp's default CPU flags put on
LLVM's SLP vectorizer (-mllvm=-slp-recursion-max-depth=4, which keeps the 8-wide expressions
scalar), and with a higher inline threshold (100000 for Warp's 9000), so that the kernels' bodies
(rollout_lanes, sample_lanes: @wp.funcs that the batch's kernels, controller/mppi_batch.py, call
too) are inlined into them as when they were the kernels' own text: without it the CPU step of
sa_mppi took about 20% longer (0.68-0.75 ms against 0.57-0.59 median, mppi 8.45-8.53 against
8.03-8.11; with it 0.545-0.550 against 0.532-0.541 and 7.93-7.98 against 7.81-7.98, interleaved
runs on the shared 2-CPU VM, a throwaway script); the scalar kernels of mppi_kernels keep the
default. Both were timed once with throwaway
scripts (the kernel alone, one core), not with a bench command: `sampi bench controllers` gives
the step.

Shapes: mppi_kernels.Rollouts.
"""

from __future__ import annotations

import warp as wp

from controller.mppi_kernels import LANES, NL, VL, Rollouts, model_input, reference_at, stage_cost, step_model

VI = wp.types.vector(length=LANES, dtype=int)
VU = wp.types.vector(length=LANES, dtype=wp.uint32)

# Warp's default CPU flags without the SLP vectorizer's depth cap (Warp 1.19's default:
# "-march=native -mllvm=-inline-threshold=9000 -mllvm=-inline-cold-callsite-threshold=3000
# -mllvm=-slp-recursion-max-depth=4")
CPU_FLAGS = " ".join(
    f for f in (wp.config.cpu_compiler_flags or "-march=native").split() if "slp-recursion" not in f
    and "inline-threshold" not in f
) + " -mllvm=-inline-threshold=100000"
wp.set_module_options({"enable_backward": False, "cpu_compiler_flags": CPU_FLAGS})


@wp.func
def state_lanes(x0: wp.array(dtype=float)):
    """x0 (nx,) in every lane: its 13 components as VLs, in the layout's order."""
    o = VL(1.0)
    return (
        x0[0] * o, x0[1] * o, x0[2] * o, x0[3] * o, x0[4] * o, x0[5] * o, x0[6] * o, x0[7] * o, x0[8] * o, x0[9] * o,
        x0[10] * o, x0[11] * o, x0[12] * o,
    )  # fmt: skip


@wp.func
def input_lanes(samples: wp.array2d(dtype=wp.vec4), kk: VI, i: int):
    """Step i of the lanes' samples kk (a gather): the input's four components as VLs."""
    uf = VL()
    u1 = VL()
    u2 = VL()
    u3 = VL()
    for j in range(NL):
        u = samples[kk[j], i]
        uf[j] = u[0]
        u1[j] = u[1]
        u2[j] = u[2]
        u3[j] = u[3]
    return uf, u1, u2, u3


@wp.func
def disturbance_lanes(
    sigma_hat: wp.array(dtype=float), at: int, w: wp.array2d(dtype=wp.vec3), ll: VI, i: int, noise_on: int
):
    """The lanes' body force (at = 0, w = w_f) or torque (at = 3, w = w_t) at step i:
    sigma_hat[at:at + 3] + w^l_i of each lane's disturbance row ll (a gather; no w without
    noise_on), its three components as VLs."""
    x = VL()
    y = VL()
    z = VL()
    for j in range(NL):
        d = wp.vec3(0.0)
        if noise_on != 0:
            d = w[ll[j], i]
        x[j] = sigma_hat[at] + d[0]
        y[j] = sigma_hat[at + 1] + d[1]
        z[j] = sigma_hat[at + 2] + d[2]
    return x, y, z


@wp.func
def uncertainty_lanes(w_k: wp.array2d(dtype=wp.vec3), w_r: wp.array2d(dtype=wp.vec3), ll: VI, i: int):
    """The lanes' model uncertainty at step i (a gather of rows ll of w_k, w_r): the thrust gain,
    the inverse-mass factor, the delay fraction and the rate disturbance (3), as VLs."""
    gain = VL()
    imf = VL()
    delay = VL()
    rx = VL()
    ry = VL()
    rz = VL()
    for j in range(NL):
        k = w_k[ll[j], i]
        r = w_r[ll[j], i]
        gain[j] = k[0]
        imf[j] = k[1]
        delay[j] = k[2]
        rx[j] = r[0]
        ry[j] = r[1]
        rz[j] = r[2]
    return gain, imf, delay, rx, ry, rz


@wp.kernel
def rollout_lanes_kernel(ro: Rollouts, offset: int, end: int):
    """rollout_kernel's costs J^{k,l} of rollouts offset + LANES tid ... + LANES - 1 (those below
    `end`; the lanes past it repeat the last rollout and store nothing), integrated together:
    lane j is rollout r = offset + LANES tid + j, sample k = r // L, disturbance row l = r % L
    (w^l, and with the model uncertainty on w_k, w_r of row l)."""
    rollout_lanes(ro, offset + NL * wp.tid(), end)


@wp.kernel
def rollout_lanes_batch_kernel(ros: wp.array(dtype=Rollouts), alive: wp.array(dtype=wp.int32), end: int):
    """rollout_lanes_kernel of B vehicles (dim (B, ceil(end / LANES))), all `end` = K L rollouts
    of vehicle b over its own buffers."""
    b, t = wp.tid()
    if alive[b] != 0:
        rollout_lanes(ros[b], NL * t, end)


@wp.func
def rollout_lanes(ro: Rollouts, r0: int, end: int):
    """The costs of rollouts r0 ... r0 + LANES - 1 (those below `end`) of rollout_lanes_kernel."""
    L = ro.L
    m = ro.m
    kk = VI()
    ll = VI()
    for j in range(NL):
        r = wp.min(r0 + j, end - 1)
        kk[j] = r // L
        ll[j] = r - kk[j] * L
    px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = state_lanes(ro.x0)
    h = m.dt / float(m.substeps)
    n_steps = ro.samples.shape[1]
    smp = ro.smp
    inv_mass0 = VL(m.inv_mass)
    # the sample's input at the step before (mppi_kernels.first_prev_input at the first step)
    pu = wp.vec4(0.0)
    if smp.unc_on != 0:
        pu = ro.u_before[0]
    pf = VL(pu[0])
    p1 = VL(pu[1])
    p2 = VL(pu[2])
    p3 = VL(pu[3])
    total = VL()
    for i in range(n_steps):
        uf, u1, u2, u3 = input_lanes(ro.samples, kk, i)
        dfx, dfy, dfz = disturbance_lanes(ro.sigma_hat, 0, ro.w_f, ll, i, smp.noise_on)
        dtx, dty, dtz = disturbance_lanes(ro.sigma_hat, 3, ro.w_t, ll, i, smp.noise_on)
        af = uf
        a1 = u1
        a2 = u2
        a3 = u3
        inv_mass = inv_mass0
        if smp.unc_on != 0:  # mppi_kernels.rollout_step_at's model uncertainty (applied_input)
            gain, imf, delay, rx, ry, rz = uncertainty_lanes(ro.w_k, ro.w_r, ll, i)
            af, a1, a2, a3 = model_input(uf, u1, u2, u3, pf, p1, p2, p3, gain, delay, rx, ry, rz, smp.lo, smp.hi)
            inv_mass = m.inv_mass * imf
        # mppi_kernels.rollout_step's parts, composed here: called as one function it made this
        # kernel 8-11% slower, its substep loop alone in a function 2-6% (timed once, in-process
        # against the kernel before, with a throwaway script)
        for _s in range(m.substeps):
            px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = step_model(
                px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, af, a1, a2, a3, dfx, dfy, dfz, dtx, dty, dtz,
                inv_mass, h, m,
            )  # fmt: skip
        p_r, v_r, q_r, w_r = reference_at(ro.ref, i + 1, m)
        total = total + stage_cost(
            px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, uf, u1, u2, u3, p_r, v_r, q_r, w_r, i == n_steps - 1,
            ro.c,
        )  # fmt: skip
        pf = uf
        p1 = u1
        p2 = u2
        p3 = u3
    for j in range(NL):
        if r0 + j < end:
            ro.costs[r0 + j] = total[j]


@wp.func
def box_muller_lanes(ua: VL, va: VL, ub: VL, vb: VL):
    """mppi_kernels.box_muller of LANES pairs of uniforms, twice (ua, va and ub, vb): four
    LANES-vectors of standard normals, each lane through the same calls."""
    ra = VL()
    rb = VL()
    for j in range(NL):
        ra[j] = wp.sqrt(-2.0 * wp.log(wp.max(ua[j], 1.0e-12)))
        rb[j] = wp.sqrt(-2.0 * wp.log(wp.max(ub[j], 1.0e-12)))
    ta = 6.283185307179586 * va
    tb = 6.283185307179586 * vb
    n0 = VL()
    n1 = VL()
    n2 = VL()
    n3 = VL()
    for j in range(NL):
        n0[j] = ra[j] * wp.cos(ta[j])
        n1[j] = ra[j] * wp.sin(ta[j])
        n2[j] = rb[j] * wp.cos(tb[j])
        n3[j] = rb[j] * wp.sin(tb[j])
    return n0, n1, n2, n3


@wp.func
def mean_lanes(guided: VI, i: int, nominal: wp.array(dtype=wp.vec4), aux: wp.array(dtype=wp.vec4)):
    """mppi_kernels.sample_mean of the lanes at step i (U_aux's row where guided, else the
    nominal's): its four components as VLs."""
    b0 = VL()
    b1 = VL()
    b2 = VL()
    b3 = VL()
    for j in range(NL):
        base = nominal[i]
        if guided[j] != 0:
            base = aux[i]
        b0[j] = base[0]
        b1[j] = base[1]
        b2[j] = base[2]
        b3[j] = base[3]
    return b0, b1, b2, b3


@wp.kernel
def sample_lanes_kernel(ro: Rollouts, offset: int, end: int):
    """mppi_kernels.sample_kernel's samples of k = offset + LANES tid ... + LANES - 1 (those below
    `end`), bit for bit: lane j draws sample k's random sequence (its own PCG state, the same
    uniforms in the same order, the same log, sqrt, cos and sin on each), so the LANES independent
    random chains overlap instead of waiting on each other; the AR(1) filter, Sigma_u and the clamp
    are sample_kernel's operations on LANES-vectors. Lanes past `end` repeat the last sample and
    store nothing; k = 0 and 1 (no noise) draw and discard."""
    sample_lanes(ro, offset + NL * wp.tid(), end)


@wp.kernel
def sample_lanes_batch_kernel(ros: wp.array(dtype=Rollouts), alive: wp.array(dtype=wp.int32), end: int):
    """sample_lanes_kernel of B vehicles (dim (B, ceil(end / LANES))), all `end` = K samples of
    vehicle b over its own buffers."""
    b, t = wp.tid()
    if alive[b] != 0:
        sample_lanes(ros[b], NL * t, end)


@wp.func
def sample_lanes(ro: Rollouts, k0: int, end: int):
    """Samples k0 ... k0 + LANES - 1 (those below `end`) of sample_lanes_kernel."""
    samples = ro.samples
    smp = ro.smp
    n_steps = samples.shape[1]
    st = VU()
    guided = VI()
    noisy = VL()
    on = ro.use_aux[0] != 0.0
    for j in range(NL):
        k = wp.min(k0 + j, end - 1)
        st[j] = wp.rand_init(ro.seed[0], ro.L * n_steps + k)
        guided[j] = wp.where(on and k % 2 == 0, 1, 0)
        noisy[j] = wp.where(k >= 2, 1.0, 0.0)
    c1 = wp.sqrt(1.0 - smp.corr * smp.corr)
    e0 = VL()
    e1 = VL()
    e2 = VL()
    e3 = VL()
    for i in range(n_steps):
        ua = VL()
        va = VL()
        ub = VL()
        vb = VL()
        for j in range(NL):  # the integer chains alone: the compiler puts the lanes in vectors
            rng = st[j]
            ua[j] = wp.randf(rng)
            va[j] = wp.randf(rng)
            ub[j] = wp.randf(rng)
            vb[j] = wp.randf(rng)
            st[j] = rng
        n0, n1, n2, n3 = box_muller_lanes(ua, va, ub, vb)
        b0, b1, b2, b3 = mean_lanes(guided, i, ro.nominal, ro.aux)
        if i == 0:
            e0 = n0
            e1 = n1
            e2 = n2
            e3 = n3
        else:
            e0 = smp.corr * e0 + c1 * n0
            e1 = smp.corr * e1 + c1 * n1
            e2 = smp.corr * e2 + c1 * n2
            e3 = smp.corr * e3 + c1 * n3
        u0 = b0 + smp.sigma[0] * e0
        u1 = b1 + smp.sigma[1] * e1
        u2 = b2 + smp.sigma[2] * e2
        u3 = b3 + smp.sigma[3] * e3
        for j in range(NL):
            if k0 + j < end:
                u = wp.vec4(b0[j], b1[j], b2[j], b3[j])
                if noisy[j] != 0.0:
                    u = wp.vec4(u0[j], u1[j], u2[j], u3[j])
                samples[k0 + j, i] = wp.max(wp.min(u, smp.hi), smp.lo)
