"""Nonlinear MPC with CasADi (paper IV-B / V-A-2: the auxiliary controller, 2.0 s over 20 steps).

Two solvers of one problem: `GaussNewtonNMPC` (default, "gn"): sequential quadratic programming
with the Gauss-Newton Hessian, CasADi for the model and its Jacobians (one mapped call a
linearization), the QP condensed onto the inputs and solved with bounds by a small active-set
method; and `NLPNMPC` (fatrop, IPOPT, or CasADi's SQP), the whole NLP with the exact Hessian.

The model is the one the MPPI rollouts use, re-expressed symbolically: Eq. (8) with Table I's drag,
the disturbance sigma_hat (the L1 estimate, a parameter) and the input u = [f_T, omega_cmd]
through the rate-loop model tau_B = J K_w (omega_cmd - omega_B); see `discrete_model`.
Multiple shooting, variables ordered x0, u0, x1, u1, ..., xN so that fatrop can detect the
optimal-control structure; warm-started from the last solution, shifted.

`solver: warp` is the Gauss-Newton solver's iterations in Warp (controller.nmpc_warp: B vehicles
at once, the batch's guidance; here one, on Warp's CPU device).

`solve` returns a Solution; a failed or non-finite solve returns ok=False and the caller keeps
sampling around its own nominal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from pydantic import Field

from controller.casadi_c import compile_c
from harness.core import (
    NU,
    NX,
    Array,
    Constraints,
    RateLoop,
    RefWindow,
    StrictModel,
    TrackingCost,
    VehicleParams,
    attitude_from_acc,
    barrier_lines,
    barrier_terms,
)


class NMPCConfig(StrictModel):
    """The solver's settings. The cost weights and the rate-loop model are not here: they are the
    controller's (TrackingCost, RateLoop), shared with its MPPI sampler; NMPCSpec joins them."""

    horizon_s: float = Field(2.0, gt=0)
    horizon_steps: int = Field(20, ge=2, le=100)
    solver: Literal["gn", "fatrop", "ipopt", "sqp", "warp"] = Field(
        "gn",
        description="gn: Gauss-Newton SQP on the condensed QP (default); or a CasADi NLP solver; warp: gn's "
        "iterations in Warp on its CPU device (controller.nmpc_warp, the batch's NMPC)",
    )
    max_iter: int = Field(30, ge=1, le=1000, description="NLP solvers' iteration limit")
    gn_iterations: int = Field(
        1, ge=1, le=20, description="Gauss-Newton iterations a solve (warm-started: 1 is a real-time iteration)"
    )
    compiled: bool = Field(
        True,
        description="gn: the model's functions compiled to C (the system's cc, cached in ~/.cache/sampi; the "
        "interpreted results bit for bit; `sampi bench guidance [--no-compiled]` times both); false, or no "
        "compiler: interpreted",
    )


SOLVERS: tuple[str, ...] = get_args(NMPCConfig.model_fields["solver"].annotation)


class NMPCSpec(NMPCConfig, TrackingCost, RateLoop):
    """The whole problem: the solver's settings, the tracking cost, the rate-loop model and the
    scenario's constraints, whose barrier (harness.core.constraints; barrier_weight) the cost adds
    for every predicted state after x_0."""

    constraints: Constraints = Field(default_factory=Constraints)

    @classmethod
    def of(
        cls, solver: NMPCConfig, cost: TrackingCost, rate: RateLoop, constraints: Constraints | None = None
    ) -> NMPCSpec:
        data = {**solver.model_dump()}
        data.update({k: getattr(cost, k) for k in TrackingCost.model_fields})
        data.update({k: getattr(rate, k) for k in RateLoop.model_fields})
        data["constraints"] = constraints or Constraints()
        return cls.model_validate(data)

    @property
    def barrier_on(self) -> bool:
        return self.barrier_weight > 0 and bool(self.constraints)


# --- the reference: the controller's window as sent, the NMPC's states from it ---------------

WINDOW_COLS = 11  # a window row: t - t_post (s), pos_w_m (3), vel_w_mps (3), acc_w_mps2 (3), yaw_rad
WINDOW_TOL_S = 1e-9  # how far short of the horizon a window's times may fall (float rounding of t + k dt)


