"""The guidance's NMPC for B vehicles at once, in Warp (issue 27's batch; `nmpc: {solver: warp}`:
controller.nmpc.WarpNMPC, one vehicle).

The problem is controller.nmpc's (paper IV-B: 2.0 s over 20 steps): the same discrete model
(`discrete_model`: the rate loop's body rates exactly, RK4 on position, velocity and attitude,
the quaternion renormalized), the same Gauss-Newton residuals and cost as `GaussNewtonNMPC`
(Q^(1/2) (x_k - ref_k) with the attitude as q_k - s q_ref,k, (1 + terminal) Q on x_N,
R^(1/2) (u_k - u_hover), the constraints' barrier residuals sqrt(weight) relu(v) / margin_m of
x_1..x_N), the same input bounds, and the same algorithm a Gauss-Newton iteration:

1. the rollout of the inputs and each step's Jacobians A_k = dF/dx, B_k = dF/du (Warp's reverse
   mode of the model step, one adjoint launch for the B N 13 rows);
2. the box-constrained QP on the inputs, as `_box_qp` solves it (the unconstrained step
   clipped, then up to 20 rounds of the primal active set: the components at a bound whose
   gradient points out held there, the rest solved again), each equality-constrained QP solved
   by a Riccati recursion on (A_k, B_k) instead of the condensed Hessian (the same minimizer:
   the stages' held inputs are constants of the recursion); with the barrier, its rows past
   their lines at the current states, then those past them at the step's states, linearized
   through the positions (two QPs at most, as `_barrier_step`);
3. backtracking on the true cost of the rollout (alpha = 1, 1/2, 1/4, 1/8; the first no worse
   is taken; none: the iterations stop).

The warm start is the last solution shifted by the time since it (elapsed_s / dt steps,
interpolated), or hover. A thread solves one vehicle; a solve is a fixed sequence of kernel
launches over buffers allocated once (CUDA-graph capturable: nothing per solve comes from the
host). float32 on the device against CasADi's float64 (tests/unit/test_nmpc_warp.py states the
tolerance reached).

Per-vehicle arrays (row b is vehicle b; float32 unless named otherwise), the problem written by
the caller before `solve` and the results read after it:

    x0        (B, 13)        the state solved from (harness.core's layout)
    ref       (B, N+1, 13)   the reference states (controller.nmpc.window_states' rows)
    sigma     (B, 6)         the disturbance estimate sigma_hat (force N, torque N m)
    active    (B,)   int32   1: solve this vehicle (0: its rows are left as they are)
    warm      (B,)   int32   1: warm-start from its last solution (when it has one)
    elapsed_s (B,)           the time since its last solve (s); < 0: one horizon step
    u         (B, N, 4)      the plan [f_T (N), omega_cmd (3, rad/s)] (and the next warm start)
    xs        (B, N+1, 13)   its predicted states
    cost      (B,)           its cost
    ok        (B,)   int32   1: finite (0: u is hover, xs x0, and the next solve starts cold)

BatchGuidance (the end of the module) is sa_mppi's guidance in a batch (controller.mppi_batch):
controller.guidance.SimtimeGuidance's timing on the device (requests at rate_hz, each plan acting
latency_s after its request, none older than max_age_s, a failed solve leaving the plan in use)
around this solver, launched every control tick with only the requesting vehicles active.
"""

# mypy: ignore-errors
# (the kernels' annotations, wp.array(dtype=...), and Warp's scalar types are Warp's type system, not
# Python's: mypy is off here as pyproject.toml has it for mppi_kernels)
from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp

from controller import mppi_kernels as mk  # Warp initialized as the engine does it; Cost and reference_pose
from controller.mppi_engine import tracking_cost
from harness.core import NU, NX, VehicleParams
from harness.core.batch import BatchBuildError

vec13 = wp.types.vector(length=13, dtype=wp.float32)
vec6 = wp.types.vector(length=6, dtype=wp.float32)
mat13 = wp.types.matrix(shape=(13, 13), dtype=wp.float32)
mat13x4 = wp.types.matrix(shape=(13, 4), dtype=wp.float32)
mat4x13 = wp.types.matrix(shape=(4, 13), dtype=wp.float32)

QP_ROUNDS = 20  # _box_qp's iterations
LINE_SEARCH = 4  # alpha = 1, 1/2, 1/4, 1/8
N_LINES = 8  # barrier rows a state: the floor, the tube, the box's six faces


@wp.struct
class Dynamics:
    """One vehicle's model (discrete_model's constants) and input bounds."""

    mass: float
    gravity: float
    inertia: wp.vec3
    drag: wp.vec3
    rate_gain: wp.vec3
    dt: float  # one horizon step, s
    u_lo: wp.vec4
    u_hi: wp.vec4


@wp.struct
class Work:
    """The batch's buffers (built once): the problem and the results (module docstring), and the
    solver's own: the warm start's presence, the iteration's state, the Jacobians' replicated
    inputs and their adjoints, the QP's step, held components and gains, the barrier rows."""

    dyn: wp.array(dtype=Dynamics)
    cost_w: wp.array(dtype=mk.Cost)
    x0: wp.array2d(dtype=float)
    ref: wp.array3d(dtype=float)
    sigma: wp.array2d(dtype=float)
    active: wp.array(dtype=wp.int32)
    warm: wp.array(dtype=wp.int32)
    elapsed_s: wp.array(dtype=float)
    u: wp.array3d(dtype=float)
    xs: wp.array3d(dtype=float)
    cost: wp.array(dtype=float)
    ok: wp.array(dtype=wp.int32)
    have_u: wp.array(dtype=wp.int32)
    go: wp.array(dtype=wp.int32)
    accepted: wp.array(dtype=wp.int32)
    x_rep: wp.array3d(dtype=vec13)
    u_rep: wp.array3d(dtype=wp.vec4)
    adj_x: wp.array3d(dtype=vec13)
    adj_u: wp.array3d(dtype=wp.vec4)
    adj_out: wp.array3d(dtype=float)
    d: wp.array2d(dtype=wp.vec4)
    d_new: wp.array2d(dtype=wp.vec4)
    fixed: wp.array2d(dtype=wp.vec4)
    kff: wp.array2d(dtype=wp.vec4)
    gain: wp.array2d(dtype=mat4x13)
    dx: wp.array2d(dtype=vec13)
    mask: wp.array2d(dtype=wp.int32)
    mask_step: wp.array2d(dtype=wp.int32)
    u_try: wp.array2d(dtype=wp.vec4)
    xs_try: wp.array2d(dtype=vec13)


