"""The CPU's rollouts and samples, LANES at a time: rollout_kernel's model and cost
(mppi_kernels.step_model, state_cost, input_cost) written over LANES rollouts at once, every state
component a LANES-vector (structure of arrays), so that the compiler puts the lanes in one vector
register; and sample_kernel's sampling over LANES samples (sample_lanes_kernel), bit for bit.

A module of its own because it is compiled without the cap that Warp's default CPU flags put on
LLVM's SLP vectorizer (-mllvm=-slp-recursion-max-depth=4, which keeps the 8-wide expressions
scalar); the scalar kernels of mppi_kernels keep the default (without the cap their vec3
arithmetic vectorizes badly and runs slower). Both were timed once with throwaway scripts (the
kernel alone, one core), not with a bench command: `sampi bench controllers` gives the step.

The arithmetic is rollout_kernel's, operation for operation, but the compiler fuses multiplies and
adds differently in the two forms, so the costs agree to float32 rounding (a few 1e-7 relative:
tests/unit/test_mppi_lanes.py), not bit for bit. The samples are: each lane runs its sample's own
random chain through the same math calls. The CUDA step keeps rollout_kernel and sample_kernel (a
thread a rollout, a thread a sample).

Shapes: samples (K, N) vec4, ref (N+1, nx), w_f/w_t (L, N) vec3, costs (K*L,).
"""

from __future__ import annotations

import warp as wp

from controller.mppi_kernels import Cost, Model, Sampling

LANES = 8  # one AVX2 register of float32; 16 (AVX-512) was slower here (the same throwaway timing)
VL = wp.types.vector(length=LANES, dtype=float)
VI = wp.types.vector(length=LANES, dtype=int)
VU = wp.types.vector(length=LANES, dtype=wp.uint32)
NL = wp.constant(LANES)

# Warp's default CPU flags without the SLP vectorizer's depth cap (Warp 1.19's default:
# "-march=native -mllvm=-inline-threshold=9000 -mllvm=-inline-cold-callsite-threshold=3000
# -mllvm=-slp-recursion-max-depth=4")
CPU_FLAGS = " ".join(f for f in (wp.config.cpu_compiler_flags or "-march=native").split() if "slp-recursion" not in f)
wp.set_module_options({"enable_backward": False, "cpu_compiler_flags": CPU_FLAGS})


@wp.func
def v_normalize(x: VL, y: VL, z: VL, w: VL):
    """wp.normalize of LANES quaternions: q / |q|, the identity where |q| is not above Warp's
    kEps (0 in Warp 1.19: a zero or NaN quaternion)."""
    n2 = wp.cw_mul(x, x) + wp.cw_mul(y, y) + wp.cw_mul(z, z) + wp.cw_mul(w, w)
    inv = VL()
    ident = VL()
    for j in range(NL):
        length = wp.sqrt(n2[j])
        ok = length > 0.0
        inv[j] = wp.where(ok, 1.0 / length, 0.0)
        ident[j] = wp.where(ok, 0.0, 1.0)
    return wp.cw_mul(x, inv), wp.cw_mul(y, inv), wp.cw_mul(z, inv), wp.cw_mul(w, inv) + ident


@wp.func
def v_rotate(qx: VL, qy: VL, qz: VL, qw: VL, x: VL, y: VL, z: VL):
    """wp.quat_rotate of LANES vectors (its formula, term for term)."""
    c = 2.0 * wp.cw_mul(qw, qw) - VL(1.0)
    d = 2.0 * (wp.cw_mul(qx, x) + wp.cw_mul(qy, y) + wp.cw_mul(qz, z))
    rx = wp.cw_mul(x, c) + wp.cw_mul(qx, d) + 2.0 * wp.cw_mul(wp.cw_mul(qy, z) - wp.cw_mul(qz, y), qw)
    ry = wp.cw_mul(y, c) + wp.cw_mul(qy, d) + 2.0 * wp.cw_mul(wp.cw_mul(qz, x) - wp.cw_mul(qx, z), qw)
    rz = wp.cw_mul(z, c) + wp.cw_mul(qz, d) + 2.0 * wp.cw_mul(wp.cw_mul(qx, y) - wp.cw_mul(qy, x), qw)
    return rx, ry, rz