def reference_states(ref: RefWindow, gravity_mps2: float) -> Array:
    """(N+1, nx) reference states: position, velocity, the flatness attitude from the
    reference acceleration and yaw, zero body rates."""
    out = np.zeros((len(ref.t_s), NX))
    out[:, 0:3] = ref.pos_w_m
    out[:, 3:6] = ref.vel_w_mps
    out[:, 6:10] = attitude_from_acc(ref.acc_w_mps2, ref.yaw_rad, gravity_mps2)
    return out


def reference_grid_s(spec: NMPCConfig) -> Array:
    """(N+1,) the NMPC's reference points, seconds after the state it solves from."""
    return np.arange(spec.horizon_steps + 1, dtype=np.float64) * float(spec.horizon_s / spec.horizon_steps)


def window_steps(span_s: float, dt_s: float) -> int:
    """How many steps of dt_s a window takes to cover span_s (the NMPC's horizon), to the
    tolerance pack_window allows."""
    return int(np.ceil((span_s - WINDOW_TOL_S) / dt_s))


def pack_window(rows: Array, ref: RefWindow, t_s: float, span_s: float | None = None) -> None:
    """Write the first W points of ref into rows (W, WINDOW_COLS), times relative to t_s (the
    guidance's request: the flight's process only copies its window; the worker makes states).
    span_s: the NMPC's horizon, which those W points must cover from t_s on (window_states would
    otherwise hold the window's end points, a reference that stops)."""
    w = len(rows)
    if len(ref.t_s) < w:
        raise ValueError(f"the reference window has {len(ref.t_s)} points; the guidance takes {w}")
    if span_s is not None:
        first, last = float(ref.t_s[0]) - t_s, float(ref.t_s[w - 1]) - t_s
        if first > WINDOW_TOL_S or last < span_s - WINDOW_TOL_S:
            raise ValueError(
                f"the reference window's {w} points cover {first:.3f} to {last:.3f} s after the request; "
                f"the guidance's NMPC needs 0 to {span_s:.3f} s"
            )
    rows[:, 0] = ref.t_s[:w] - t_s
    rows[:, 1:4] = ref.pos_w_m[:w]
    rows[:, 4:7] = ref.vel_w_mps[:w]
    rows[:, 7:10] = ref.acc_w_mps2[:w]
    rows[:, 10] = ref.yaw_rad[:w]


def window_states(rows: Array, grid_s: Array, gravity_mps2: float) -> Array:
    """(N+1, nx) the NMPC's reference states on grid_s (N+1,) from a window's rows (W,
    WINDOW_COLS): reference_states at the window's points, interpolated onto the grid (the
    quaternion renormalized) unless the window's points are the grid's."""
    t_rel = rows[:, 0].copy()
    window = RefWindow(t_s=t_rel, pos_w_m=rows[:, 1:4].copy(), vel_w_mps=rows[:, 4:7].copy(),
                       acc_w_mps2=rows[:, 7:10].copy(), yaw_rad=rows[:, 10].copy())  # fmt: skip
    states = reference_states(window, gravity_mps2)
    if len(t_rel) == len(grid_s) and np.allclose(t_rel, grid_s):
        return states
    out = np.column_stack([np.interp(grid_s, t_rel, states[:, c]) for c in range(NX)])
    out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
    return out


@dataclass(frozen=True)
class Solution:
    """u (N, nu) inputs, x (N+1, nx) predicted states, solve wall time, success."""

    u: Array
    x: Array
    solve_ms: float
    ok: bool
    status: str