# --- the model: discrete_model, term for term ------------------------------------------------


@wp.func
def derivative(v: wp.vec3, q: wp.vec4, w: wp.vec3, u: wp.vec4, sig: vec6, d: Dynamics):
    """discrete_model's f: the acceleration and the quaternion's derivative (q as w, x, y, z, not
    necessarily unit: R(q) is the matrix of its components, as in CasADi) under the body rates w."""
    qw = q[0]
    qx = q[1]
    qy = q[2]
    qz = q[3]
    r = wp.mat33(
        1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy),
    )  # fmt: skip
    vb = wp.transpose(r) @ v
    f_b = wp.vec3(sig[0] - d.drag[0] * vb[0], sig[1] - d.drag[1] * vb[1], u[0] + sig[2] - d.drag[2] * vb[2])
    acc = r @ f_b / d.mass - wp.vec3(0.0, 0.0, d.gravity)
    q_dot = 0.5 * wp.vec4(
        -qx * w[0] - qy * w[1] - qz * w[2],
        qw * w[0] + qy * w[2] - qz * w[1],
        qw * w[1] - qx * w[2] + qz * w[0],
        qw * w[2] + qx * w[1] - qy * w[0],
    )
    return acc, q_dot


@wp.func
def model_step(x: vec13, u: wp.vec4, sig: vec6, d: Dynamics):
    """discrete_model's F(x, u, sigma): the state one horizon step on."""
    p = wp.vec3(x[0], x[1], x[2])
    v = wp.vec3(x[3], x[4], x[5])
    q = wp.vec4(x[6], x[7], x[8], x[9])
    w0 = wp.vec3(x[10], x[11], x[12])
    jk = wp.cw_mul(d.inertia, d.rate_gain)
    w_ss = wp.vec3(u[1], u[2], u[3]) + wp.cw_div(
        wp.vec3(sig[3], sig[4], sig[5]) - wp.cross(w0, wp.cw_mul(d.inertia, w0)), jk
    )
    h = d.dt
    half = wp.vec3(
        wp.exp(-0.5 * h * d.rate_gain[0]), wp.exp(-0.5 * h * d.rate_gain[1]), wp.exp(-0.5 * h * d.rate_gain[2])
    )
    full = wp.vec3(wp.exp(-h * d.rate_gain[0]), wp.exp(-h * d.rate_gain[1]), wp.exp(-h * d.rate_gain[2]))
    wm = w_ss + wp.cw_mul(w0 - w_ss, half)
    w1 = w_ss + wp.cw_mul(w0 - w_ss, full)
    a1, dq1 = derivative(v, q, w0, u, sig, d)
    v2 = v + 0.5 * h * a1
    a2, dq2 = derivative(v2, q + 0.5 * h * dq1, wm, u, sig, d)
    v3 = v + 0.5 * h * a2
    a3, dq3 = derivative(v3, q + 0.5 * h * dq2, wm, u, sig, d)
    v4 = v + h * a3
    a4, dq4 = derivative(v4, q + h * dq3, w1, u, sig, d)
    s = h / 6.0
    pn = p + s * (v + 2.0 * v2 + 2.0 * v3 + v4)
    vn = v + s * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    qn = q + s * (dq1 + 2.0 * dq2 + 2.0 * dq3 + dq4)
    qn = qn / wp.sqrt(wp.dot(qn, qn))
    return vec13(pn[0], pn[1], pn[2], vn[0], vn[1], vn[2], qn[0], qn[1], qn[2], qn[3], w1[0], w1[1], w1[2])


@wp.kernel
def jacobian_kernel(
    x_rep: wp.array3d(dtype=vec13),
    u_rep: wp.array3d(dtype=wp.vec4),
    sigma: wp.array2d(dtype=float),
    dyn: wp.array(dtype=Dynamics),
    out: wp.array3d(dtype=float),
):
    """Component i of step k's next state (thread b, k, i): its adjoint with a unit seed is row
    i of A_k (into x_rep's adjoint) and of B_k (u_rep's), each thread on its own copy."""
    b, k, i = wp.tid()
    s = sigma[b]
    sig = vec6(s[0], s[1], s[2], s[3], s[4], s[5])
    out[b, k, i] = model_step(x_rep[b, k, i], u_rep[b, k, i], sig, dyn[b])[i]


# --- loads, residuals, the barrier's rows ----------------------------------------------------


@wp.func
def get13(a: wp.array3d(dtype=float), b: int, k: int):
    x = vec13()
    for j in range(13):
        x[j] = a[b, k, j]
    return x


@wp.func
def put13(a: wp.array3d(dtype=float), b: int, k: int, x: vec13):
    for j in range(13):
        a[b, k, j] = x[j]


@wp.func
def get4(a: wp.array3d(dtype=float), b: int, k: int):
    return wp.vec4(a[b, k, 0], a[b, k, 1], a[b, k, 2], a[b, k, 3])


@wp.func
def put4(a: wp.array3d(dtype=float), b: int, k: int, u: wp.vec4):
    for j in range(4):
        a[b, k, j] = u[j]


@wp.func
def sigma_of(w: Work, b: int):
    return vec6(w.sigma[b, 0], w.sigma[b, 1], w.sigma[b, 2], w.sigma[b, 3], w.sigma[b, 4], w.sigma[b, 5])


@wp.func
def x0_of(w: Work, b: int):
    x = vec13()
    for j in range(13):
        x[j] = w.x0[b, j]
    return x


@wp.func
def state_weights(c: mk.Cost, last: bool):
    """The weights of x_k's residual ((1 + terminal) on x_N)."""
    s = 1.0
    if last:
        s = 1.0 + c.terminal
    return s * vec13(
        c.q_pos[0], c.q_pos[1], c.q_pos[2], c.q_vel[0], c.q_vel[1], c.q_vel[2],
        c.q_att, c.q_att, c.q_att, c.q_att, c.q_rate[0], c.q_rate[1], c.q_rate[2],
    )  # fmt: skip