@wp.func
def v_rotate_inv(qx: VL, qy: VL, qz: VL, qw: VL, x: VL, y: VL, z: VL):
    """wp.quat_rotate_inv of LANES vectors (its formula, term for term)."""
    c = 2.0 * wp.cw_mul(qw, qw) - VL(1.0)
    d = 2.0 * (wp.cw_mul(qx, x) + wp.cw_mul(qy, y) + wp.cw_mul(qz, z))
    rx = wp.cw_mul(x, c) + wp.cw_mul(qx, d) - 2.0 * wp.cw_mul(wp.cw_mul(qy, z) - wp.cw_mul(qz, y), qw)
    ry = wp.cw_mul(y, c) + wp.cw_mul(qy, d) - 2.0 * wp.cw_mul(wp.cw_mul(qz, x) - wp.cw_mul(qx, z), qw)
    rz = wp.cw_mul(z, c) + wp.cw_mul(qz, d) - 2.0 * wp.cw_mul(wp.cw_mul(qx, y) - wp.cw_mul(qy, x), qw)
    return rx, ry, rz


@wp.kernel
def rollout_lanes_kernel(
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
    end: int,
    costs: wp.array(dtype=float),
):
    """rollout_kernel's costs J^{k,l} of rollouts offset + LANES tid ... + LANES - 1 (those below
    `end`; the lanes past it repeat the last rollout and store nothing), integrated together:
    lane j is rollout r = offset + LANES tid + j, sample k = r // L, disturbance row l = r % L."""
    r0 = offset + NL * wp.tid()
    kk = VI()
    ll = VI()
    for j in range(NL):
        r = wp.min(r0 + j, end - 1)
        kk[j] = r // L
        ll[j] = r - kk[j] * L
    one = VL(1.0)
    px = x0[0] * one
    py = x0[1] * one
    pz = x0[2] * one
    vx = x0[3] * one
    vy = x0[4] * one
    vz = x0[5] * one
    qw = x0[6] * one
    qx = x0[7] * one
    qy = x0[8] * one
    qz = x0[9] * one
    wx = x0[10] * one
    wy = x0[11] * one
    wz = x0[12] * one
    h = m.dt / float(m.substeps)
    n_steps = samples.shape[1]
    total = VL()
    for i in range(n_steps):
        # the lanes' inputs and disturbances (gathers)
        uf = VL()
        u1 = VL()
        u2 = VL()
        u3 = VL()
        dfx = VL()
        dfy = VL()
        dfz = VL()
        dtx = VL()
        dty = VL()
        dtz = VL()
        for j in range(NL):
            u = samples[kk[j], i]
            uf[j] = u[0]
            u1[j] = u[1]
            u2[j] = u[2]
            u3[j] = u[3]
            wf = wp.vec3(0.0)
            wt = wp.vec3(0.0)
            if smp.noise_on != 0:
                wf = w_f[ll[j], i]
                wt = w_t[ll[j], i]
            dfx[j] = sigma_hat[0] + wf[0]
            dfy[j] = sigma_hat[1] + wf[1]
            dfz[j] = sigma_hat[2] + wf[2]
            dtx[j] = sigma_hat[3] + wt[0]
            dty[j] = sigma_hat[4] + wt[1]
            dtz[j] = sigma_hat[5] + wt[2]
        for _s in range(m.substeps):
            # step_model: the rate loop's exact step for omega
            jx = m.inertia[0] * wx
            jy = m.inertia[1] * wy
            jz = m.inertia[2] * wz
            sx = u1 + m.inv_inertia_gain[0] * (dtx - (wp.cw_mul(wy, jz) - wp.cw_mul(wz, jy)))
            sy = u2 + m.inv_inertia_gain[1] * (dty - (wp.cw_mul(wz, jx) - wp.cw_mul(wx, jz)))
            sz = u3 + m.inv_inertia_gain[2] * (dtz - (wp.cw_mul(wx, jy) - wp.cw_mul(wy, jx)))
            nwx = sx + m.rate_decay[0] * (wx - sx)
            nwy = sy + m.rate_decay[1] * (wy - sy)
            nwz = sz + m.rate_decay[2] * (wz - sz)
            # q_new = normalize(q + q * (h_w, 0)), h_w = h/4 (omega + omega_new)
            hx = (0.25 * h) * (wx + nwx)
            hy = (0.25 * h) * (wy + nwy)
            hz = (0.25 * h) * (wz + nwz)
            nqx, nqy, nqz, nqw = v_normalize(
                qx + (wp.cw_mul(qw, hx) + wp.cw_mul(qy, hz) - wp.cw_mul(hy, qz)),
                qy + (wp.cw_mul(qw, hy) + wp.cw_mul(qz, hx) - wp.cw_mul(hz, qx)),
                qz + (wp.cw_mul(qw, hz) + wp.cw_mul(qx, hy) - wp.cw_mul(hx, qy)),
                qw - (wp.cw_mul(qx, hx) + wp.cw_mul(qy, hy) + wp.cw_mul(qz, hz)),
            )
            mx, my, mz, mw = v_normalize(qx + nqx, qy + nqy, qz + nqz, qw + nqw)
            fx = dfx
            fy = dfy
            fz = uf + dfz
            drx = VL()
            dry = VL()
            drz = VL()
            if m.drag_isotropic != 0:
                drx = m.drag[0] * vx
                dry = m.drag[0] * vy
                drz = m.drag[0] * vz
            else:
                bx, by, bz = v_rotate_inv(mx, my, mz, mw, vx, vy, vz)
                fx = fx - m.drag[0] * bx
                fy = fy - m.drag[1] * by
                fz = fz - m.drag[2] * bz
            rx, ry, rz = v_rotate(mx, my, mz, mw, fx, fy, fz)
            nvx = vx + h * ((rx - drx) * m.inv_mass)
            nvy = vy + h * ((ry - dry) * m.inv_mass)
            nvz = vz + h * ((rz - drz) * m.inv_mass - m.gravity * one)
            px = px + (0.5 * h) * (vx + nvx)
            py = py + (0.5 * h) * (vy + nvy)
            pz = pz + (0.5 * h) * (vz + nvz)
            vx = nvx
            vy = nvy
            vz = nvz
            qx = nqx
            qy = nqy
            qz = nqz
            qw = nqw
            wx = nwx
            wy = nwy
            wz = nwz
        # state_cost against ref row i + 1, input_cost on u - u_ref (their terms in their order)
        row = i + 1
        ex = px - ref[row, 0] * one
        ey = py - ref[row, 1] * one
        ez = pz - ref[row, 2] * one
        evx = vx - ref[row, 3] * one
        evy = vy - ref[row, 4] * one
        evz = vz - ref[row, 5] * one
        ewx = wx - ref[row, 10] * one
        ewy = wy - ref[row, 11] * one
        ewz = wz - ref[row, 12] * one
        d = (
            wp.cw_mul(qx, ref[row, 7] * one)
            + wp.cw_mul(qy, ref[row, 8] * one)
            + wp.cw_mul(qz, ref[row, 9] * one)
            + wp.cw_mul(qw, ref[row, 6] * one)
        )
        sc = (
            c.q_pos[0] * wp.cw_mul(ex, ex) + c.q_pos[1] * wp.cw_mul(ey, ey) + c.q_pos[2] * wp.cw_mul(ez, ez)
            + c.q_vel[0] * wp.cw_mul(evx, evx) + c.q_vel[1] * wp.cw_mul(evy, evy) + c.q_vel[2] * wp.cw_mul(evz, evz)
            + c.q_att * (one - wp.cw_mul(d, d))
            + c.q_rate[0] * wp.cw_mul(ewx, ewx) + c.q_rate[1] * wp.cw_mul(ewy, ewy) + c.q_rate[2] * wp.cw_mul(ewz, ewz)
        )  # fmt: skip
        if i == n_steps - 1:
            sc = sc * (1.0 + c.terminal)
        e0 = uf - c.u_ref[0] * one
        e1 = u1 - c.u_ref[1] * one
        e2 = u2 - c.u_ref[2] * one
        e3 = u3 - c.u_ref[3] * one
        ic = (
            c.r[0] * wp.cw_mul(e0, e0)
            + c.r[1] * wp.cw_mul(e1, e1)
            + c.r[2] * wp.cw_mul(e2, e2)
            + c.r[3] * wp.cw_mul(e3, e3)
        )
        total = total + (sc + ic)
    for j in range(NL):
        if r0 + j < end:
            costs[r0 + j] = total[j]