def discrete_model(params: VehicleParams, cfg: NMPCSpec):  # type: ignore[no-untyped-def]
    """CasADi function F(x, u, sigma) -> x after one horizon step.

    The body rates follow the rate-loop model exactly (a linear ODE once the gyroscopic and
    disturbance torques are frozen over the step: omega(t) = omega_ss + (omega_0 - omega_ss)
    e^{-K t}); position, velocity and attitude take one RK4 step driven by that omega(t); the
    quaternion is renormalized. (Plain RK4 on K dt = 2.5 would amplify the rate error by 0.65
    a step instead of e^{-2.5} = 0.08.)"""
    import casadi as cs

    dt = cfg.horizon_s / cfg.horizon_steps
    x = cs.SX.sym("x", NX)
    u = cs.SX.sym("u", NU)
    sig = cs.SX.sym("sigma", 6)
    j = cs.DM(params.inertia_kgm2)
    k = cs.DM(cfg.rate_gain)
    drag = cs.DM(params.drag_n_per_mps)
    w0 = x[10:13]
    w_ss = u[1:4] + (sig[3:6] - cs.cross(w0, j * w0)) / (j * k)

    def w_at(tau: float):  # type: ignore[no-untyped-def]
        return w_ss + (w0 - w_ss) * cs.exp(-k * tau)

    def f(y, w):  # type: ignore[no-untyped-def]
        # y = [p, v, q]; the derivative with body rates w
        v = y[3:6]
        qw, qx, qy, qz = y[6], y[7], y[8], y[9]
        r = cs.vertcat(
            cs.horzcat(1 - 2 * (qy**2 + qz**2), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)),
            cs.horzcat(2 * (qx * qy + qw * qz), 1 - 2 * (qx**2 + qz**2), 2 * (qy * qz - qw * qx)),
            cs.horzcat(2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx**2 + qy**2)),
        )
        f_b = cs.vertcat(0, 0, u[0]) + sig[0:3] - drag * (r.T @ v)
        acc = r @ f_b / params.mass_kg - cs.vertcat(0, 0, params.gravity_mps2)
        q_dot = 0.5 * cs.vertcat(
            -qx * w[0] - qy * w[1] - qz * w[2],
            qw * w[0] + qy * w[2] - qz * w[1],
            qw * w[1] - qx * w[2] + qz * w[0],
            qw * w[2] + qx * w[1] - qy * w[0],
        )
        return cs.vertcat(v, acc, q_dot)

    y = x[0:10]
    wm = w_at(0.5 * dt)
    k1 = f(y, w0)
    k2 = f(y + 0.5 * dt * k1, wm)
    k3 = f(y + 0.5 * dt * k2, wm)
    k4 = f(y + dt * k3, w_at(dt))
    yn = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xn = cs.vertcat(yn[0:6], yn[6:10] / cs.norm_2(yn[6:10]), w_at(dt))
    return cs.Function("F", [x, u, sig], [xn])


class _NMPCBase:
    """What both solvers share: the config, the horizon, the hover input and the model."""

    def __init__(self, cfg: NMPCSpec, params: VehicleParams) -> None:
        self.cfg = cfg
        self.params = params
        self.N = cfg.horizon_steps
        self.dt_s = cfg.horizon_s / cfg.horizon_steps
        self.u_hover = np.array([params.hover_thrust_n, 0.0, 0.0, 0.0])
        self.F = discrete_model(params, cfg)