@wp.func
def residual(x: vec13, r: vec13):
    """x - ref, the attitude as q - s q_ref (s = sign(q . q_ref), 1 at 0)."""
    e = x - r
    dot = x[6] * r[6] + x[7] * r[7] + x[8] * r[8] + x[9] * r[9]
    s = 1.0
    if dot < 0.0:
        s = -1.0
    for j in range(6, 10):
        e[j] = x[j] - s * r[j]
    return e


@wp.func
def barrier_row(j: int, x: vec13, r: vec13, c: mk.Cost):
    """Barrier row j (0 the floor, 1 the tube, 2-4 the box's x, y, z min faces, 5-7 its max
    faces; harness.core.barrier_terms): given (1 or 0), v and dv/dp, both scaled by
    sqrt(weight) / margin_m (sqrt of mppi_kernels.Cost's barrier_gain)."""
    root = wp.sqrt(c.barrier_gain)
    on = 0
    v = wp.float32(0.0)
    dv = wp.vec3(0.0)
    if j == 0 and c.floor_on != 0:
        on = 1
        v = c.floor_z - x[2]
        dv = wp.vec3(0.0, 0.0, -1.0)
    if j == 1 and c.tube_on != 0:
        on = 1
        e = wp.vec3(x[0] - r[0], x[1] - r[1], x[2] - r[2])
        n = wp.length(e)
        v = n - c.tube_r
        if n > 0.0:
            dv = e / n
    if j >= 2 and c.box_on != 0:
        on = 1
        a = (j - 2) % 3
        if j < 5:
            v = c.box_lo[a] - x[a]
            dv[a] = -1.0
        else:
            v = x[a] - c.box_hi[a]
            dv[a] = 1.0
    if c.barrier_on == 0:
        on = 0
    return on, root * v, root * dv


@wp.func
def rows_past(x: vec13, r: vec13, c: mk.Cost):
    """The barrier rows of x past their lines (v > 0), as bits."""
    bits = wp.int32(0)
    for j in range(N_LINES):
        on, v, _dv = barrier_row(j, x, r, c)
        if on != 0 and v > 0.0:
            bits = bits | (1 << j)
    return bits


@wp.func
def state_cost(x: vec13, r: vec13, c: mk.Cost, last: bool):
    """x_k's part of the cost: its weighted residual's squares and its barrier rows' relu^2."""
    e = residual(x, r)
    total = wp.dot(wp.cw_mul(state_weights(c, last), e), e)
    for j in range(N_LINES):
        on, v, _dv = barrier_row(j, x, r, c)
        if on != 0 and v > 0.0:
            total += v * v
    return total


@wp.func
def input_cost(u: wp.vec4, c: mk.Cost):
    e = u - c.u_ref
    return wp.dot(wp.cw_mul(c.r, e), e)


@wp.func
def stage_terms(w: Work, b: int, k: int, n: int, mask: wp.array2d(dtype=wp.int32)):
    """x_k's quadratic model (k >= 1): the weights (the diagonal), the gradient W e + J' v and the
    barrier rows' J' J on the position block, the rows those of mask[b, k]."""
    c = w.cost_w[b]
    x = get13(w.xs, b, k)
    r = get13(w.ref, b, k)
    wd = state_weights(c, k == n)
    g = wp.cw_mul(wd, residual(x, r))
    hp = wp.mat33(0.0)
    bits = mask[b, k]
    for j in range(N_LINES):
        if (bits >> j) & 1 != 0:
            _on, v, dv = barrier_row(j, x, r, c)
            hp += wp.outer(dv, dv)
            for a in range(3):
                g[a] = g[a] + dv[a] * v
    return wd, g, hp


@wp.func
def stage_times(wd: vec13, hp: wp.mat33, dx: vec13):
    """Q_k dx (Q_k = diag(wd) + hp on the position block)."""
    out = wp.cw_mul(wd, dx)
    pq = hp @ wp.vec3(dx[0], dx[1], dx[2])
    for a in range(3):
        out[a] = out[a] + pq[a]
    return out


@wp.func
def jacobians(w: Work, b: int, k: int):
    """A_k (13, 13) and B_k (13, 4): their rows are the adjoints of jacobian_kernel's outputs."""
    a = mat13()
    m = mat13x4()
    for i in range(13):
        row = w.adj_x[b, k, i]
        for j in range(13):
            a[i, j] = row[j]
        row_u = w.adj_u[b, k, i]
        for j in range(4):
            m[i, j] = row_u[j]
    return a, m


# --- the QP: Riccati with held components, the active set ------------------------------------


@wp.func
def chol4(m: wp.mat44):
    """The Cholesky factor of a positive definite 4x4."""
    low = wp.mat44(0.0)
    for j in range(4):
        s = m[j, j]
        for q in range(j):
            s -= low[j, q] * low[j, q]
        ljj = wp.sqrt(wp.max(s, 1.0e-30))
        low[j, j] = ljj
        for i in range(j + 1, 4):
            t = m[i, j]
            for q in range(j):
                t -= low[i, q] * low[j, q]
            low[i, j] = t / ljj
    return low


@wp.func
def chol_solve4(low: wp.mat44, rhs: wp.vec4):
    y = wp.vec4(0.0)
    for i in range(4):
        t = rhs[i]
        for q in range(i):
            t -= low[i, q] * y[q]
        y[i] = t / low[i, i]
    z = wp.vec4(0.0)
    for ii in range(4):
        i = 3 - ii
        t = y[i]
        for q in range(i + 1, 4):
            t -= low[q, i] * z[q]
        z[i] = t / low[i, i]
    return z


