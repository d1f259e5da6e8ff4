"""MPPIEngine: every buffer allocated once; one step is a fixed sequence of kernel launches,
captured once and replayed: a CUDA graph on CUDA, Warp's CPU capture (replayed in C++, which
removes the Python launch overhead) on the CPU.

The whole control step is on the device: the host writes one float64 input buffer (state,
reference, guidance; one copy on CUDA) and reads one float64 output (the command, the
rate-filtered command, the rate loop's torque, sigma_hat, min J, the L1 input augmentation's
command). The L1 observer, the rate filter and the input augmentation are in the captured step
(the observer in prepare_kernel, or in post_kernel when prepare_rollout_kernel runs; the rest in
post_kernel), in float64 with the host implementations' operations, so either
device gives controller/l1_observer.py's and controller/l1_augment.py's numbers.

A step is four launches: prepare_kernel (the inputs, the observer, the reference states, the
disturbances w), sample_kernel, rollout_kernel, post_kernel (one block: the statistics, the
weights, the weighted sum, U*, the optimal rollout and the command). On CUDA the sampling is in
the rollout launch (sample_rollout_kernel), and the input copy before and the output copy after
make five graph nodes. With Launches' fused_prepare and mapped_output it is the input copy, then
prepare_rollout_kernel (each rollout's thread reads the inputs,
computes the observer's sigma_hat and its reference rows and disturbances, draws its sample and
rolls it out; post_kernel's last lane stores the observer's update), then post_kernel, which
stores the output straight into mapped pinned host memory: three graph nodes. On CUDA with K >
POST_ONE_BLOCK_MAX_K the one block is slow (measured: 105 us for K = 5000, a lane taking 20
samples in turn), so post_kernel's work runs over blocks of POST_BLOCK_MAX samples in three
launches (partials_kernel, block_weights_kernel, combine_kernel): two graph nodes more.

On the CPU the samples are split into ranges (two for each of `cpu_threads` threads; default two
threads where the process may use two cores); each range's sampling and rollouts
(controller/mppi_lanes.py: eight samples, then eight rollouts, a thread in the vector registers)
is its own captured graph, replayed by whichever thread is free (Warp releases the GIL in CPU
replays). Every sample and rollout is computed as in one launch, bit for bit; the lanes samples
and costs are sample_kernel's and rollout_kernel's bit for bit (one rollout step, one stage cost:
mppi_kernels.rollout_step).

Shapes: samples (K, N) vec4, costs (K*L,), mean/var/total/weights (K,), nominal/ustar (N,) vec4,
ref (N+1, nx), states (N+1, nx) of the optimal sequence's rollout.
"""

from __future__ import annotations

import functools
import math
import os
import platform
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import warp as wp

from controller import mppi_kernels as mk
from controller import mppi_lanes
from controller.l1_augment import L1InputAugmentation
from controller.l1_observer import L1Config, L1Observer
from controller.mppi_launches import Launches, early_output_host
from harness.core import NX, Array, Constraints, RateLoop, TrackingCost, VehicleParams, barrier_lines, lowpass_alpha

CHUNK = 64  # CPU: samples a partial sum in the weighted sum
# CUDA: threads of post_kernel's one block and of the partials' blocks (512 asks for too many registers)
POST_BLOCK_MAX = 256
# CUDA: the largest K for post_kernel's one block. Measured on an H100 (BENCHMARKS.md, launch by
# launch with their timing overhead): the one block took 28 us for K = 100 against about 70 for
# the grid-wide launches before the block partials, and 105 us for K = 5000 (256 lanes, 20
# samples each) against about 95. 1024 lies between; the crossing itself is not measured.
POST_ONE_BLOCK_MAX_K = 1024
EARLY_OUTPUT_TIMEOUT_S = 5.0  # early_output: how long a step may take before it is an error
CHUNKS_PER_THREAD = 2  # CPU: sample ranges per thread, taken by whichever thread is free
PVA = 10  # a reference row: position (3), velocity (3), acceleration (3), yaw
Op = Callable[[], None]


@dataclass(frozen=True)
class Sampler:
    """The sampler's sizes and noise: K samples of N steps over horizon_s, L nested rollouts each,
    temperature lam, sensitivity weight gamma, Sigma_w (6 variances over [dfz, dtx, dty, dtz, dfx,
    dfy], acceleration units), input noise std sigma_u (4,) and its AR(1) correlation. The nested
    rollouts' model uncertainty (L > 1; every std 0 by default: none), each rollout's own draw,
    common to every sample: thrust_gain_std (fraction: the vehicle makes 1 + g times the commanded
    collective thrust), mass_std (fraction: its mass is the vehicle's times 1 + mu),
    rate_w_std_radps (3,) (rad/s: a rate-tracking disturbance added to the commanded body rates),
    delay_std_s (s: an input delay around the compensated one, mppi_kernels.model_input), held per
    rollout over the horizon or a random walk along it (uncertainty_process; the stds are then
    the walk's at the horizon's end)."""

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
    spread_tau: float | None = None  # None: Eq. (6) on the raw cost; see MPPIEngine
    scale_quantile: float | None = None  # with spread_tau, None: the spread's scale; in (0, 1): the robust scale's
    thrust_gain_std: float = 0.0
    mass_std: float = 0.0
    rate_w_std_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_std_s: float = 0.0
    uncertainty_process: Literal["held", "walk"] = "held"

    @property
    def uncertain(self) -> bool:
        """Whether the nested rollouts carry a model uncertainty (L > 1 and a std above 0)."""
        stds = (self.thrust_gain_std, self.mass_std, *self.rate_w_std_radps, self.delay_std_s)
        return self.rollouts > 1 and any(v > 0 for v in stds)