class NLPNMPC(_NMPCBase):
    """The NMPC as one CasADi NLP (fatrop, IPOPT or SQP with qrqp), exact Hessian. Robust but
    slow here: 19-29 ms a solve (see BENCHMARKS.md); the fallback to the Gauss-Newton solver."""

    def __init__(self, cfg: NMPCSpec, params: VehicleParams) -> None:
        import casadi as cs

        super().__init__(cfg, params)
        n = self.N
        F = self.F
        u_hover = self.u_hover

        xs = [cs.SX.sym(f"x{k}", NX) for k in range(n + 1)]
        us = [cs.SX.sym(f"u{k}", NU) for k in range(n)]
        p_x0 = cs.SX.sym("x_init", NX)
        p_ref = cs.SX.sym("ref", NX, n + 1)
        p_sig = cs.SX.sym("sigma", 6)
        qp, qv, qw = cs.DM(cfg.q_pos), cs.DM(cfg.q_vel), cs.DM(cfg.q_rate)
        rr = cs.DM(cfg.r)

        def stage(x, ref, weight):  # type: ignore[no-untyped-def]
            ep, ev, ew = x[0:3] - ref[0:3], x[3:6] - ref[3:6], x[10:13] - ref[10:13]
            d = cs.dot(x[6:10], ref[6:10])
            return weight * (cs.sum1(qp * ep**2) + cs.sum1(qv * ev**2) + cfg.q_att * (1 - d**2) + cs.sum1(qw * ew**2))

        obj: Any = 0
        g = [xs[0] - p_x0]
        for k in range(n):
            du = us[k] - u_hover
            obj += cs.sum1(rr * du**2)
            g.append(xs[k + 1] - F(xs[k], us[k], p_sig))
            obj += stage(xs[k + 1], p_ref[:, k + 1], 1.0 + (cfg.terminal if k == n - 1 else 0.0))
            if cfg.barrier_on:
                obj += barrier_casadi(xs[k + 1][0:3], p_ref[0:3, k + 1], cfg)
        w = []
        for k in range(n):
            w += [xs[k], us[k]]
        w.append(xs[n])
        self._w = cs.vertcat(*w)
        nlp = {"x": self._w, "f": obj, "g": cs.vertcat(*g), "p": cs.vertcat(p_x0, cs.vec(p_ref), p_sig)}
        self.ng = (n + 1) * NX
        self.solver = self._make_solver(cs, nlp)
        # bounds: inputs only
        rl = np.asarray(cfg.rate_limit_radps)
        u_lo = np.array([0.0, *(-rl)])
        u_hi = np.array([params.collective_max_n, *rl])
        lbx, ubx = [], []
        for _k in range(n):
            lbx += [np.full(NX, -np.inf), u_lo]
            ubx += [np.full(NX, np.inf), u_hi]
        lbx.append(np.full(NX, -np.inf))
        ubx.append(np.full(NX, np.inf))
        self.lbx, self.ubx = np.concatenate(lbx), np.concatenate(ubx)
        self._guess: Array | None = None
        self._lam_g: Array | None = None

    def _make_solver(self, cs: Any, nlp: dict[str, Any]) -> Any:
        import casadi

        c = self.cfg
        if c.solver == "fatrop":
            opts: dict[str, Any] = {
                "structure_detection": "auto",
                "equality": [True] * self.ng,
                "expand": True,
                "print_time": False,
                "fatrop": {"print_level": 0, "max_iter": c.max_iter, "tol": 1e-4, "mu_init": 1e-1},
            }
            return casadi.nlpsol("nmpc", "fatrop", nlp, opts)
        if c.solver == "sqp":
            opts = {
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "print_time": False,
                "max_iter": c.max_iter,
                "error_on_fail": False,
                "expand": True,
            }
            return casadi.nlpsol("nmpc", "sqpmethod", nlp, opts)
        opts = {
            "expand": True,
            "print_time": False,
            "ipopt": {"print_level": 0, "max_iter": c.max_iter, "warm_start_init_point": "yes", "tol": 1e-4},
        }
        return casadi.nlpsol("nmpc", "ipopt", nlp, opts)

    def reset(self) -> None:
        self._guess = None
        self._lam_g = None

    def _initial_guess(self, x0: Array) -> Array:
        n = self.N
        if self._guess is None:
            parts = []
            for _k in range(n):
                parts += [x0, self.u_hover]
            parts.append(x0)
            return np.concatenate(parts)
        # shift the last solution by one step
        g = self._guess
        stride = NX + NU
        xs = [g[k * stride : k * stride + NX] for k in range(n)] + [g[n * stride :]]
        us = [g[k * stride + NX : (k + 1) * stride] for k in range(n)]
        xs = [x0, *xs[2:], xs[-1]]
        us = [*us[1:], us[-1]]
        parts = []
        for k in range(n):
            parts += [xs[k], us[k]]
        parts.append(xs[n])
        return np.concatenate(parts)

    def solve(
        self, x0: Array, ref: Array, sigma_hat: Array, warm: bool = True, elapsed_s: float | None = None
    ) -> Solution:
        """x0 (nx,), ref (N+1, nx), sigma_hat (6,). The warm start shifts by one step."""
        n = self.N
        p = np.concatenate([x0, ref.reshape(-1), sigma_hat])  # ref row k is column k of the ref parameter
        guess = self._initial_guess(x0) if warm else self._initial_guess_cold(x0)
        args: dict[str, object] = {"x0": guess, "p": p, "lbx": self.lbx, "ubx": self.ubx, "lbg": 0.0, "ubg": 0.0}
        if warm and self._lam_g is not None and self.cfg.solver == "ipopt":
            args["lam_g0"] = self._lam_g
        t0 = time.perf_counter()
        try:
            res = self.solver(**args)
            status = str(self.solver.stats().get("return_status", ""))
            ok = bool(self.solver.stats().get("success", False))
        except RuntimeError as e:  # a solver that throws is a failed solve, never a crash
            return Solution(
                np.tile(self.u_hover, (n, 1)), np.tile(x0, (n + 1, 1)), (time.perf_counter() - t0) * 1e3, False, str(e)
            )
        ms = (time.perf_counter() - t0) * 1e3
        w = np.asarray(res["x"]).ravel()
        if not np.all(np.isfinite(w)):
            return Solution(np.tile(self.u_hover, (n, 1)), np.tile(x0, (n + 1, 1)), ms, False, "non-finite")
        self._guess = w
        self._lam_g = np.asarray(res["lam_g"]).ravel()
        stride = NX + NU
        u = np.array([w[k * stride + NX : (k + 1) * stride] for k in range(n)])
        x = np.array([w[k * stride : k * stride + NX] for k in range(n)] + [w[n * stride :]])
        return Solution(u, x, ms, ok, status)

    def _initial_guess_cold(self, x0: Array) -> Array:
        saved = self._guess
        self._guess = None
        try:
            return self._initial_guess(x0)
        finally:
            self._guess = saved