@wp.func
def riccati(w: Work, b: int, n: int, mask: wp.array2d(dtype=wp.int32), held: int, out: wp.array2d(dtype=wp.vec4)):
    """The QP's minimizer with the components w.fixed[b] marks held at their values in w.d (held
    = 1; 0: none held), by a Riccati recursion on the linearization (the condensed QP's
    minimizer: delta_x_0 = 0, delta_x_{k+1} = A_k delta_x_k + B_k delta_u_k), clipped to the
    bounds, into out[b]."""
    c = w.cost_w[b]
    wd, g, hp = stage_terms(w, b, n, n, mask)
    vmat = mat13(0.0)
    for j in range(13):
        vmat[j, j] = wd[j]
    for i in range(3):
        for j in range(3):
            vmat[i, j] = vmat[i, j] + hp[i, j]
    vvec = g
    for kk in range(n):
        k = n - 1 - kk
        a, bm = jacobians(w, b, k)
        bt = wp.transpose(bm)
        va = vmat @ a
        qxx = wp.transpose(a) @ va
        qux = bt @ va
        quu = bt @ (vmat @ bm)
        uk = get4(w.u, b, k)
        qx = wp.transpose(a) @ vvec
        qu = wp.cw_mul(c.r, uk - c.u_ref) + bt @ vvec
        for j in range(4):
            quu[j, j] = quu[j, j] + c.r[j]
        if k >= 1:
            wd, g, hp = stage_terms(w, b, k, n, mask)
            for j in range(13):
                qxx[j, j] = qxx[j, j] + wd[j]
            for i in range(3):
                for j in range(3):
                    qxx[i, j] = qxx[i, j] + hp[i, j]
            qx = qx + g
        f = wp.vec4(0.0)
        df = wp.vec4(0.0)
        if held != 0:
            f = w.fixed[b, k]
            df = wp.cw_mul(f, w.d[b, k])
        # the free components' system: held rows and columns the identity, their right-hand sides 0
        mq = wp.mat44(0.0)
        for i in range(4):
            for j in range(4):
                if f[i] == 0.0 and f[j] == 0.0:
                    mq[i, j] = quu[i, j]
            if f[i] != 0.0:
                mq[i, i] = 1.0
        rhs = qu + quu @ df
        for i in range(4):
            if f[i] != 0.0:
                rhs[i] = 0.0
        low = chol4(mq)
        kf = df - chol_solve4(low, rhs)
        gain = mat4x13(0.0)
        for j in range(13):
            col = wp.vec4(qux[0, j], qux[1, j], qux[2, j], qux[3, j])
            for i in range(4):
                if f[i] != 0.0:
                    col[i] = 0.0
            y = chol_solve4(low, col)
            for i in range(4):
                gain[i, j] = -y[i]
        w.kff[b, k] = kf
        w.gain[b, k] = gain
        kt = wp.transpose(gain)
        cross = kt @ qux
        vmat = qxx + kt @ (quu @ gain) + cross + wp.transpose(cross)
        vmat = 0.5 * (vmat + wp.transpose(vmat))
        vvec = qx + kt @ (quu @ kf) + kt @ qu + wp.transpose(qux) @ kf
    # forward: the step's inputs on the linearized states
    dxk = vec13(0.0)
    for k in range(n):
        du = w.kff[b, k] + w.gain[b, k] @ dxk
        a, bm = jacobians(w, b, k)
        dxk = a @ dxk + bm @ du
        dyn = w.dyn[b]
        uk = get4(w.u, b, k)
        out[b, k] = wp.max(wp.min(du, dyn.u_hi - uk), dyn.u_lo - uk)


@wp.func
def hold_at_bounds(w: Work, b: int, n: int, mask: wp.array2d(dtype=wp.int32)):
    """_box_qp's active set at the step w.d[b]: the QP's gradient H d + g (a linear forward pass
    and its adjoint), and the components at a bound whose gradient points out of the box held
    (w.fixed); returns whether any component is free."""
    c = w.cost_w[b]
    dyn = w.dyn[b]
    dxk = vec13(0.0)
    w.dx[b, 0] = dxk
    for k in range(n):
        a, bm = jacobians(w, b, k)
        dxk = a @ dxk + bm @ w.d[b, k]
        w.dx[b, k + 1] = dxk
    wd, g, hp = stage_terms(w, b, n, n, mask)
    lam = stage_times(wd, hp, w.dx[b, n]) + g
    free = wp.int32(0)
    for kk in range(n):
        k = n - 1 - kk
        uk = get4(w.u, b, k)
        dk = w.d[b, k]
        a, bm = jacobians(w, b, k)
        grad = wp.cw_mul(c.r, uk - c.u_ref) + wp.cw_mul(c.r, dk) + wp.transpose(bm) @ lam
        lo = dyn.u_lo - uk
        hi = dyn.u_hi - uk
        f = wp.vec4(0.0)
        for i in range(4):
            if (dk[i] <= lo[i] + 1.0e-12 and grad[i] > 0.0) or (dk[i] >= hi[i] - 1.0e-12 and grad[i] < 0.0):
                f[i] = 1.0
            else:
                free = 1
        w.fixed[b, k] = f
        if k >= 1:
            wd, g, hp = stage_terms(w, b, k, n, mask)
            lam = stage_times(wd, hp, w.dx[b, k]) + g + wp.transpose(a) @ lam
    return free


@wp.func
def box_qp(w: Work, b: int, n: int, mask: wp.array2d(dtype=wp.int32)):
    """_box_qp: the unconstrained step clipped, then up to QP_ROUNDS rounds of the active set;
    the step in w.d[b]."""
    riccati(w, b, n, mask, 0, w.d)
    for _round in range(QP_ROUNDS):
        if hold_at_bounds(w, b, n, mask) == 0:
            break
        riccati(w, b, n, mask, 1, w.d_new)
        close = wp.int32(1)
        for k in range(n):
            dn = w.d_new[b, k]
            do = w.d[b, k]
            for i in range(4):
                if wp.abs(dn[i] - do[i]) > 1.0e-9 + 1.0e-5 * wp.abs(do[i]):
                    close = 0
        if close != 0:
            break
        for k in range(n):
            w.d[b, k] = w.d_new[b, k]


@wp.func
def try_step(w: Work, b: int, n: int, alpha: float):
    """The rollout of u + alpha d into u_try, xs_try; its cost."""
    dyn = w.dyn[b]
    c = w.cost_w[b]
    sig = sigma_of(w, b)
    x = x0_of(w, b)
    w.xs_try[b, 0] = x
    total = wp.float32(0.0)
    for k in range(n):
        uk = get4(w.u, b, k) + alpha * w.d[b, k]
        w.u_try[b, k] = uk
        x = model_step(x, uk, sig, dyn)
        w.xs_try[b, k + 1] = x
        total += input_cost(uk, c) + state_cost(x, get13(w.ref, b, k + 1), c, k + 1 == n)
    return total


# --- the kernels of a solve ------------------------------------------------------------------