def default_cpu_threads() -> int:
    """Two where this process may run on two cores or more, else one."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return 2 if cores >= 2 else 1


class _Round:
    """One parallel section: jobs claimed one at a time by whichever thread is free (the caller
    and the helpers), so a helper that the OS does not run in time only leaves its share to the
    caller instead of stalling the step. `finished` is held until the last job is done (a lock,
    not an Event a job: a section is two of them a control step)."""

    def __init__(self, jobs: list[Op]) -> None:
        self.jobs = jobs
        self.next = 0
        self.left = len(jobs)
        self.lock = threading.Lock()
        self.finished = threading.Lock()
        self.finished.acquire()
        self.error: BaseException | None = None

    def work(self) -> None:
        while True:
            with self.lock:
                i = self.next
                if i >= len(self.jobs):
                    return
                self.next = i + 1
            try:
                self.jobs[i]()
            except BaseException as e:  # handed to the caller
                self.error = e
            finally:
                with self.lock:
                    self.left -= 1
                    last = self.left == 0
                if last:
                    self.finished.release()

    def wait(self) -> None:
        """Until every job is done (by whichever thread)."""
        self.finished.acquire()


class _Helper:
    """A thread that works on the rounds it is handed (CPU graph replays, which release the GIL).
    Process-wide: engines share them, one parallel section at a time (_SECTION)."""

    def __init__(self) -> None:
        self._rounds: queue.SimpleQueue[_Round] = queue.SimpleQueue()
        threading.Thread(target=self._loop, name="sampi-mppi-helper", daemon=True).start()

    def _loop(self) -> None:
        while True:
            self._rounds.get().work()

    def start(self, rnd: _Round) -> None:
        self._rounds.put(rnd)


_HELPERS: list[_Helper] = []
_SECTION = threading.Lock()


def _helpers(n: int) -> list[_Helper]:
    while len(_HELPERS) < n:
        _HELPERS.append(_Helper())
    return _HELPERS[:n]


def _run_ops(ops: list[Op]) -> None:
    for op in ops:
        op()


def run_parallel(jobs: list[Op], threads: int | None = None) -> None:
    """The jobs on the calling thread and threads - 1 helpers (default: one thread a job), each
    taking the next job when free; returns when all are done."""
    n = min(len(jobs), threads or len(jobs))
    if n <= 1:
        for job in jobs:
            job()
        return
    with _SECTION:
        rnd = _Round(jobs)
        for h in _helpers(n - 1):
            h.start(rnd)
        rnd.work()
        rnd.wait()
        if rnd.error is not None:
            raise rnd.error


class VehicleBuffers:
    """One vehicle's device buffers (those the kernels' structs Rollouts, StepEnd and HostIo
    name) and its fixed parameters: MPPIEngine's for its one vehicle, and each vehicle's of a
    batch (controller.mppi_batch), so that both run the kernels of mppi_kernels over the same
    buffers. Arguments as MPPIEngine's."""

    def __init__(
        self, samples: int, rollouts: int, horizon_steps: int, model: mk.Model, cost: mk.Cost,
        sampling: mk.Sampling, lam: float, gamma: float, seed: int, device: str, shift: float,
        host_par: Array | None, hover_thrust_n: float, spread_tau: float | None, scale_quantile: float | None,
    ) -> None:  # fmt: skip
        self.K, self.L, self.N = samples, rollouts, horizon_steps
        self.device = wp.get_device(device)
        self.model, self.cost, self.sampling = model, cost, sampling
        self.lam, self.gamma = float(lam), float(gamma)
        self.spread_tau = None if spread_tau is None else float(spread_tau)
        if scale_quantile is not None and not 0.0 < scale_quantile < 1.0:
            raise ValueError(f"scale_quantile must lie in (0, 1) (got {scale_quantile})")
        self.scale_quantile = None if scale_quantile is None else float(scale_quantile)
        self.shift = float(min(max(shift, 0.0), 1.0))
        self.seed0 = int(seed)
        self.hover_thrust_n = float(hover_thrust_n)
        d = self.device
        K, L, N = self.K, self.L, self.N
        u_ref = np.array(cost.u_ref, dtype=np.float32)
        self._u_ref = u_ref
        # every per-step input in one float64 buffer, so that CUDA copies it in one transfer:
        # [aux (N nu) | x0 (nx) | ref_pva ((N+1) 10) | sigma (6) | use_aux (1) | observe (1)
        # [... | ticket (1): the step's number, which the kernels store into `done` after the output]
        sizes = {"aux": N * 4, "x0": NX, "ref_pva": (N + 1) * PVA, "sigma": 6, "use_aux": 1, "observe": 1, "ticket": 1}
        self._at: dict[str, int] = {}
        at = 0
        for key, size in sizes.items():
            self._at[key] = at
            at += size
        self.inputs = wp.zeros(at, dtype=wp.float64, device=d)
        # the float32 inputs of the rollouts (unpack_kernel, observer_kernel)
        self.aux = wp.zeros(N, dtype=wp.vec4, device=d)
        self.x0 = wp.zeros(NX, dtype=float, device=d)
        self.sigma_hat = wp.zeros(6, dtype=float, device=d)
        self.use_aux = wp.zeros(1, dtype=float, device=d)
        self.ref = wp.zeros((N + 1, NX), dtype=float, device=d)  # filled by prepare_kernel (reference_row)
        par: Array = np.zeros(mk.PAR_SIZE) if host_par is None else np.asarray(host_par, dtype=np.float64)
        self.par: wp.array = wp.array(par, dtype=wp.float64, device=d)
        self.obs = wp.zeros(mk.OBS_SIZE, dtype=wp.float64, device=d)
        self.out64 = wp.zeros(mk.OUT_SIZE, dtype=wp.float64, device=d)
        self.seed: wp.array = wp.array(mk.seed_words(self.seed0), dtype=int, device=d)
        self.nominal: wp.array = wp.array(np.tile(u_ref, (N, 1)), dtype=wp.vec4, device=d)
        self.samples = wp.zeros((K, N), dtype=wp.vec4, device=d)
        self.costs = wp.zeros(K * L, dtype=float, device=d)
        self.w_f = wp.zeros((L, N), dtype=wp.vec3, device=d)
        self.w_t = wp.zeros((L, N), dtype=wp.vec3, device=d)
        # the rollouts' model uncertainty (mppi_kernels.uncertainty_of), only read when it is on
        unc = (L, N) if sampling.unc_on else (1, 1)
        self.w_k = wp.zeros(unc, dtype=wp.vec3, device=d)
        self.w_r = wp.zeros(unc, dtype=wp.vec3, device=d)
        self.u_before = wp.zeros(1, dtype=wp.vec4, device=d)  # the step's u_{-1}: the last step's U*_0
        self.mean = wp.zeros(K, dtype=float, device=d)
        self.var = wp.zeros(K, dtype=float, device=d)
        self.total = wp.zeros(K, dtype=float, device=d)
        self.weights = wp.zeros(K, dtype=float, device=d)
        self.min_cost = wp.zeros(1, dtype=float, device=d)
        self.wsum = wp.zeros(1, dtype=float, device=d)
        self.scale = wp.zeros(1, dtype=float, device=d)
        self.usum = wp.zeros(N, dtype=wp.vec4, device=d)
        self.ustar = wp.zeros(N, dtype=wp.vec4, device=d)
        self.states = wp.zeros((N + 1, NX), dtype=float, device=d)
        self.out = wp.zeros(8, dtype=float, device=d)
        self.done = wp.zeros(1, dtype=wp.float64, device=d)  # early_output's ticket word

    def _structs(self, signal_done: int) -> None:
        """The kernels' structs over the buffers (built once the buffers are final: MPPIEngine's
        mapped output replaces out64 and done first); signal_done: HostIo's."""
        # the kernels' two structs, over the buffers above (the same arrays: a buffer is written in
        # place, never replaced) and the model, cost and sampling (copied: fixed for the engine)
        self.rollouts = mk.Rollouts()
        ro = self.rollouts
        ro.nominal, ro.aux, ro.use_aux, ro.seed = self.nominal, self.aux, self.use_aux, self.seed
        ro.x0, ro.ref, ro.sigma_hat, ro.w_f, ro.w_t = self.x0, self.ref, self.sigma_hat, self.w_f, self.w_t
        ro.w_k, ro.w_r, ro.ustar, ro.u_before = self.w_k, self.w_r, self.ustar, self.u_before
        ro.samples, ro.costs = self.samples, self.costs
        ro.m, ro.c, ro.smp, ro.L = self.model, self.cost, self.sampling, self.L
        self.end = mk.StepEnd()
        se = self.end
        se.gamma, se.lam, se.shift = self.gamma, self.lam, self.shift
        se.spread_tau = self.spread_tau if self.spread_tau is not None else 0.0
        se.use_spread = int(self.spread_tau is not None)
        se.scale_quantile = self.scale_quantile or 0.0
        se.mean, se.var, se.total, se.weights = self.mean, self.var, self.total, self.weights
        se.min_cost, se.wsum, se.usum, se.ustar = self.min_cost, self.wsum, self.usum, self.ustar
        se.scale = self.scale
        se.out, se.states = self.out, self.states
        self.io = mk.HostIo()
        self.io.inputs = self.inputs
        self.io.x_at, self.io.ref_at, self.io.sigma_at = self._at["x0"], self._at["ref_pva"], self._at["sigma"]
        self.io.use_aux_at, self.io.observe_at = self._at["use_aux"], self._at["observe"]
        self.io.par, self.io.obs, self.io.out64 = self.par, self.obs, self.out64
        self.io.signal_done, self.io.ticket_at, self.io.done = signal_done, self._at["ticket"], self.done

    def post_layout(self) -> tuple[int, int]:
        """post_kernel's block and its weighted sum's chunk (samples a partial sum)."""
        K, N = self.K, self.N
        # the block: on CUDA a lane per sample up to POST_BLOCK_MAX (at least two warps: the end
        # of the step runs the optimal rollout on the second); on the CPU one lane
        block = min(POST_BLOCK_MAX, max(64, 32 * math.ceil(K / 32))) if self.device.is_cuda else 1
        # (a tile reduction synchronizes the block, the kernels' barriers, only with two warps or more)
        assert block >= 64 or not self.device.is_cuda
        # the chunks: on CUDA enough for a (row, chunk) pair a lane, on the CPU CHUNK
        chunk = math.ceil(K / max(1, block // N)) if self.device.is_cuda else CHUNK
        return block, chunk

    def prepare_threads(self) -> int:
        """prepare_kernel's threads: nx inputs, the N + 1 reference rows, (with w) the L N disturbances."""
        return max(13, self.N + 1, self.L * self.N if self.sampling.noise_on else 0)

    def buffer_bytes(self) -> int:
        """Bytes of the device buffers."""
        return sum(v.capacity for v in vars(self).values() if isinstance(v, wp.array) and v.device == self.device)

    def reset_buffers(self, state: Array | None = None) -> None:
        """The nominal and the last U* back to hover, the seed to its start, the observer's state
        (at the state, when given: MPPIEngine.reset)."""
        self.nominal.assign(np.tile(self._u_ref, (self.N, 1)))
        self.ustar.assign(np.tile(self._u_ref, (self.N, 1)))  # u_{-1} of the rollouts' input delay: hover
        self.seed.assign(np.array(mk.seed_words(self.seed0), dtype=np.int32))
        obs = np.zeros(mk.OBS_SIZE)
        obs[mk.OBS_THRUST] = self.hover_thrust_n
        if state is not None:
            x = np.asarray(state, dtype=np.float64)
            obs[mk.OBS_VHAT : mk.OBS_VHAT + 3] = x[3:6]
            obs[mk.OBS_WHAT : mk.OBS_WHAT + 3] = x[10:13]
            obs[mk.OBS_PREV : mk.OBS_PREV + NX] = x
            obs[mk.OBS_HAVE] = 1.0
            obs[mk.OBS_RATE_F : mk.OBS_RATE_F + 3] = x[10:13]
        self.obs.assign(obs)


class MPPIEngine(VehicleBuffers):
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
        host_par: Array | None = None,
        hover_thrust_n: float = 0.0,
        cpu_threads: int | None = None,
        spread_tau: float | None = None,
        launches: Launches | None = None,
        scale_quantile: float | None = None,
    ) -> None:
        """spread_tau: None, Eq. (6) on the raw cost; else on the normalized cost, each step's
        cost over a cost scale, at the temperature 1 / spread_tau: scale_quantile None, the
        spread (the average sample's excess of J_total is spread_tau temperatures); in (0, 1), the
        robust scale (the scale_quantile-quantile of the samples' excess of J-bar, which gamma
        does not move, is spread_tau temperatures). launches: how the step is launched
        (controller.mppi_launches.Launches; default: the device's).
        host_par: the float64 parameters of the observer and the command (mk.PAR_*; zeros:
        no observer estimates are asked for, no rate filter); hover_thrust_n: the thrust the
        observer is told was applied before the first step."""
        super().__init__(
            samples, rollouts, horizon_steps, model, cost, sampling, lam, gamma, seed, device, shift, host_par,
            hover_thrust_n, spread_tau, scale_quantile,
        )  # fmt: skip
        d = self.device
        K, N = self.K, self.N
        at = self.inputs.shape[0]
        self.post_block, self.post_chunk = self.post_layout()
        self.combine_block = 64 if self.device.is_cuda else 1  # two warps (finish_lanes)
        cuda = self.device.is_cuda
        self.launches = (launches or Launches()).resolved(cuda, cuda and K > POST_ONE_BLOCK_MAX_K)
        self.fused_sampling = bool(self.launches.fused_sampling)
        self.fused_prepare = bool(self.launches.fused_prepare)
        self.post_partials = bool(self.launches.post_partials)
        self.mapped_output = bool(self.launches.mapped_output)
        self.early_output = bool(self.launches.early_output)
        if self.early_output and not early_output_host():
            # x86 keeps the host's loads in order (the ticket, then the output); an Arm host (the
            # Jetson) would need an acquire load, which numpy's reads are not
            raise ValueError(f"early_output is only for x86-64 hosts (this is {platform.machine()})")
        n_chunks = 1 if self.post_partials else math.ceil(K / self.post_chunk)  # post_kernel's scratch
        self.chunk_u = wp.zeros((n_chunks, N), dtype=wp.vec4, device=d)
        # the partials' blocks: POST_BLOCK_MAX samples each on CUDA, one on the CPU (block width 1)
        self.part_block = POST_BLOCK_MAX if cuda else 1
        n_parts = math.ceil(K / self.part_block) if self.post_partials else 1
        self.part_min = wp.zeros(n_parts, dtype=float, device=d)
        self.part_sum = wp.zeros(n_parts, dtype=float, device=d)
        self.part_w = wp.zeros(n_parts, dtype=float, device=d)
        self.part_u = wp.zeros((n_parts, N), dtype=wp.vec4, device=d)
        # host staging: pinned host buffers on CUDA; on the CPU the device buffers themselves
        # early_output's ticket word (the kernels store it only then; in host memory with mapped_output)
        self.h_done = self.done
        if d.is_cuda:
            self.h_inputs = wp.zeros(at, dtype=wp.float64, device="cpu", pinned=True)
            self.h_out = wp.zeros(mk.OUT_SIZE, dtype=wp.float64, device="cpu", pinned=True)
            self.h_obs = wp.zeros(mk.OBS_SIZE, dtype=wp.float64, device="cpu", pinned=True)
            if self.mapped_output:
                self.h_done = wp.zeros(1, dtype=wp.float64, device="cpu", pinned=True)
                # pinned host memory is mapped at the same address on the device (CUDA's unified
                # addressing): the kernels store the output there (command(): stores only)
                self.out64 = wp.array(ptr=self.h_out.ptr, dtype=wp.float64, shape=mk.OUT_SIZE, device=d)
                self.done = wp.array(ptr=self.h_done.ptr, dtype=wp.float64, shape=1, device=d)
        else:
            self.h_inputs, self.h_out, self.h_obs = self.inputs, self.out64, self.obs
        self._structs(int(self.early_output))
        self._done_np = self.h_done.numpy() if self.early_output else np.zeros(1)
        self._ticket = 0
        inp = self.h_inputs.numpy()
        self._in_np = inp
        self._aux_np = inp[self._at["aux"] : self._at["aux"] + N * 4].reshape(N, 4)
        self._x0_np = inp[self._at["x0"] : self._at["x0"] + NX]
        self._ref_np = inp[self._at["ref_pva"] : self._at["ref_pva"] + (N + 1) * PVA].reshape(N + 1, PVA)
        self._sigma_np = inp[self._at["sigma"] : self._at["sigma"] + 6]
        self._out_np = self.h_out.numpy()
        self._obs_np = self.h_obs.numpy()
        # the CPU split: sample ranges [k0, k1), one a thread
        threads = 1 if d.is_cuda or self.fused_prepare else max(1, min(cpu_threads or default_cpu_threads(), K))
        self.cpu_threads = threads
        chunks = 1 if threads == 1 else min(CHUNKS_PER_THREAD * threads, K)
        self._ranges = [(K * j // chunks, K * (j + 1) // chunks) for j in range(chunks)]
        self._graphs: dict[str, wp.Graph] = {}
        self._plans: dict[str, list[list[Op]]] = {}
        self._observed = False
        self._steps = 0
        self._views: dict[str, Array] | None = None
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the kernels and capture every graph now, not in a flight's first control ticks
        (a realtime flight would miss their deadlines), then reset: the engine's state after is
        the new engine's."""
        x = np.zeros(NX)
        x[2], x[6] = 1.0, 1.0
        ref = np.zeros((self.N + 1, PVA))
        ref[:, 2] = 1.0
        for early in (False, False, True, True):
            if early:
                self.observe(x)
            self.control(x, ref, None, observe=True)
        self._steps = 1  # graphs are captured: replay them from the first step
        self.reset()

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
        l1: L1Config | None = None,
        rate_lpf_hz: float | None = None,
        cpu_threads: int | None = None,
        augment: bool = False,
        launches: Launches | None = None,
        constraints: Constraints | None = None,
    ) -> MPPIEngine:
        """control_dt_s: the control period, which sets how far the nominal shifts each step
        (default: one horizon step, as in Eq. 7), the observer's sampling time and the rate
        filter's; l1: the observer's config (default L1Config()); rate_lpf_hz: the low-pass on
        the rate command (None: none); augment: the observer's estimate is cancelled at the input
        (the L1 input augmentation, its command in the output's OUT_AUG part) instead of fed to
        the rollouts. launches: how the step is launched (Launches). constraints: the scenario's,
        whose barrier (cost_w.barrier_weight; harness.core.constraints) every rollout's stage cost
        adds (none: the cost is Eq. 11's alone)."""
        args = vehicle_args(cfg, cost_w, rate, params, seed, control_dt_s, l1, rate_lpf_hz, augment, constraints)
        return cls(**args, device=device, cpu_threads=cpu_threads, launches=launches)

    # --- the step -----------------------------------------------------------------------------

    def reset(self, state: Array | None = None) -> None:
        """Nominal and the last U* back to hover and the seed back to its start: a reset engine
        repeats itself.
        With a state: the observer starts from it (L1Observer.reset), the rate filter at its rates,
        the last input hover thrust and no torque."""
        self.reset_buffers(state)
        self._in_np[self._at["use_aux"]] = 0.0
        self._observed = False

    # the launches, grouped as they are captured

    def _op_copy_in(self) -> None:
        wp.copy(self.inputs, self.h_inputs)

    def _op_copy_out(self) -> None:
        wp.copy(self.h_out, self.out64)

    def _op_copy_obs(self) -> None:
        wp.copy(self.h_obs, self.obs)

    def _op_prepare(self, run_observer: bool) -> None:
        """The inputs, the observer (run_observer), the reference states and the disturbances w."""
        dim = self.prepare_threads()
        inputs = [self.io, dim, int(run_observer), self.rollouts]
        wp.launch(mk.prepare_kernel, dim=dim, inputs=inputs, device=self.device)

    def _op_prepare_rollouts(self, run_observer: bool) -> None:
        """_op_prepare, the sampling and the rollouts in one launch (fused_prepare)."""
        wp.launch(
            mk.prepare_rollout_kernel,
            dim=self.K * self.L,
            inputs=[self.io, int(run_observer), self.rollouts],
            device=self.device,
        )

    def _op_observer(self) -> None:
        wp.launch(mk.observer_kernel, dim=1, inputs=[self.io], outputs=[self.sigma_hat], device=self.device)

    def _op_samples(self, k0: int, k1: int) -> None:
        """Samples [k0, k1): one a thread on CUDA (sample_kernel), LANES a thread on the CPU
        (mppi_lanes.sample_lanes_kernel, sample_kernel's samples bit for bit)."""
        if not self.device.is_cuda:
            wp.launch(
                mppi_lanes.sample_lanes_kernel,
                dim=(k1 - k0 + mppi_lanes.LANES - 1) // mppi_lanes.LANES,
                inputs=[self.rollouts, k0, k1],
                device=self.device,
            )
            return
        self._op_samples_scalar(k0, k1)

    def _op_samples_scalar(self, k0: int, k1: int) -> None:
        wp.launch(mk.sample_kernel, dim=k1 - k0, inputs=[self.rollouts, k0], device=self.device)

    def _op_rollouts(self, k0: int, k1: int) -> None:
        """Rollouts of samples [k0, k1): one a thread on CUDA (rollout_kernel), LANES a thread on
        the CPU (mppi_lanes.rollout_lanes_kernel)."""
        r0, r1 = k0 * self.L, k1 * self.L
        if self.device.is_cuda:
            self._launch_rollouts(r0, r1 - r0)
            return
        wp.launch(
            mppi_lanes.rollout_lanes_kernel,
            dim=(r1 - r0 + mppi_lanes.LANES - 1) // mppi_lanes.LANES,
            inputs=[self.rollouts, r0, r1],
            device=self.device,
        )

    def _op_part(self, k0: int, k1: int) -> None:
        """Samples [k0, k1) and their rollouts: two launches, or one (fused_sampling, all K)."""
        if self.fused_sampling and (k0, k1) == (0, self.K):
            wp.launch(mk.sample_rollout_kernel, dim=self.K * self.L, inputs=[self.rollouts], device=self.device)
            return
        self._op_samples(k0, k1)
        self._op_rollouts(k0, k1)

    def _launch_rollouts(self, offset: int, count: int) -> None:
        """Rollouts [offset, offset + count) of the K*L, one a thread (rollout_kernel)."""
        wp.launch(mk.rollout_kernel, dim=count, inputs=[self.rollouts, offset], device=self.device)

    def _op_post(self, run_observer: bool) -> None:
        """The statistics, the weights, U* and the nominal, the optimal rollout, the command: one
        block (post_kernel), or three launches over blocks of samples (post_partials). With
        fused_prepare and run_observer, the block's last lane stores the observer's update first."""
        if self.post_partials:
            self._op_post_partials(run_observer)
            return
        lane = self.post_block - 1 if self.fused_prepare and run_observer else -1
        wp.launch_tiled(
            mk.post_kernel,
            dim=[1],
            inputs=[self.rollouts, self.end, self.io, lane, self.post_chunk, self.chunk_u],
            block_dim=self.post_block,
            device=self.device,
        )

    def _op_post_partials(self, run_observer: bool) -> None:
        """_op_post's work over blocks of part_block samples: each block's statistics, min and sum
        J (partials_kernel), each block's weights and weighted sums from the global J_min and sum J
        (block_weights_kernel), then one block for the sums, U*, the optimal rollout and the
        command (combine_kernel)."""
        d = self.device
        blocks = [self.part_min.shape[0]]
        assert blocks[0] * self.part_block >= self.K, "the partials were sized for another block"
        ro, se = self.rollouts, self.end
        inputs = [ro, se, self.part_min, self.part_sum]
        wp.launch_tiled(mk.partials_kernel, dim=blocks, inputs=inputs, block_dim=self.part_block, device=d)
        wp.launch_tiled(
            mk.block_weights_kernel,
            dim=blocks,
            inputs=[ro, se, self.part_min, self.part_sum, self.part_w, self.part_u],
            block_dim=self.part_block,
            device=d,
        )
        lane = self.combine_block - 1 if self.fused_prepare and run_observer else -1
        wp.launch_tiled(
            mk.combine_kernel,
            dim=[1],
            inputs=[ro, se, self.io, lane, self.part_min, self.part_w, self.part_u],
            block_dim=self.combine_block,
            device=d,
        )

    def _stages(self, observe: bool) -> list[list[list[Op]]]:
        """The step as stages; a stage is a list of jobs run side by side (one thread each), a job
        a list of launches. observe=False leaves the observer out (observe() ran it)."""
        cuda = self.device.is_cuda
        head: list[Op] = [self._op_copy_in] if cuda else []
        parts: list[list[Op]]
        if self.fused_prepare:
            parts = [[functools.partial(self._op_prepare_rollouts, observe)]]
        else:
            head.append(functools.partial(self._op_prepare, observe))
            parts = [[functools.partial(self._op_part, k0, k1)] for k0, k1 in self._ranges]
        tail: list[Op] = [functools.partial(self._op_post, observe)]
        if cuda and not self.mapped_output:
            tail.append(self._op_copy_out)
        if len(parts) == 1:
            return [[head + parts[0] + tail]]  # one graph
        return [[head], parts, [tail]]

    def _obs_stage(self) -> list[Op]:
        return [self._op_copy_in, self._op_observer, self._op_copy_obs] if self.device.is_cuda else [self._op_observer]

    def _graph(self, key: str, ops: list[Op]) -> Op:
        """A job replaying the captured ops (captured on first use, after a first step has loaded
        the modules; until then the ops are launched directly)."""
        if self._steps == 0:
            return functools.partial(_run_ops, ops)
        if key not in self._graphs:
            with wp.ScopedCapture(device=self.device) as capture:
                for op in ops:
                    op()
            self._graphs[key] = capture.graph
        graph = self._graphs[key]
        return lambda: wp.capture_launch(graph)

    def _run(self, key: str, observe: bool) -> None:
        """The step's stages (_stages(observe)), as replays once they are captured: the list of
        replays is built once per key, so a step does no Python work that scales with its size."""
        plan = self._plans.get(key)
        if plan is None:
            stages = self._stages(observe)
            plan = [[self._graph(f"{key}/{si}/{ji}", job) for ji, job in enumerate(st)] for si, st in enumerate(stages)]
            if self._steps > 0:  # before, the launches ran directly (the modules were loading)
                self._plans[key] = plan
        if self.early_output:
            self._ticket += 1
            self._in_np[self._at["ticket"]] = float(self._ticket)
        for stage in plan:
            if len(stage) == 1:
                stage[0]()
            else:
                run_parallel(stage, self.cpu_threads)
        if self.early_output:
            self._wait_done()
        elif self.device.is_cuda:
            wp.synchronize_device(self.device)

    def _wait_done(self) -> None:
        """early_output: wait until the kernels have stored this step's ticket (the output is in
        host memory before it), spinning; a step that never stores it ends, after
        EARLY_OUTPUT_TIMEOUT_S, in a synchronize and an error, not in a hang."""
        done, ticket = self._done_np, float(self._ticket)
        deadline = time.monotonic() + EARLY_OUTPUT_TIMEOUT_S
        while done[0] != ticket:
            if time.monotonic() > deadline:
                wp.synchronize_device(self.device)
                if done[0] != ticket:
                    raise RuntimeError(f"the step's output never arrived (ticket {done[0]:.0f}, want {ticket:.0f})")

    def _set_inputs(self, x0: Array, ref: Array | None, aux: Array | None) -> None:
        self._x0_np[:] = x0
        if ref is not None:
            self._ref_np[:] = ref
        if aux is None:
            self._in_np[self._at["use_aux"]] = 0.0
        else:
            self._aux_np[:] = aux
            self._in_np[self._at["use_aux"]] = 1.0

    @property
    def ref_buffer(self) -> Array:
        """(N+1, 10) the reference rows of the input buffer itself (pva()'s layout): a caller
        may write them in place and pass ref=None to control()."""
        return self._ref_np

    @staticmethod
    def pva(pos_w_m: Array, vel_w_mps: Array, acc_w_mps2: Array, yaw_rad: Array) -> Array:
        """A reference (N+1, 10) for step(): positions, velocities, accelerations (N+1, 3), yaws."""
        return np.column_stack([pos_w_m, vel_w_mps, acc_w_mps2, yaw_rad])

    def observe(self, x0: Array) -> Array:
        """The L1 observer's update alone, on the device, for a caller that needs sigma_hat
        before control() (the guidance): sigma_hat (6,) float64. control() then skips it."""
        self._set_inputs(x0, None, None)
        self._in_np[self._at["observe"]] = 1.0
        stage = self._obs_stage()
        run_parallel([self._graph("observe", stage)])
        if self.device.is_cuda:
            wp.synchronize_device(self.device)
        self._observed = True
        return self._obs_np[mk.OBS_SIG : mk.OBS_SIG + 6].copy()

    def control(self, x0: Array, ref: Array | None, aux: Array | None, observe: bool) -> Array:
        """One control step: the observer (observe: with the estimate, else sigma_hat = the last
        one given to step(), zeros by default; skipped after observe()), the MPPI step, the rate
        loop's torque and the rate filter. x0 (nx,), ref (N+1, 10) from pva() (None: ref_buffer
        as written), aux (N, nu) or None. Returns the float64 output (mk.OUT_SIZE,), a view valid
        until the next step."""
        self._set_inputs(x0, ref, aux)
        self._in_np[self._at["observe"]] = 1.0 if observe else 0.0
        run_obs = not self._observed
        self._run("all" if run_obs else "main", run_obs)
        self._observed = False
        self._steps += 1
        return self._out_np

    def step(self, x0: Array, ref: Array, sigma_hat: Array, aux: Array | None) -> Array:
        """One MPPI step with a given sigma_hat (6,) (no observer). x0 (nx,), ref (N+1, 10) from
        pva(), aux (N, nu) or None. Returns (8,): [f_T, omega_cmd (3) of u*_0, the predicted
        omega (3), min J_total]."""
        self._sigma_np[:] = sigma_hat
        self._observed = False
        return self.control(x0, ref, aux, observe=False)[:8].copy()

    # --- for tests and diagnostics (public; not on the control path) ---------------------------

    def run_rollouts(self) -> None:
        """The rollouts alone over all K*L (split over the CPU threads as in the step, launched
        from Python rather than replayed: with the launches' Python cost), waited for."""
        run_parallel([functools.partial(self._op_rollouts, k0, k1) for k0, k1 in self._ranges], self.cpu_threads)
        wp.synchronize_device(self.device)

    def run_samples(self) -> None:
        """The sampling alone over all K (split over the CPU threads as in the step, launched from
        Python rather than replayed: with the launches' Python cost), waited for."""
        run_parallel([functools.partial(self._op_samples, k0, k1) for k0, k1 in self._ranges], self.cpu_threads)
        wp.synchronize_device(self.device)

    def replay(self) -> None:
        """Replay the captured step alone and wait for all of it (the last inputs again)."""
        self._run("all", True)
        if self.device.is_cuda:
            wp.synchronize_device(self.device)

    def costs_one_launch(self) -> Array:
        """J^{k,l} (K*L,) of the last step's samples from one launch over all K*L (the CPU's
        lanes kernel, CUDA's rollout_kernel): what the split step must equal."""
        self._op_rollouts(0, self.K)
        wp.synchronize_device(self.device)
        return self.costs.numpy().copy()

    def costs_scalar(self) -> Array:
        """J^{k,l} (K*L,) of the last step's samples from rollout_kernel (a thread a rollout, the
        scalar model of mppi_kernels) on this device: what the CPU's lanes kernel computes."""
        self._launch_rollouts(0, self.K * self.L)
        return self.costs.numpy().copy()

    def samples_one_launch(self) -> Array:
        """(K, N, 4) samples from one launch of sample_kernel, one sample a thread, at the current
        seed (the next step's, for a test against the split step and the CPU's lanes)."""
        self._op_samples_scalar(0, self.K)
        return self.samples.numpy().copy()

    def launch_times_ms(self, steps: int = 50) -> dict[str, float]:
        """CUDA: the device time of each launch and copy of one step, the step's launches run one
        by one (not as the graph; Warp's activity timing, so each carries a few us of event
        overhead), and of the whole captured graph: median ms over `steps`, keyed
        "NN name" in the step's order and "graph". Empty on the CPU (no device timing there)."""
        if not self.device.is_cuda:
            return {}
        ops = [op for stage in self._stages(True) for job in stage for op in job]
        per: dict[str, list[float]] = {}
        for _ in range(steps):
            wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY)
            for op in ops:
                op()
            for i, r in enumerate(wp.timing_end()):
                per.setdefault(f"{i:02d} {r.name}", []).append(r.elapsed)
        self.replay()
        wp.timing_begin(cuda_filter=wp.TIMING_GRAPH)
        for _ in range(steps):
            self.replay()
        graph = [r.elapsed for r in wp.timing_end()]
        out = {k: float(np.median(v)) for k, v in per.items()}
        out["graph"] = float(np.median(graph)) if graph else float("nan")
        return out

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

    def sample_views(self) -> dict[str, Array]:
        """The last step's weights, mean costs and total costs (K,) each and its cost scale (1,;
        cost_scale's, unused with raw): views of the device buffers on the CPU device (no copy),
        copies read back on CUDA."""
        if self._views is None or self.device.is_cuda:
            views = {
                "weights": self.weights.numpy(), "mean": self.mean.numpy(), "total": self.total.numpy(),
                "scale": self.scale.numpy(),
            }  # fmt: skip
            if self.device.is_cuda:
                return views
            self._views = views
        return self._views

    def weights_of(self, total_costs: Array) -> Array:
        """Normalized Eq. (6) weights (K,) for given J_total (K,), on the raw cost with lambda (what
        the weights do to a cost scale; the step itself may use the spread-normalized cost)."""
        self.total.assign(np.asarray(total_costs, dtype=np.float32))
        wp.launch_tiled(
            mk.normalized_weights_kernel,
            dim=[1],
            inputs=[self.end],
            block_dim=POST_BLOCK_MAX if self.device.is_cuda else 1,
            device=self.device,
        )
        return self.weights.numpy().astype(float)

    def stats_of(self, costs: Array) -> tuple[Array, Array, Array]:
        """Eq. (12)-(13) for given J^{k,l} (K*L,): mean, variance, total, each (K,)."""
        self.costs.assign(np.asarray(costs, dtype=np.float32))
        wp.launch(mk.stats_kernel, dim=self.K, inputs=[self.rollouts, self.end], device=self.device)
        return self.mean.numpy().astype(float), self.var.numpy().astype(float), self.total.numpy().astype(float)

    def step_end_of(self, costs: Array) -> dict[str, Array]:
        """The step's end (post_kernel, or the three launches of post_partials: what a step runs
        after its rollouts) on given J^{k,l} (K*L,), launched directly: Eq. (12)-(13)'s mean, var
        and total (K,), the cost scale (1,), the unnormalized Eq. (6) weights (K,) and their sum
        (1,). It changes the engine's state as a step's end does (the nominal, the seed)."""
        self.costs.assign(np.asarray(costs, dtype=np.float32))
        self._op_post(False)
        wp.synchronize_device(self.device)
        return {b: getattr(self, b).numpy().copy() for b in ("mean", "var", "total", "scale", "weights", "wsum")}

    def optimal_states(self) -> Array:
        """(N+1, nx) rollout of the last optimal sequence."""
        return self.states.numpy().astype(float)

    def optimal_sequence(self) -> Array:
        """(N, nu) the last U*."""
        return self.ustar.numpy().astype(float)


def vehicle_args(
    cfg: Sampler, cost_w: TrackingCost, rate: RateLoop, params: VehicleParams, seed: int,
    control_dt_s: float | None = None, l1: L1Config | None = None, rate_lpf_hz: float | None = None,
    augment: bool = False, constraints: Constraints | None = None,
) -> dict[str, Any]:  # fmt: skip
    """VehicleBuffers' arguments (MPPIEngine's but the device and the launches) for a sampler, a
    cost, a rate loop and a vehicle: the Warp structs of its model, cost and sampling, the shift,
    the float64 parameters of the observer and the command (MPPIEngine.build's arguments)."""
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
    cost = tracking_cost(cost_w, params, constraints)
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
    # the model uncertainty's raw draws (mppi_kernels.uncertainty_step): [g, mu, the delay in
    # horizon steps, the rate disturbance (rad/s)]; a walk's step increment is std / sqrt(N),
    # so that its std at the horizon's last step is the stated one
    walk = cfg.uncertainty_process == "walk"
    per_step = 1.0 / math.sqrt(cfg.horizon_steps) if walk else 1.0
    unc = (cfg.thrust_gain_std, cfg.mass_std, cfg.delay_std_s / dt, *cfg.rate_w_std_radps)
    smp.unc_on = int(cfg.uncertain)
    smp.unc_walk = int(walk)
    smp.unc_std = wp.spatial_vector(*(v * per_step for v in unc))
    shift = (control_dt_s or dt) / dt
    return {
        "samples": cfg.samples, "rollouts": cfg.rollouts, "horizon_steps": cfg.horizon_steps, "model": model,
        "cost": cost, "sampling": smp, "lam": cfg.lam, "gamma": cfg.gamma, "seed": seed, "shift": shift,
        "host_par": host_parameters(params, rate, control_dt_s or dt, l1 or L1Config(), rate_lpf_hz, augment),
        "hover_thrust_n": params.hover_thrust_n, "spread_tau": cfg.spread_tau, "scale_quantile": cfg.scale_quantile,
    }  # fmt: skip


def tracking_cost(cost_w: TrackingCost, params: VehicleParams, constraints: Constraints | None = None) -> mk.Cost:
    """The stage cost's struct (mppi_kernels.Cost) of a tracking cost for a vehicle: the weights,
    the hover input as u_ref and the constraints' barrier at cost_w.barrier_weight. The MPPI's
    (vehicle_args) and the Warp NMPC's (controller.nmpc_warp, whose spec is a TrackingCost)."""
    cost = mk.Cost()
    cost.q_pos = wp.vec3(*cost_w.q_pos)
    cost.q_vel = wp.vec3(*cost_w.q_vel)
    cost.q_att = cost_w.q_att
    cost.q_rate = wp.vec3(*cost_w.q_rate)
    cost.r = wp.vec4(*cost_w.r)
    cost.terminal = cost_w.terminal
    cost.u_ref = wp.vec4(params.hover_thrust_n, 0.0, 0.0, 0.0)
    barrier_cost(cost, constraints or Constraints(), cost_w.barrier_weight)
    return cost


def barrier_cost(cost: mk.Cost, constraints: Constraints, weight: float) -> None:
    """The barrier's fields of `cost` (mppi_kernels.Cost) for the constraints and the weight:
    on when a constraint is given and the weight is above 0; each given constraint's line."""
    lines = barrier_lines(constraints)
    cost.barrier_on = int(weight > 0 and bool(constraints))
    cost.barrier_gain = weight / constraints.margin_m**2
    cost.floor_on = int(lines["floor_z"] is not None)
    cost.floor_z = lines["floor_z"] or 0.0
    cost.tube_on = int(lines["tube_r"] is not None)
    cost.tube_r = lines["tube_r"] or 0.0
    cost.box_on = int(lines["box_lo"] is not None)
    cost.box_lo = wp.vec3(*(lines["box_lo"] or (0.0, 0.0, 0.0)))
    cost.box_hi = wp.vec3(*(lines["box_hi"] or (0.0, 0.0, 0.0)))


def host_parameters(
    params: VehicleParams,
    rate: RateLoop,
    control_dt_s: float,
    l1: L1Config,
    rate_lpf_hz: float | None,
    augment: bool = False,
) -> Array:
    """The float64 parameters of the observer and the command (mk.PAR_*), computed as the host's
    L1Observer, rate_loop_torque and lowpass_alpha compute them; augment: the estimate is
    cancelled at the input (L1InputAugmentation's observer, without its own filter, and its
    filters) instead of fed to the rollouts."""
    aug = L1InputAugmentation(params, l1, np.asarray(rate.rate_gain), control_dt_s) if augment else None
    ob = aug.observer if aug is not None else L1Observer(params, l1, control_dt_s)
    par = np.zeros(mk.PAR_SIZE)
    par[mk.PAR_M] = params.mass_kg
    par[mk.PAR_G] = params.gravity_mps2
    par[mk.PAR_J : mk.PAR_J + 3] = params.inertia
    par[mk.PAR_D : mk.PAR_D + 3] = params.drag_n_per_mps
    par[mk.PAR_DT] = control_dt_s
    par[mk.PAR_AV] = l1.a_v
    par[mk.PAR_AW] = l1.a_omega
    par[mk.PAR_GV] = ob.gain_v
    par[mk.PAR_GW] = ob.gain_w
    par[mk.PAR_AF] = ob.alpha_f
    par[mk.PAR_AT] = ob.alpha_t
    par[mk.PAR_ET] = 1.0 if l1.estimate_torque else 0.0
    par[mk.PAR_JK : mk.PAR_JK + 3] = params.inertia * np.asarray(rate.rate_gain)
    par[mk.PAR_AR] = lowpass_alpha(control_dt_s, rate_lpf_hz)
    if aug is not None:
        par[mk.PAR_AUG] = 1.0
        par[mk.PAR_A_FZ] = aug.a_thrust
        par[mk.PAR_A_M1] = aug.a_m1
        par[mk.PAR_A_M2] = aug.a_m2
        par[mk.PAR_FMAX] = params.collective_max_n
    return par