class GaussNewtonNMPC(_NMPCBase):
    """Gauss-Newton SQP: linearize the rollout of the current inputs, condense the states out
    (delta_X = G delta_U), and solve the box-constrained QP on the N nu inputs.

    Cost residuals: Q^(1/2) (x_k - ref_k) for p, v, omega; sqrt(q_att) (q_k - s q_ref,k) for the
    attitude (s = sign(q . q_ref); 1 - (q . q_ref)^2 ~ |q - s q_ref|^2 near the reference);
    R^(1/2) (u_k - u_hover). The last state is weighted (1 + terminal) Q, as in the NLP.
    """

    def __init__(self, cfg: NMPCSpec, params: VehicleParams) -> None:
        import casadi as cs

        super().__init__(cfg, params)
        n = self.N
        F = self.F
        x0 = cs.MX.sym("x0", NX)
        us = cs.MX.sym("U", NU, n)
        sig = cs.MX.sym("sigma", 6)
        xs = F.mapaccum(n)(x0, us, cs.repmat(sig, 1, n))  # (nx, N): x_1..x_N
        roll = cs.Function("rollout", [x0, us, sig], [xs])
        # the rollout and each step's Jacobians A_k = dF/dx, B_k = dF/du at (x_k, u_k), one call
        x = cs.SX.sym("x", NX)
        u = cs.SX.sym("u", NU)
        s = cs.SX.sym("sigma", 6)
        xn = F(x, u, s)
        fj = cs.Function("FJ", [x, u, s], [cs.jacobian(xn, x), cs.jacobian(xn, u)])
        a_all, b_all = fj.map(n)(cs.horzcat(x0, xs[:, : n - 1]), us, cs.repmat(sig, 1, n))
        # dense (the Jacobians' structural zeros stored as zeros): the buffers below take the
        # results' nonzeros in column-major order
        lin = cs.Function("linearize", [x0, us, sig], [xs, cs.densify(a_all), cs.densify(b_all)])
        # compiled to C (the same operations, bit for bit; controller.casadi_c), else interpreted
        # as SX (expanded: CasADi's virtual machine runs an SX function faster than the MX graph)
        self.functions = "interpreted (compiled: false)"
        if cfg.compiled:
            (c_roll, why_roll), (c_lin, why_lin) = compile_c(roll), compile_c(lin)
            if c_roll is not None and c_lin is not None:
                self._roll, self._lin, self.functions = c_roll, c_lin, "c"
            else:
                self.functions = f"interpreted ({why_roll if c_roll is None else why_lin})"
        if self.functions != "c":
            self._roll, self._lin = roll.expand(), lin.expand()
        # evaluated into numpy buffers (no DM in between: converting the Jacobians' 4420 numbers
        # to numpy took longer than the call; `sampi bench guidance`); the same function, the same bits
        self._roll_buf = _Buffered(self._roll, [(NX,), (n, NU), (6,)], [(n, NX)])
        self._lin_buf = _Buffered(self._lin, [(NX,), (n, NU), (6,)], [(n, NX), (n, NX, NX), (n, NU, NX)])
        rl = np.asarray(cfg.rate_limit_radps)
        self.u_lo = np.tile([0.0, *(-rl)], n)
        self.u_hi = np.tile([params.collective_max_n, *rl], n)
        w_state = np.concatenate([cfg.q_pos, cfg.q_vel, np.full(4, cfg.q_att), cfg.q_rate])
        self.w_state = np.tile(w_state, (n, 1))  # (N, nx) weights of x_1..x_N
        self.w_state[-1] *= 1.0 + cfg.terminal
        self.w_input = np.tile(np.asarray(cfg.r, dtype=float), n)  # (N nu,)
        self._barrier_root = np.sqrt(cfg.barrier_weight) / cfg.constraints.margin_m if cfg.barrier_on else 0.0
        self._u: Array | None = None

    def reset(self) -> None:
        self._u = None

    def _rollout(self, x0: Array, u: Array, sigma: Array) -> Array:
        """States (N+1, nx) of the inputs u (N, nu)."""
        (xs,) = self._roll_buf(x0, u, sigma)
        return np.vstack([x0, xs])

    def _rollout_jac(self, x0: Array, u: Array, sigma: Array) -> tuple[Array, Array]:
        """States (N+1, nx) and G (N nx, N nu) = d(x_1..x_N) / d(u_0..u_{N-1}), condensed from
        the per-step Jacobians."""
        n = self.N
        xs, a_cols, b_cols = self._lin_buf(x0, u, sigma)
        a = a_cols.transpose(0, 2, 1)  # (N, nx, nx): A_k's columns were stored one after another
        b = b_cols.transpose(0, 2, 1)  # (N, nx, nu)
        g = np.zeros((n, NX, n, NU))
        for k in range(n):
            if k > 0:
                g[k, :, :k, :] = np.einsum("ij,jmn->imn", a[k], g[k - 1, :, :k, :])
            g[k, :, k, :] = b[k]
        return np.vstack([x0, xs]), g.reshape(n * NX, n * NU)

    def _residual(self, xs: Array, ref: Array) -> Array:
        """State residuals (N, nx) of x_1..x_N (attitude as q - s q_ref)."""
        e = xs[1:] - ref[1:]
        s = np.sign(np.sum(xs[1:, 6:10] * ref[1:, 6:10], axis=1))
        s[s == 0] = 1.0
        e[:, 6:10] = xs[1:, 6:10] - s[:, None] * ref[1:, 6:10]
        return e

    def _barrier_v(self, xs: Array, ref: Array) -> tuple[Array, Array]:
        """The barrier's arguments v (N, m) of x_1..x_N, scaled by sqrt(weight) / margin_m, and
        their gradients in the positions (N, m, 3) (harness.core.barrier_terms): the barrier's
        residuals are relu of the first, its cost their sum of squares."""
        v, dv = barrier_terms(xs[1:, 0:3], ref[1:, 0:3], self.cfg.constraints)
        return self._barrier_root * v, self._barrier_root * dv

    def _barrier_step(
        self, hess: Array, grad: Array, g_mat: Array, xs: Array, ref: Array, x0: Array, u: Array, sigma: Array
    ) -> Array:
        """The QP's step with the barrier's residuals linearized through the positions' rows of G.
        A residual relu(v) inside its line has no slope, so the QP alone would step across a line
        it does not see (and the line search refuse every step): the rows past their lines at the
        current states and at those of the step are linearized as v + dv G d, which puts the step's
        states on the line (the true cost's line search then judges it). Two QPs at most."""
        n = self.N
        v, dv = self._barrier_v(xs, ref)
        g_pos = g_mat.reshape(n, NX, n * NU)[:, 0:3, :]
        jac = np.einsum("kmi,kij->kmj", dv, g_pos)  # (N, m, N nu)
        rows = v > 0
        lo, hi = self.u_lo - u.ravel(), self.u_hi - u.ravel()
        for _ in range(2):
            j, r = jac[rows], v[rows]
            step = _box_qp(hess + j.T @ j, grad + j.T @ r, lo, hi)
            v_step, _ = self._barrier_v(self._rollout(x0, u + step.reshape(n, NU), sigma), ref)
            more = rows | (v_step > 0)
            if (more == rows).all():
                break
            rows = more
        return step

    def _cost(self, xs: Array, u: Array, ref: Array) -> float:
        e = self._residual(xs, ref)
        du = (u - self.u_hover).ravel()
        cost = float(np.sum(self.w_state * e * e) + np.sum(self.w_input * du * du))
        if self.cfg.barrier_on:
            cost += float(np.sum(np.maximum(self._barrier_v(xs, ref)[0], 0.0) ** 2))
        return cost

    def solve(
        self, x0: Array, ref: Array, sigma_hat: Array, warm: bool = True, elapsed_s: float | None = None
    ) -> Solution:
        """elapsed_s: the time since the last solve, by which its inputs are shifted to warm-start
        this one (default: one horizon step)."""
        n = self.N
        t0 = time.perf_counter()
        if warm and self._u is not None:
            shift = 1.0 if elapsed_s is None else elapsed_s / self.dt_s
            idx = np.clip(np.arange(n) + shift, 0, n - 1)
            grid = np.arange(n)
            u = np.column_stack([np.interp(idx, grid, self._u[:, c]) for c in range(NU)])
        else:
            u = np.tile(self.u_hover, (n, 1))
        try:
            xs, g_mat = self._rollout_jac(x0, u, sigma_hat)
            cost = self._cost(xs, u, ref)
            w = self.w_state.ravel()
            for it in range(self.cfg.gn_iterations):
                if it > 0:
                    xs, g_mat = self._rollout_jac(x0, u, sigma_hat)
                e = self._residual(xs, ref).ravel()
                hess = g_mat.T @ (w[:, None] * g_mat) + np.diag(self.w_input)
                grad = g_mat.T @ (w * e) + self.w_input * (u - self.u_hover).ravel()
                if self.cfg.barrier_on:
                    step = self._barrier_step(hess, grad, g_mat, xs, ref, x0, u, sigma_hat)
                else:
                    step = _box_qp(hess, grad, self.u_lo - u.ravel(), self.u_hi - u.ravel())
                # backtracking on the true cost of the rollout
                alpha, accepted = 1.0, False
                for _ls in range(4):
                    u_try = u + alpha * step.reshape(n, NU)
                    xs_try = self._rollout(x0, u_try, sigma_hat)
                    c_try = self._cost(xs_try, u_try, ref)
                    if np.isfinite(c_try) and c_try <= cost:
                        u, xs, cost, accepted = u_try, xs_try, c_try, True
                        break
                    alpha *= 0.5
                if not accepted:
                    break
        except (RuntimeError, np.linalg.LinAlgError) as exc:
            return Solution(
                np.tile(self.u_hover, (n, 1)),
                np.tile(x0, (n + 1, 1)),
                (time.perf_counter() - t0) * 1e3,
                False,
                str(exc),
            )
        ms = (time.perf_counter() - t0) * 1e3
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(xs))):
            self._u = None
            return Solution(np.tile(self.u_hover, (n, 1)), np.tile(x0, (n + 1, 1)), ms, False, "non-finite")
        self._u = u
        return Solution(u.copy(), xs, ms, True, f"cost {cost:.4g}")