@wp.kernel(enable_backward=False)
def start_kernel(w: Work, n: int):
    """The warm start (the last solution shifted by elapsed_s, or hover), its rollout and cost."""
    b = wp.tid()
    w.accepted[b] = 0
    if w.active[b] == 0:
        w.go[b] = 0
        return
    w.go[b] = 1
    c = w.cost_w[b]
    dyn = w.dyn[b]
    if w.warm[b] != 0 and w.have_u[b] != 0:
        shift = wp.float32(1.0)
        if w.elapsed_s[b] >= 0.0:
            shift = w.elapsed_s[b] / dyn.dt
        # in place: step k reads steps >= k only (shift >= 0)
        for k in range(n):
            idx = wp.clamp(float(k) + shift, 0.0, float(n - 1))
            j = wp.min(int(wp.floor(idx)), n - 1)
            ua = get4(w.u, b, j)
            un = ua
            if j + 1 <= n - 1:
                un = get4(w.u, b, j + 1)
            put4(w.u, b, k, ua + (un - ua) * (idx - float(j)))
    else:
        for k in range(n):
            put4(w.u, b, k, c.u_ref)
    sig = sigma_of(w, b)
    x = x0_of(w, b)
    put13(w.xs, b, 0, x)
    total = wp.float32(0.0)
    for k in range(n):
        uk = get4(w.u, b, k)
        x = model_step(x, uk, sig, dyn)
        put13(w.xs, b, k + 1, x)
        total += input_cost(uk, c) + state_cost(x, get13(w.ref, b, k + 1), c, k + 1 == n)
    w.cost[b] = total


@wp.kernel(enable_backward=False)
def replicate_kernel(w: Work):
    """Each Jacobian row's own copy of (x_k, u_k), its adjoints zeroed, its seed 1."""
    b, k, i = wp.tid()
    w.x_rep[b, k, i] = get13(w.xs, b, k)
    w.u_rep[b, k, i] = get4(w.u, b, k)
    w.adj_x[b, k, i] = vec13(0.0)
    w.adj_u[b, k, i] = wp.vec4(0.0)
    w.adj_out[b, k, i] = 1.0


@wp.kernel(enable_backward=False)
def iterate_kernel(w: Work, n: int):
    """One Gauss-Newton iteration of each vehicle still going: the QP (with the barrier's rows,
    two at most), the line search."""
    b = wp.tid()
    if w.go[b] == 0:
        return
    c = w.cost_w[b]
    for k in range(n + 1):
        w.mask[b, k] = 0
        if k >= 1:
            w.mask[b, k] = rows_past(get13(w.xs, b, k), get13(w.ref, b, k), c)
    box_qp(w, b, n, w.mask)
    if c.barrier_on != 0:
        try_step(w, b, n, 1.0)
        more = wp.int32(0)
        for k in range(n + 1):
            w.mask_step[b, k] = w.mask[b, k]
            if k >= 1:
                w.mask_step[b, k] = w.mask[b, k] | rows_past(w.xs_try[b, k], get13(w.ref, b, k), c)
            if w.mask_step[b, k] != w.mask[b, k]:
                more = 1
        if more != 0:
            box_qp(w, b, n, w.mask_step)
    alpha = wp.float32(1.0)
    took = wp.int32(0)
    for _ls in range(LINE_SEARCH):
        c_try = try_step(w, b, n, alpha)
        if wp.isfinite(c_try) and c_try <= w.cost[b]:
            for k in range(n):
                put4(w.u, b, k, w.u_try[b, k])
                put13(w.xs, b, k + 1, w.xs_try[b, k + 1])
            w.cost[b] = c_try
            took = 1
            break
        alpha = alpha * 0.5
    if took == 0:
        w.go[b] = 0
    else:
        w.accepted[b] = w.accepted[b] + 1


@wp.kernel(enable_backward=False)
def finish_kernel(w: Work, n: int):
    """ok, and a non-finite plan replaced (hover, x0) and forgotten (the next solve starts cold)."""
    b = wp.tid()
    if w.active[b] == 0:
        return
    finite = wp.int32(1)
    for k in range(n):
        for j in range(4):
            if not wp.isfinite(w.u[b, k, j]):
                finite = 0
    for k in range(n + 1):
        for j in range(13):
            if not wp.isfinite(w.xs[b, k, j]):
                finite = 0
    w.ok[b] = finite
    w.have_u[b] = finite
    if finite == 0:
        c = w.cost_w[b]
        for k in range(n):
            put4(w.u, b, k, c.u_ref)
        for k in range(n + 1):
            for j in range(13):
                w.xs[b, k, j] = w.x0[b, j]


@wp.kernel(enable_backward=False)
def reference_kernel(
    table: wp.array3d(dtype=float), tick: wp.array(dtype=wp.int32), stride: int, gravity: wp.array(dtype=float),
    active: wp.array(dtype=wp.int32), ref: wp.array3d(dtype=float),
):  # fmt: skip
    """ref[b, j] (the NMPC's reference states) from the batch's reference table (B, T, 10) at rows
    tick + stride j (clamped to its last): position, velocity, the flatness attitude
    (mppi_kernels.reference_pose), zero rates."""
    b, j = wp.tid()
    if active[b] == 0:
        return
    row = wp.min(tick[0] + stride * j, table.shape[1] - 1)
    pv = wp.spatial_vector(
        table[b, row, 0], table[b, row, 1], table[b, row, 2], table[b, row, 3], table[b, row, 4], table[b, row, 5]
    )
    acc = wp.vec3(table[b, row, 6], table[b, row, 7], table[b, row, 8])
    p, v, q = mk.reference_pose(pv, acc, table[b, row, 9], gravity[b])
    for a in range(3):
        ref[b, j, a] = p[a]
        ref[b, j, 3 + a] = v[a]
        ref[b, j, 10 + a] = 0.0
    ref[b, j, 6] = q[3]
    ref[b, j, 7] = q[0]
    ref[b, j, 8] = q[1]
    ref[b, j, 9] = q[2]


# --- the guidance's timing in a batch: controller.guidance.SimtimeGuidance's, on the device ------


