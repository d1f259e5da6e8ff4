"""MPPIEngine: every buffer allocated once; one step is a fixed sequence of kernel launches,
captured once and replayed: a CUDA graph on CUDA, Warp's CPU capture (replayed in C++, which
removes the Python launch overhead: 1.2 ms -> 0.5 ms a step for K=100, L=20) on the CPU.
Per step the host writes the state, the reference, sigma_hat and the guidance into staging
buffers and reads 8 floats back.

Shapes: samples (K, N) vec4, costs (K*L,), mean/var/total/weights (K,), nominal/ustar (N,) vec4,
ref (N+1, nx), states (N+1, nx) of the optimal sequence's rollout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from controller import mppi_kernels as mk
from harness.core import NX, Array, RateLoop, TrackingCost, VehicleParams

CHUNK = 64  # samples per thread in the weighted sum
PVA = 10  # a reference row: position (3), velocity (3), acceleration (3), yaw


@dataclass(frozen=True)
class Sampler:
    """The sampler's sizes and noise: K samples of N steps over horizon_s, L nested rollouts each,
    temperature lam, sensitivity weight gamma, Sigma_w (6 variances over [dfz, dtx, dty, dtz, dfx,
    dfy], acceleration units), input noise std sigma_u (4,) and its AR(1) correlation."""

    samples: int
    rollouts: int
    horizon_steps: int
    horizon_s: float
    substeps: int
    lam: float
    gamma: float
    sigma_w: tuple[float, ...]
    sigma_u: tuple[float, ...]
    noise_corr: float = 0.0


class MPPIEngine:
    def __init__(
        self,
        samples: int,
        rollouts: int,
        horizon_steps: int,
        model: mk.Model,
        cost: mk.Cost,
        sampling: mk.Sampling,
        lam: float,
        gamma: float,
        seed: int,
        device: str = "cpu",
        shift: float = 1.0,
    ) -> None:
        self.K, self.L, self.N = samples, rollouts, horizon_steps
        self.device = wp.get_device(device)
        self.model, self.cost, self.sampling = model, cost, sampling
        self.lam, self.gamma = float(lam), float(gamma)
        self.shift = float(min(max(shift, 0.0), 1.0))
        self.seed0 = int(seed)
        d = self.device
        K, L, N = self.K, self.L, self.N
        u_ref = np.array(cost.u_ref, dtype=np.float32)
        self._u_ref = u_ref
        # device buffers
        # every per-step input in one buffer, so that CUDA copies it in one transfer:
        # [aux (N nu) | x0 (nx) | ref_pva ((N+1) 10) | sigma_hat (6) | use_aux (1)]
        sizes = {"aux": N * 4, "x0": NX, "ref_pva": (N + 1) * PVA, "sigma": 6, "use_aux": 1}
        offsets, at = {}, 0
        for key, size in sizes.items():
            offsets[key] = at
            at += size
        self.inputs = wp.zeros(at, dtype=float, device=d)

        def view(key: str, shape: int | tuple[int, ...], dtype: object = float) -> wp.array:
            return wp.array(ptr=self.inputs.ptr + 4 * offsets[key], shape=shape, dtype=dtype, device=d)

        self.aux = view("aux", N, wp.vec4)
        self.x0 = view("x0", NX)
        self.ref_pva = view("ref_pva", (N + 1, PVA))
        self.ref = wp.zeros((N + 1, NX), dtype=float, device=d)  # filled by reference_kernel
        self.sigma_hat = view("sigma", 6)
        self.use_aux = view("use_aux", 1)
        self.seed: wp.array = wp.array([self.seed0], dtype=int, device=d)
        self.nominal: wp.array = wp.array(np.tile(u_ref, (N, 1)), dtype=wp.vec4, device=d)
        self.samples = wp.zeros((K, N), dtype=wp.vec4, device=d)
        self.costs = wp.zeros(K * L, dtype=float, device=d)
        self.w_f = wp.zeros((L, N), dtype=wp.vec3, device=d)
        self.w_t = wp.zeros((L, N), dtype=wp.vec3, device=d)
        self.mean = wp.zeros(K, dtype=float, device=d)
        self.var = wp.zeros(K, dtype=float, device=d)
        self.total = wp.zeros(K, dtype=float, device=d)
        self.weights = wp.zeros(K, dtype=float, device=d)
        self.min_cost = wp.zeros(1, dtype=float, device=d)
        self.wsum = wp.zeros(1, dtype=float, device=d)
        self.usum = wp.zeros(N, dtype=wp.vec4, device=d)
        self.ustar = wp.zeros(N, dtype=wp.vec4, device=d)
        self.states = wp.zeros((N + 1, NX), dtype=float, device=d)
        self.out = wp.zeros(8, dtype=float, device=d)
        self.chunks = math.ceil(K / CHUNK)
        # host staging: pinned host buffers on CUDA; on the CPU the device buffers themselves
        if d.is_cuda:
            self.h_inputs = wp.zeros(at, dtype=float, device="cpu", pinned=True)
            self.h_out = wp.zeros(8, dtype=float, device="cpu", pinned=True)
        else:
            self.h_inputs, self.h_out = self.inputs, self.out
        inp = self.h_inputs.numpy()
        self._aux_np = inp[offsets["aux"] : offsets["aux"] + N * 4].reshape(N, 4)
        self._x0_np = inp[offsets["x0"] : offsets["x0"] + NX]
        self._ref_np = inp[offsets["ref_pva"] : offsets["ref_pva"] + (N + 1) * PVA].reshape(N + 1, PVA)
        self._sigma_np = inp[offsets["sigma"] : offsets["sigma"] + 6]
        self._use_aux_np = inp[offsets["use_aux"] : offsets["use_aux"] + 1]
        self._out_np = self.h_out.numpy()
        self.graph: wp.Graph | None = None
        self._steps = 0

    @classmethod
    def build(
        cls,
        cfg: Sampler,
        cost_w: TrackingCost,
        rate: RateLoop,
        params: VehicleParams,
        device: str,
        seed: int,
        control_dt_s: float | None = None,
    ) -> MPPIEngine:
        """control_dt_s: the control period, which sets how far the nominal shifts each step
        (default: one horizon step, as in Eq. 7)."""
        dt = cfg.horizon_s / cfg.horizon_steps
        model = mk.Model()
        model.mass = params.mass_kg
        model.inv_mass = 1.0 / params.mass_kg
        model.inertia = wp.vec3(*params.inertia_kgm2)
        model.inv_inertia = wp.vec3(*(1.0 / params.inertia))
        model.drag = wp.vec3(*params.drag_n_per_mps)
        model.drag_isotropic = int(max(params.drag_n_per_mps) == min(params.drag_n_per_mps))
        model.gravity = params.gravity_mps2
        model.dt = dt
        model.substeps = cfg.substeps
        model.inv_inertia_gain = wp.vec3(*(1.0 / (params.inertia * np.asarray(rate.rate_gain))))
        model.rate_decay = wp.vec3(*np.exp(-np.asarray(rate.rate_gain) * dt / cfg.substeps))
        cost = mk.Cost()
        cost.q_pos = wp.vec3(*cost_w.q_pos)
        cost.q_vel = wp.vec3(*cost_w.q_vel)
        cost.q_att = cost_w.q_att
        cost.q_rate = wp.vec3(*cost_w.q_rate)
        cost.r = wp.vec4(*cost_w.r)
        cost.terminal = cost_w.terminal
        cost.u_ref = wp.vec4(params.hover_thrust_n, 0.0, 0.0, 0.0)
        smp = mk.Sampling()
        smp.sigma = wp.vec4(*cfg.sigma_u)
        rl = rate.rate_limit_radps
        smp.lo = wp.vec4(0.0, -rl[0], -rl[1], -rl[2])
        smp.hi = wp.vec4(params.collective_max_n, rl[0], rl[1], rl[2])
        # Sigma_w is over the disturbance accelerations (L1Quad's sigma units): m/s^2 for the
        # forces, rad/s^2 for the torques; the rollouts add it as a force (N) and torque (N m).
        dfz, dtx, dty, dtz, dfx, dfy = (math.sqrt(v) for v in cfg.sigma_w)
        jx, jy, jz = params.inertia_kgm2
        smp.w_std_f = wp.vec3(dfx * params.mass_kg, dfy * params.mass_kg, dfz * params.mass_kg)
        smp.w_std_t = wp.vec3(dtx * jx, dty * jy, dtz * jz)
        smp.noise_on = 1 if cfg.rollouts > 1 else 0
        smp.corr = cfg.noise_corr
        shift = (control_dt_s or dt) / dt
        return cls(
            cfg.samples, cfg.rollouts, cfg.horizon_steps, model, cost, smp, cfg.lam, cfg.gamma, seed, device, shift
        )

    # --- the step -----------------------------------------------------------------------------

    def reset(self) -> None:
        """Nominal back to hover and the seed back to its start: a reset engine repeats itself."""
        self.nominal.assign(np.tile(self._u_ref, (self.N, 1)))
        self.seed.assign(np.array([self.seed0], dtype=np.int32))
        self._use_aux_np[0] = 0.0

    def _launch_all(self) -> None:
        d = self.device
        K, L, N = self.K, self.L, self.N
        if d.is_cuda:
            wp.copy(self.inputs, self.h_inputs)
        wp.launch(
            mk.reference_kernel, dim=N + 1, inputs=[self.ref_pva, self.model.gravity], outputs=[self.ref], device=d
        )
        wp.launch(
            mk.sample_kernel,
            dim=K,
            inputs=[self.nominal, self.aux, self.use_aux, self.seed, self.sampling, L],
            outputs=[self.samples],
            device=d,
        )
        if self.sampling.noise_on:
            wp.launch(
                mk.disturbance_kernel,
                dim=(L, N),
                inputs=[self.seed, self.sampling],
                outputs=[self.w_f, self.w_t],
                device=d,
            )
        self._launch_rollouts(0, K * L)
        self._launch_weights(stats=True)
        wp.launch(
            mk.weighted_sum_kernel,
            dim=(self.chunks, N),
            inputs=[self.weights, self.samples, CHUNK],
            outputs=[self.usum],
            device=d,
        )
        wp.launch(
            mk.finalize_kernel,
            dim=N,
            inputs=[self.wsum, self.usum, self.cost, self.shift],
            outputs=[self.ustar, self.nominal],
            device=d,
        )
        wp.launch(
            mk.nominal_rollout_kernel,
            dim=1,
            inputs=[self.x0, self.ustar, self.sigma_hat, self.min_cost, self.model],
            outputs=[self.out, self.states],
            device=d,
        )
        wp.launch(mk.advance_seed_kernel, dim=1, inputs=[], outputs=[self.seed], device=d)
        if d.is_cuda:
            wp.copy(self.h_out, self.out)

    def _launch_rollouts(self, offset: int, count: int) -> None:
        """Rollouts [offset, offset + count) of the K*L."""
        wp.launch(
            mk.rollout_kernel,
            dim=count,
            inputs=[
                self.x0, self.ref, self.samples, self.sigma_hat, self.w_f, self.w_t,
                self.model, self.cost, self.sampling, self.L, offset,
            ],
            outputs=[self.costs],
            device=self.device,
        )  # fmt: skip

    def _launch_weights(self, stats: bool) -> None:
        d = self.device
        if stats:
            wp.launch(
                mk.stats_kernel,
                dim=self.K,
                inputs=[self.costs, self.L, self.gamma],
                outputs=[self.mean, self.var, self.total],
                device=d,
            )
        wp.launch(mk.reset_kernel, dim=self.N, inputs=[], outputs=[self.min_cost, self.wsum, self.usum], device=d)
        wp.launch(mk.min_kernel, dim=self.K, inputs=[self.total], outputs=[self.min_cost], device=d)
        wp.launch(
            mk.weights_kernel,
            dim=self.K,
            inputs=[self.total, self.min_cost, self.lam],
            outputs=[self.weights, self.wsum],
            device=d,
        )

    @staticmethod
    def pva(pos_w_m: Array, vel_w_mps: Array, acc_w_mps2: Array, yaw_rad: Array) -> Array:
        """A reference (N+1, 10) for step(): positions, velocities, accelerations (N+1, 3), yaws."""
        return np.column_stack([pos_w_m, vel_w_mps, acc_w_mps2, yaw_rad])

    def step(self, x0: Array, ref: Array, sigma_hat: Array, aux: Array | None) -> Array:
        """One MPPI step. x0 (nx,), ref (N+1, 10) from pva(), sigma_hat (6,), aux (N, nu) or None.
        Returns (8,): [f_T, tau (3), omega_cmd (3), min J_total]."""
        self._x0_np[:] = x0
        self._ref_np[:] = ref
        self._sigma_np[:] = sigma_hat
        if aux is None:
            self._use_aux_np[0] = 0
        else:
            self._aux_np[:] = aux
            self._use_aux_np[0] = 1
        # captured once (a CUDA graph on CUDA, Warp's CPU capture on the CPU), after the first
        # step has loaded the modules; replayed every step after
        if self.graph is None and self._steps > 0:
            with wp.ScopedCapture(device=self.device) as capture:
                self._launch_all()
            self.graph = capture.graph
        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            self._launch_all()
        if self.device.is_cuda:
            wp.synchronize_device(self.device)
        self._steps += 1
        return self._out_np.copy()

    # --- for tests and diagnostics (public; not on the control path) ---------------------------

    def run_rollouts(self) -> None:
        """Launch the rollout kernel alone over all K*L rollouts and wait for it."""
        self._launch_rollouts(0, self.K * self.L)
        wp.synchronize_device(self.device)

    def replay(self) -> None:
        """Replay the captured step (graph) alone and wait for it (the last inputs again)."""
        if self.graph is None:
            self._launch_all()
        else:
            wp.capture_launch(self.graph)
        wp.synchronize_device(self.device)

    def buffer_bytes(self) -> int:
        """Bytes of the engine's device buffers."""
        return sum(v.capacity for v in vars(self).values() if isinstance(v, wp.array) and v.device == self.device)

    def rollout_model_steps(self) -> int:
        """Model integration steps a control step: K L N substeps."""
        return self.K * self.L * self.N * int(self.model.substeps)

    def snapshot(self) -> dict[str, Array]:
        """Copies of the last step's samples (K, N, 4), rollout costs (K*L,) and weights (K,)."""
        return {
            "samples": self.samples.numpy().copy(),
            "costs": self.costs.numpy().copy(),
            "weights": self.weights.numpy().copy(),
        }

    def weights_of(self, total_costs: Array) -> Array:
        """Normalized Eq. (6) weights (K,) for given J_total (K,)."""
        self.total.assign(np.asarray(total_costs, dtype=np.float32))
        self._launch_weights(stats=False)
        wp.launch(
            mk.normalize_weights_kernel, dim=self.K, inputs=[self.wsum], outputs=[self.weights], device=self.device
        )
        return self.weights.numpy().astype(float)

    def stats_of(self, costs: Array) -> tuple[Array, Array, Array]:
        """Eq. (12)-(13) for given J^{k,l} (K*L,): mean, variance, total, each (K,)."""
        self.costs.assign(np.asarray(costs, dtype=np.float32))
        wp.launch(
            mk.stats_kernel,
            dim=self.K,
            inputs=[self.costs, self.L, self.gamma],
            outputs=[self.mean, self.var, self.total],
            device=self.device,
        )
        return self.mean.numpy().astype(float), self.var.numpy().astype(float), self.total.numpy().astype(float)

    def optimal_states(self) -> Array:
        """(N+1, nx) rollout of the last optimal sequence."""
        return self.states.numpy().astype(float)

    def optimal_sequence(self) -> Array:
        """(N, nu) the last U*."""
        return self.ustar.numpy().astype(float)