TUBE_EPS_M2 = 1e-12  # the NLP's tube distance is sqrt(|e|^2 + this): differentiable at the tube's centre


def barrier_casadi(p: Any, p_ref: Any, cfg: NMPCSpec) -> Any:
    """The constraints' barrier of the position p against p_ref (CasADi expressions; harness.core.
    constraints' docstring), fmax(v, 0) for relu: the MPPI rollouts' and the Gauss-Newton NMPC's,
    with the tube's distance sqrt(|e|^2 + TUBE_EPS_M2) (1e-6 m off at most; at the centre the
    exact norm's derivative is 0 / 0)."""
    import casadi as cs

    lines = barrier_lines(cfg.constraints)
    b: Any = 0
    if lines["floor_z"] is not None:
        b += cs.fmax(lines["floor_z"] - p[2], 0) ** 2
    if lines["tube_r"] is not None:
        e = p - p_ref
        b += cs.fmax(cs.sqrt(cs.sumsqr(e) + TUBE_EPS_M2) - lines["tube_r"], 0) ** 2
    if lines["box_lo"] is not None:
        for j in range(3):
            b += cs.fmax(lines["box_lo"][j] - p[j], 0) ** 2 + cs.fmax(p[j] - lines["box_hi"][j], 0) ** 2
    return cfg.barrier_weight / cfg.constraints.margin_m**2 * b