@wp.struct
class Timing:
    """Each vehicle's guidance timing (controller.guidance.GuidanceConfig: rate_hz as its period,
    latency_s, max_age_s; guided 0: its guidance is off) and its state, row b vehicle b: the tick
    of its last request (-1: none since the reset); the pending plan (0: none, 1: the solver's u,
    2: a failed solve's, no plan), its request's tick; the plan in use (have_plan, its request's
    tick, its inputs plan_u (B, N_aux, 4)); counts (B, 4): solves, failures, steps guided, steps
    whose plan was too old (GuidanceStats' solves, failures, used, stale)."""

    guided: wp.array(dtype=wp.int32)
    period_s: wp.array(dtype=wp.float64)
    latency_s: wp.array(dtype=wp.float64)
    max_age_s: wp.array(dtype=wp.float64)
    last_req: wp.array(dtype=wp.int32)
    pending: wp.array(dtype=wp.int32)
    pend_tick: wp.array(dtype=wp.int32)
    have_plan: wp.array(dtype=wp.int32)
    plan_tick: wp.array(dtype=wp.int32)
    plan_u: wp.array3d(dtype=float)
    counts: wp.array2d(dtype=wp.int32)


@wp.func
def take_pending(g: Timing, w: Work, b: int, n: int, dt: wp.float64, superseded: int):
    """SimtimeGuidance._take_pending at tick n: the pending plan, due once t + 1e-9 >= t_request +
    latency_s (t = tick dt, the runner's), becomes the plan in use; at a request (superseded) one
    not yet due is dropped; a failed solve's leaves the plan in use as it is."""
    if g.pending[b] == 0:
        return
    due = wp.float64(n) * dt + wp.float64(1.0e-9) >= wp.float64(g.pend_tick[b]) * dt + g.latency_s[b]
    if not due and superseded == 0:
        return
    if due and g.pending[b] == 1:
        for k in range(g.plan_u.shape[1]):
            for j in range(4):
                g.plan_u[b, k, j] = w.u[b, k, j]
        g.have_plan[b] = 1
        g.plan_tick[b] = g.pend_tick[b]
    g.pending[b] = 0


@wp.kernel(enable_backward=False)
def request_kernel(
    g: Timing, w: Work, tick: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32),
    state: wp.array2d(dtype=float), sigma_hat: wp.array2d(dtype=float), dt: wp.float64,
):  # fmt: skip
    """Each living guided vehicle whose request is due at tick n (SimtimeGuidance.due: the first
    tick, then each tick a multiple of the period passes, to 1e-9 s) posts its state, its
    sigma_hat and the time since its last request to the solver (active 1; 0 for every other):
    the pending plan taken or dropped first, as SimtimeGuidance._post does."""
    b = wp.tid()
    w.active[b] = 0
    if alive[b] == 0 or g.guided[b] == 0:
        return
    n = tick[0]
    last = g.last_req[b]
    if last >= 0:
        eps = wp.float64(1.0e-9)
        now = wp.floor((wp.float64(n) * dt + eps) / g.period_s[b])
        before = wp.floor((wp.float64(n - 1) * dt + eps) / g.period_s[b])
        if now <= before:
            return
    take_pending(g, w, b, n, dt, 1)
    w.elapsed_s[b] = -1.0
    if last >= 0:
        w.elapsed_s[b] = float(wp.float64(n) * dt - wp.float64(last) * dt)
    g.last_req[b] = n
    w.active[b] = 1
    w.warm[b] = 1
    for j in range(13):
        w.x0[b, j] = state[b, j]
    for j in range(6):
        w.sigma[b, j] = sigma_hat[b, j]
    g.counts[b, 0] = g.counts[b, 0] + 1


@wp.kernel(enable_backward=False)
def plan_kernel(
    g: Timing, w: Work, tick: wp.array(dtype=wp.int32), alive: wp.array(dtype=wp.int32),
    ros: wp.array(dtype=mk.Rollouts), dt: wp.float64, ref_dt: wp.float64, plan_dt: wp.float64,
):  # fmt: skip
    """After the solve: a request's result pending (a failed one counted), the pending plan taken
    when due, and the samples' U_aux (Rollouts' aux, use_aux) from the plan in use:
    controller.guidance.shift_plan's inputs at t + j ref_dt (linear interpolation in float64 on
    the plan's steps, held past its end, rounded to float32 as the engine's unpack rounds
    MPPIController's), none when there is no plan or it is older than max_age_s
    (controller.guidance._use). A vehicle whose guidance is off keeps the gather's use_aux 0."""
    b = wp.tid()
    if alive[b] == 0 or g.guided[b] == 0:
        return
    n = tick[0]
    if w.active[b] != 0:
        g.pending[b] = 1
        if w.ok[b] == 0:
            g.pending[b] = 2
            g.counts[b, 1] = g.counts[b, 1] + 1
        g.pend_tick[b] = n
    take_pending(g, w, b, n, dt, 0)
    ro = ros[b]
    ro.use_aux[0] = 0.0
    if g.have_plan[b] == 0:
        return
    age = wp.float64(n) * dt - wp.float64(g.plan_tick[b]) * dt
    if age > g.max_age_s[b]:
        g.counts[b, 3] = g.counts[b, 3] + 1
        return
    g.counts[b, 2] = g.counts[b, 2] + 1
    ro.use_aux[0] = 1.0
    last = g.plan_u.shape[1] - 1
    for i in range(ro.aux.shape[0]):
        idx = (age + ref_dt * wp.float64(i)) / plan_dt
        u = wp.vec4()
        for c in range(4):
            v = wp.float64(g.plan_u[b, last, c])
            if idx < wp.float64(0.0):
                v = wp.float64(g.plan_u[b, 0, c])
            elif idx < wp.float64(last):
                j = int(wp.floor(idx))
                lo = wp.float64(g.plan_u[b, j, c])
                v = lo
                if idx != wp.float64(j):  # np.interp's slope (xp one apart) times the offset, plus the left value
                    v = (wp.float64(g.plan_u[b, j + 1, c]) - lo) * (idx - wp.float64(j)) + lo
            u[c] = float(v)
        ro.aux[i] = u


# --- the host side: built once, solve() only launches -----------------------------------------


def _same(field: str, values: list[Any]) -> Any:
    if any(v != values[0] for v in values[1:]):
        raise BatchBuildError(f"nmpc_warp: {field} must be equal across the batch (got {values})")
    return values[0]