@wp.kernel
def sample_lanes_kernel(
    nominal: wp.array(dtype=wp.vec4),
    aux: wp.array(dtype=wp.vec4),
    use_aux: wp.array(dtype=float),
    seed: wp.array(dtype=int),
    smp: Sampling,
    L: int,
    offset: int,
    end: int,
    samples: wp.array2d(dtype=wp.vec4),
):
    """mppi_kernels.sample_kernel's samples of k = offset + LANES tid ... + LANES - 1 (those below
    `end`), bit for bit: lane j draws sample k's random sequence (its own PCG state, the same
    uniforms in the same order, the same log, sqrt, cos and sin on each), so the LANES independent
    random chains overlap instead of waiting on each other; the AR(1) filter, Sigma_u and the clamp
    are sample_kernel's operations on LANES-vectors. Lanes past `end` repeat the last sample and
    store nothing; k = 0 and 1 (no noise) draw and discard."""
    k0 = offset + NL * wp.tid()
    n_steps = samples.shape[1]
    st = VU()
    guided = VI()
    noisy = VL()
    on = use_aux[0] != 0.0
    for j in range(NL):
        k = wp.min(k0 + j, end - 1)
        st[j] = wp.rand_init(seed[0], L * n_steps + k)
        guided[j] = wp.where(on and k % 2 == 0, 1, 0)
        noisy[j] = wp.where(k >= 2, 1.0, 0.0)
    c1 = wp.sqrt(1.0 - smp.corr * smp.corr)
    e0 = VL()
    e1 = VL()
    e2 = VL()
    e3 = VL()
    for i in range(n_steps):
        n0 = VL()
        n1 = VL()
        n2 = VL()
        n3 = VL()
        b0 = VL()
        b1 = VL()
        b2 = VL()
        b3 = VL()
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
        ra = VL()
        rb = VL()
        for j in range(NL):
            ra[j] = wp.sqrt(-2.0 * wp.log(wp.max(ua[j], 1.0e-12)))
            rb[j] = wp.sqrt(-2.0 * wp.log(wp.max(ub[j], 1.0e-12)))
        ta = 6.283185307179586 * va
        tb = 6.283185307179586 * vb
        for j in range(NL):
            n0[j] = ra[j] * wp.cos(ta[j])
            n1[j] = ra[j] * wp.sin(ta[j])
            n2[j] = rb[j] * wp.cos(tb[j])
            n3[j] = rb[j] * wp.sin(tb[j])
        for j in range(NL):
            base = nominal[i]
            if guided[j] != 0:
                base = aux[i]
            b0[j] = base[0]
            b1[j] = base[1]
            b2[j] = base[2]
            b3[j] = base[3]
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