class _Buffered:
    """A CasADi function evaluated straight into numpy buffers (`Function.buffer`). CasADi's
    matrices are column-major and a buffer holds a result's nonzeros (so the results are dense),
    so each buffer is the C-order transpose of its argument or result: U (nu, N) is u (N, nu),
    the states (nx, N) arrive as (N, nx), a horzcat of N (nx, m) blocks as (N, m, nx). The results
    are views, overwritten by the next call."""

    def __init__(self, fn: Any, arg_shapes: list[tuple[int, ...]], res_shapes: list[tuple[int, ...]]) -> None:
        self.args = [np.zeros(shape) for shape in arg_shapes]
        self.res = [np.zeros(shape) for shape in res_shapes]
        for i, shape in enumerate(res_shapes):
            assert fn.nnz_out(i) == int(np.prod(shape)), (fn.name(), i)  # dense
        self._buf, self._trigger = fn.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, a.data)
        for i, r in enumerate(self.res):
            self._buf.set_res(i, r.data)

    def __call__(self, *args: Array) -> list[Array]:
        for dst, src in zip(self.args, args, strict=True):
            dst[...] = src
        self._trigger()
        return self.res


def _box_qp(h: Array, g: Array, lo: Array, hi: Array, iters: int = 20) -> Array:
    """min 0.5 d'Hd + g'd s.t. lo <= d <= hi, by a primal active-set method (H positive definite)."""
    n = len(g)
    d = np.clip(np.linalg.solve(h, -g), lo, hi)
    for _ in range(iters):
        grad = h @ d + g
        at_lo = (d <= lo + 1e-12) & (grad > 0)
        at_hi = (d >= hi - 1e-12) & (grad < 0)
        free = ~(at_lo | at_hi)
        if not free.any():
            break
        d_new = d.copy()
        fixed = ~free
        rhs = -g[free] - h[np.ix_(free, fixed)] @ d[fixed]
        d_new[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        d_new = np.clip(d_new, lo, hi)
        if np.allclose(d_new, d, atol=1e-9):
            break
        d = d_new
    assert d.shape == (n,)
    return d


class WarpNMPC:
    """`solver: warp`: controller.nmpc_warp's BatchGaussNewton for one vehicle, on Warp's CPU device,
    behind GaussNewtonNMPC's interface (Warp imported when one is built)."""

    def __init__(self, cfg: NMPCSpec, params: VehicleParams, device: str = "cpu") -> None:
        from controller.nmpc_warp import BatchGaussNewton

        self.cfg = cfg
        self.N = cfg.horizon_steps
        self.dt_s = cfg.horizon_s / cfg.horizon_steps
        self.batch = BatchGaussNewton([cfg], [params], device)
        self.functions = f"warp ({self.batch.device})"

    def reset(self) -> None:
        self.batch.reset()

    def solve(
        self, x0: Array, ref: Array, sigma_hat: Array, warm: bool = True, elapsed_s: float | None = None
    ) -> Solution:
        """As GaussNewtonNMPC.solve (the Warp solver's float32 plan, as float64)."""
        t0 = time.perf_counter()
        self.batch.set_problem(x0[None], ref[None], sigma_hat[None], np.array([int(warm)]),
                               np.array([-1.0 if elapsed_s is None else elapsed_s]))  # fmt: skip
        self.batch.solve()
        u, xs, cost, ok = self.batch.results()
        ms = (time.perf_counter() - t0) * 1e3
        if not ok[0]:
            return Solution(u[0], np.tile(x0, (self.N + 1, 1)), ms, False, "non-finite")
        return Solution(u[0], xs[0], ms, True, f"cost {cost[0]:.4g}")


def make_nmpc(cfg: NMPCSpec, params: VehicleParams) -> GaussNewtonNMPC | NLPNMPC | WarpNMPC:
    if cfg.solver == "warp":
        return WarpNMPC(cfg, params)
    return GaussNewtonNMPC(cfg, params) if cfg.solver == "gn" else NLPNMPC(cfg, params)