class BatchGaussNewton:
    """The Gauss-Newton NMPC of controller.nmpc for B vehicles (module docstring): specs
    (controller.nmpc.NMPCSpec) and params one per vehicle (weights, constraints, rate loop and
    vehicle may differ; horizon_s, horizon_steps and gn_iterations fix the launches and must be
    equal, else BatchBuildError).
    The problem's and the results' arrays (module docstring) are attributes; `solve()` launches
    kernels only."""

    def __init__(self, specs: list[Any], params: list[VehicleParams], device: str = "cpu") -> None:
        if len(specs) != len(params) or not specs:
            raise BatchBuildError(f"nmpc_warp: one spec and one vehicle per row (got {len(specs)} and {len(params)})")
        self.B = len(specs)
        self.N = int(_same("horizon_steps", [s.horizon_steps for s in specs]))
        self.horizon_s = float(_same("horizon_s", [s.horizon_s for s in specs]))
        self.iterations = int(_same("gn_iterations", [s.gn_iterations for s in specs]))
        self.dt_s = self.horizon_s / self.N
        self.device = wp.get_device(device)
        dyn = []
        costs = []
        for s, p in zip(specs, params, strict=True):
            d = Dynamics()
            d.mass = p.mass_kg
            d.gravity = p.gravity_mps2
            d.inertia = wp.vec3(*p.inertia_kgm2)
            d.drag = wp.vec3(*p.drag_n_per_mps)
            d.rate_gain = wp.vec3(*s.rate_gain)
            d.dt = self.dt_s
            rl = s.rate_limit_radps
            d.u_lo = wp.vec4(0.0, -rl[0], -rl[1], -rl[2])
            d.u_hi = wp.vec4(p.collective_max_n, rl[0], rl[1], rl[2])
            dyn.append(d)
            costs.append(tracking_cost(s, p, s.constraints))
        B, N, dev = self.B, self.N, self.device
        f32, i32 = wp.float32, wp.int32
        w = Work()
        w.dyn = wp.array(dyn, dtype=Dynamics, device=dev)
        w.cost_w = wp.array(costs, dtype=mk.Cost, device=dev)
        w.x0 = self.x0 = wp.zeros((B, NX), dtype=f32, device=dev)
        w.ref = self.ref = wp.zeros((B, N + 1, NX), dtype=f32, device=dev)
        w.sigma = self.sigma = wp.zeros((B, 6), dtype=f32, device=dev)
        w.active = self.active = wp.ones(B, dtype=i32, device=dev)
        w.warm = self.warm = wp.ones(B, dtype=i32, device=dev)
        w.elapsed_s = self.elapsed_s = wp.full(B, -1.0, dtype=f32, device=dev)
        w.u = self.u = wp.zeros((B, N, NU), dtype=f32, device=dev)
        w.xs = self.xs = wp.zeros((B, N + 1, NX), dtype=f32, device=dev)
        w.cost = self.cost = wp.zeros(B, dtype=f32, device=dev)
        w.ok = self.ok = wp.zeros(B, dtype=i32, device=dev)
        w.have_u = self.have_u = wp.zeros(B, dtype=i32, device=dev)
        w.go = wp.zeros(B, dtype=i32, device=dev)
        w.accepted = self.accepted = wp.zeros(B, dtype=i32, device=dev)
        w.x_rep = wp.zeros((B, N, NX), dtype=vec13, device=dev)
        w.u_rep = wp.zeros((B, N, NX), dtype=wp.vec4, device=dev)
        w.adj_x = wp.zeros((B, N, NX), dtype=vec13, device=dev)
        w.adj_u = wp.zeros((B, N, NX), dtype=wp.vec4, device=dev)
        w.adj_out = wp.ones((B, N, NX), dtype=f32, device=dev)
        self._out = wp.zeros((B, N, NX), dtype=f32, device=dev)
        for name in ("d", "d_new", "fixed", "kff", "u_try"):
            setattr(w, name, wp.zeros((B, N), dtype=wp.vec4, device=dev))
        w.gain = wp.zeros((B, N), dtype=mat4x13, device=dev)
        w.dx = wp.zeros((B, N + 1), dtype=vec13, device=dev)
        w.xs_try = wp.zeros((B, N + 1), dtype=vec13, device=dev)
        w.mask = wp.zeros((B, N + 1), dtype=i32, device=dev)
        w.mask_step = wp.zeros((B, N + 1), dtype=i32, device=dev)
        self.gravity = wp.array([p.gravity_mps2 for p in params], dtype=f32, device=dev)
        self._w = w

    def solve(self) -> None:
        """Solve every active vehicle's problem (launches only: capturable in a CUDA graph)."""
        w, B, N, dev = self._w, self.B, self.N, self.device
        wp.launch(start_kernel, dim=B, inputs=[w, N], device=dev)
        for _ in range(self.iterations):
            wp.launch(replicate_kernel, dim=(B, N, NX), inputs=[w], device=dev)
            wp.launch(
                jacobian_kernel, dim=(B, N, NX), inputs=[w.x_rep, w.u_rep, w.sigma, w.dyn], outputs=[self._out],
                adj_inputs=[w.adj_x, w.adj_u, None, None], adj_outputs=[w.adj_out], adjoint=True, device=dev,
            )  # fmt: skip
            wp.launch(iterate_kernel, dim=B, inputs=[w, N], device=dev)
        wp.launch(finish_kernel, dim=B, inputs=[w, N], device=dev)

    def reference_from_table(self, table: Any, tick: Any, stride: int) -> None:
        """ref from the batch's reference table (harness.core.batch: (B, T, 10), a row every
        control period) at the device's tick, every stride-th row (stride = the NMPC's step /
        the control period): launches only."""
        wp.launch(reference_kernel, dim=(self.B, self.N + 1),
                  inputs=[table, tick, stride, self.gravity, self.active, self.ref], device=self.device)  # fmt: skip

    def buffer_bytes(self) -> int:
        """Bytes of the solver's device buffers."""
        arrays = [getattr(self._w, f) for f in Work.vars] + [self._out, self.gravity]
        return sum(a.capacity for a in arrays)

    # host helpers (copies in and out: before or after a solve, never inside a captured step)

    def set_problem(self, x0: np.ndarray, ref: np.ndarray, sigma: np.ndarray, warm: np.ndarray | None = None,
                    elapsed_s: np.ndarray | None = None) -> None:  # fmt: skip
        """x0 (B, 13), ref (B, N+1, 13), sigma (B, 6); warm (B,) (default all), elapsed_s (B,)
        (default: one horizon step)."""
        self.x0.assign(np.asarray(x0, dtype=np.float32).reshape(self.B, NX))
        self.ref.assign(np.asarray(ref, dtype=np.float32).reshape(self.B, self.N + 1, NX))
        self.sigma.assign(np.asarray(sigma, dtype=np.float32).reshape(self.B, 6))
        self.warm.assign(np.ones(self.B, np.int32) if warm is None else np.asarray(warm, dtype=np.int32))
        e = np.full(self.B, -1.0) if elapsed_s is None else np.asarray(elapsed_s, dtype=float)
        self.elapsed_s.assign(np.where(np.isfinite(e), e, -1.0).astype(np.float32))

    def reset(self) -> None:
        """Forget every vehicle's last solution (the next solve starts from hover)."""
        self.have_u.zero_()

    def results(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(u (B, N, 4), xs (B, N+1, 13), cost (B,), ok (B,)) as float64 / bool numpy arrays."""
        return (self.u.numpy().astype(float), self.xs.numpy().astype(float), self.cost.numpy().astype(float),
                self.ok.numpy() != 0)  # fmt: skip


class BatchGuidance:
    """sa_mppi's asynchronous guidance for B vehicles (controller.mppi_batch.BatchMPPI's, issue 27):
    controller.guidance.SimtimeGuidance's timing on the device, its NMPC this module's
    BatchGaussNewton (whatever solver a scenario names: CasADi per vehicle cannot batch).

    guides: one controller.guidance.GuidanceConfig per vehicle, None where its guidance is off (it
    never requests and samples around its nominal only); specs, params: each vehicle's NMPC
    problem and vehicle (BatchGaussNewton's); control_dt_s: the control period, ref_dt_s: the
    MPPI's horizon step (the samples' U_aux rows). The NMPC's step must be a whole number of control
    periods: its reference rows are the batch's reference table's rows every `stride` (the
    trajectory at the NMPC's own grid; a single controller interpolates its window's points onto
    that grid, the same points when the MPPI's horizon step is the NMPC's, as by default: 0.1 s).

    `step` (launches only, the same every tick: the tick is read on the device) runs, after the
    observer: request_kernel (who requests at this tick, their problems posted), the NMPC's
    reference from the table, the solve (every tick; only the requesting vehicles are active),
    plan_kernel (each result pending until latency_s after its request, then the plan in use;
    each guided vehicle's U_aux from it). A dead vehicle is left alone by every launch."""

    def __init__(self, guides: list[Any], specs: list[Any], params: list[VehicleParams], control_dt_s: float,
                 ref_dt_s: float, device: str) -> None:  # fmt: skip
        if not len(guides) == len(specs) == len(params):
            raise BatchBuildError(f"nmpc_warp: one guidance, spec and vehicle per row (got {len(guides)}, "
                                  f"{len(specs)} and {len(params)})")  # fmt: skip
        self.solver = BatchGaussNewton(specs, params, device)
        s = self.solver
        self.B, self.device = s.B, s.device
        self.control_dt_s, self.ref_dt_s = float(control_dt_s), float(ref_dt_s)
        ratio = s.dt_s / self.control_dt_s
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise BatchBuildError(
                f"nmpc_warp: the guidance NMPC's step nmpc_guidance.nmpc.horizon_s / horizon_steps must be a whole "
                f"number of control periods {self.control_dt_s:g} s in a batch (the reference table's rows; got "
                f"{s.dt_s:g} s)"
            )
        self.stride = round(ratio)
        self.guides = list(guides)
        dev, B = self.device, self.B
        on = [g is not None for g in guides]
        g = Timing()
        g.guided = wp.array(np.array(on, dtype=np.int32), dtype=wp.int32, device=dev)
        g.period_s = wp.array([1.0 / x.rate_hz if x else 1.0 for x in guides], dtype=wp.float64, device=dev)
        g.latency_s = wp.array([x.latency_s if x else 0.0 for x in guides], dtype=wp.float64, device=dev)
        g.max_age_s = wp.array([x.max_age_s if x else 0.0 for x in guides], dtype=wp.float64, device=dev)
        for name in ("last_req", "pending", "pend_tick", "have_plan", "plan_tick"):
            setattr(g, name, wp.zeros(B, dtype=wp.int32, device=dev))
        g.plan_u = wp.zeros((B, s.N, NU), dtype=wp.float32, device=dev)
        g.counts = wp.zeros((B, 4), dtype=wp.int32, device=dev)
        self.timing = g
        self.reset()

    def reset(self) -> None:
        """Every vehicle's guidance back to its start (SimtimeGuidance.reset): no request, no plan
        pending or in use, the next solve cold; the counts zeroed."""
        g = self.timing
        g.last_req.fill_(-1)
        for a in (g.pending, g.pend_tick, g.have_plan, g.plan_tick, g.plan_u, g.counts):
            a.zero_()
        self.solver.reset()

    def step(self, tick: Any, alive: Any, state: Any, sigma_hat: Any, table: Any, ros: Any) -> None:
        """The guidance's part of control tick tick[0] (launches only): state (B, 13), sigma_hat
        (B, 6) the observer's estimate of this tick, table the batch's reference table (B, T, 10),
        ros the vehicles' mppi_kernels.Rollouts (their aux and use_aux written)."""
        s, g, dev, B = self.solver, self.timing, self.device, self.B
        dt = wp.float64(self.control_dt_s)
        wp.launch(request_kernel, dim=B, inputs=[g, s._w, tick, alive, state, sigma_hat, dt], device=dev)
        s.reference_from_table(table, tick, self.stride)
        s.solve()
        wp.launch(plan_kernel, dim=B,
                  inputs=[g, s._w, tick, alive, ros, dt, wp.float64(self.ref_dt_s), wp.float64(s.dt_s)],
                  device=dev)  # fmt: skip

    def counts(self) -> np.ndarray:
        """(B, 4) int: each vehicle's solves, failures, guided steps and stale steps (a copy from the
        device: after a flight, not in a step)."""
        return self.timing.counts.numpy().astype(int)

    def buffer_bytes(self) -> int:
        g = self.timing
        arrays = [getattr(g, f) for f in ("guided", "period_s", "latency_s", "max_age_s", "last_req", "pending",
                                          "pend_tick", "have_plan", "plan_tick", "plan_u", "counts")]  # fmt: skip
        return sum(a.capacity for a in arrays) + self.solver.buffer_bytes()
