"""BatchMPPI: the Warp MPPI family (mppi, l1_mppi, sa_mppi with its guidance) for B vehicles in
lockstep, harness.core.batch's BatchController: K x L x B rollouts a launch.

The batch is not another copy of the rollout: each of its kernels (mppi_kernels.*_batch_kernel,
mppi_lanes.*_batch_kernel) runs, for vehicle b, the body of the single-vehicle kernel (the
@wp.funcs prepare_thread, sample_lanes, rollout_lanes, sample_rollout_thread, post_block, which
compose rollout_step / step_model / stage_cost) over vehicle b's own buffers: a VehicleBuffers,
the single engine's (controller.mppi_engine), one a vehicle, their structs in arrays of B. So
every vehicle has its own nominal sequence, seed (on the device, advanced by its step's end),
L1 observer state (the device observer of mppi_kernels, in float64), rate filter, parameters
(mass, inertia, drag, gains, constraints), and a vehicle of the batch computes what
MPPIController computes for it on the same device (tests/unit/test_mppi_batch.py).

A control step (update) is a fixed sequence of launches, the same every tick (capturable as one
CUDA graph): gather_batch_kernel (each living vehicle's state and its reference rows from the
batch arrays into its float64 input buffer), prepare_batch_kernel (the observer, the reference
states, the disturbances w), the samples and rollouts (CPU: the lanes kernels, the single CPU
controller's; CUDA: one thread a rollout drawing its own sample, the single CUDA controller's
default), post_batch_kernel (a block a vehicle: post_kernel's step end, then the vehicle's
command into cmd). The step's end is post_kernel's one block a vehicle on CUDA too (a lone
vehicle with K > 1024 takes the three launches of post_partials for its latency; B blocks fill the
card). A dead vehicle (alive 0) is skipped by every launch: its buffers and its cmd row stay.

sigma_hat (B, 6): each vehicle's observer estimate after the step (the rollouts' model's,
zeros without the observer); what the guidance reads.

sa_mppi's guidance (`guidance: on`, simtime: a batch flies in simulated time; realtime is refused)
is controller.nmpc_warp's BatchGuidance, launched between prepare_batch_kernel (the observer, so
this tick's sigma_hat) and the samples: each vehicle's requests at its own rate_hz, each plan
acting latency_s after its request, max_age_s, a failed solve leaving the plan in use, as
controller.guidance.SimtimeGuidance times them, all on the device from the tick (the step stays
one capturable sequence of launches); its NMPC is the Warp Gauss-Newton solver whatever the
scenario's `nmpc.solver` (CasADi per vehicle cannot batch: info() records both). Its plans are
those of a single controller with `nmpc: {solver: warp}` up to the float32 reference states'
rounding (tests/unit/test_mppi_batch.py). Not batched: the per-step sample diagnostics, Launches'
choices (the batch has its own).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol, TypeVar

import numpy as np
import warp as wp

from controller import mppi_kernels as mk
from controller import mppi_lanes
from controller.mppi import AnyMPPIConfig, sampler_of
from controller.mppi_engine import VehicleBuffers, vehicle_args
from controller.nmpc import NMPCSpec, window_steps
from controller.nmpc_warp import BatchGuidance
from harness.core import Constraints, VehicleParams
from harness.core.batch import CMD_COLS, REF_COLS, STATE_COLS, BatchBuildError

T = TypeVar("T")
RATIO_TOL = 1e-6  # how far ref_dt_s / control_dt_s may lie from an integer


class VehicleContext(Protocol):
    """What the batch takes of each vehicle's controller.registry.BuildContext."""

    @property
    def params(self) -> VehicleParams: ...
    @property
    def control_dt_s(self) -> float: ...
    @property
    def seed(self) -> int: ...
    @property
    def constraints(self) -> Constraints: ...


SAME = ("type", "samples", "rollouts", "horizon_steps", "horizon_s", "output")  # what fixes the batch's shapes


def _same(name: str, field: str, values: Sequence[T]) -> T:
    if len(set(values)) > 1:
        got = ", ".join(str(v) for v in dict.fromkeys(values))
        raise BatchBuildError(f"controller {name}: {field} differs across the batch (got {got}); it must be equal")
    return values[0]


class BatchMPPI:
    """B MPPI controllers of one type (harness.core.batch.BatchController)."""

    def __init__(self, cfgs: Sequence[AnyMPPIConfig], ctxs: Sequence[VehicleContext], device: str) -> None:
        if not cfgs or len(cfgs) != len(ctxs):
            raise BatchBuildError(f"controller batch: {len(cfgs)} configs for {len(ctxs)} vehicles")
        name = cfgs[0].type
        for field in SAME:
            _same(name, field, [getattr(c, field) for c in cfgs])
        for b, c in enumerate(cfgs):
            if c.guidance == "on" and c.nmpc_guidance.mode != "simtime":
                raise BatchBuildError(
                    f"controller {name}: nmpc_guidance.mode must be simtime in a batch (vehicle {b}; got "
                    f"{c.nmpc_guidance.mode}): a batch flies in simulated time"
                )
        dt = _same(name, "control_dt_s", [float(x.control_dt_s) for x in ctxs])
        cfg = cfgs[0]
        self.cfgs = list(cfgs)
        self.name: str = name
        self.B, self.K, self.L, self.N = len(cfgs), cfg.samples, cfg.rollouts, cfg.horizon_steps
        self.ref_steps = cfg.horizon_steps
        self.ref_dt_s = cfg.horizon_s / cfg.horizon_steps
        self.cmd_kind: str = cfg.output
        ratio = self.ref_dt_s / dt
        if abs(ratio - round(ratio)) > RATIO_TOL or round(ratio) < 1:
            raise BatchBuildError(
                f"controller {name}: horizon_s / horizon_steps must be a whole number of control periods {dt:g} s "
                f"in a batch (the ref table's rows; got {self.ref_dt_s:g} s)"
            )
        self.stride = round(ratio)  # ref table rows a horizon step
        self.device = wp.get_device(device)
        self.guidance = self._guidance(cfgs, ctxs, dt, device)
        d = self.device
        self.sigma_hat = wp.zeros((self.B, 6), dtype=float, device=d)
        self.vehicles: list[VehicleBuffers] = []
        for b, (c, ctx) in enumerate(zip(cfgs, ctxs, strict=True)):
            args = vehicle_args(
                sampler_of(c), c, c, ctx.params, ctx.seed, dt, l1=c.l1, rate_lpf_hz=c.rate_lpf_hz,
                augment=c.observer and c.l1.mode == "input", constraints=ctx.constraints,
            )  # fmt: skip
            v = VehicleBuffers(**args, device=device)
            v.sigma_hat = self.sigma_hat[b]  # the vehicle's row of the batch's (B, 6)
            v._structs(0)
            self.vehicles.append(v)
        v0 = self.vehicles[0]
        self.post_block, self.post_chunk = v0.post_layout()
        self.prepare_threads = v0.prepare_threads()
        self.chunk_us = wp.zeros((self.B, math.ceil(self.K / self.post_chunk), self.N), dtype=wp.vec4, device=d)
        self.observes = wp.array([int(c.observer) for c in cfgs], dtype=wp.int32, device=d)
        self.ros = wp.array([v.rollouts for v in self.vehicles], dtype=mk.Rollouts, device=d)
        self.ses = wp.array([v.end for v in self.vehicles], dtype=mk.StepEnd, device=d)
        self.ios = wp.array([v.io for v in self.vehicles], dtype=mk.HostIo, device=d)
        self.wrench = int(self.cmd_kind == "wrench")

    def _guidance(self, cfgs: Sequence[AnyMPPIConfig], ctxs: Sequence[VehicleContext], dt: float,
                  device: str) -> BatchGuidance | None:  # fmt: skip
        """The batch's guidance (None when no vehicle's is on): every vehicle's NMPC problem as its
        single controller's make_guidance poses it (a vehicle without guidance gets the first guided
        one's solver settings with its own cost: it never requests), solved by the Warp solver;
        the reference rows the NMPC's horizon takes (MPPIController.ref_steps)."""
        guided = [c for c in cfgs if c.guidance == "on"]
        if not guided:
            return None
        first = guided[0].nmpc_guidance.nmpc
        specs = [
            NMPCSpec.of(c.nmpc_guidance.nmpc if c.guidance == "on" else first, c, c, x.constraints)
            for c, x in zip(cfgs, ctxs, strict=True)
        ]
        self.ref_steps = max(self.N, window_steps(first.horizon_s, self.ref_dt_s))
        guides = [c.nmpc_guidance if c.guidance == "on" else None for c in cfgs]
        return BatchGuidance(guides, specs, [x.params for x in ctxs], dt, self.ref_dt_s, device)

    def reset(self, state0: Any) -> None:
        """Every vehicle's nominal, last U*, seed and observer back to the start, the observer and
        the rate filter at its row of state0 (B, 13) (MPPIController.reset)."""
        x = np.asarray(state0, dtype=np.float64)
        if x.shape != (self.B, STATE_COLS):
            raise ValueError(f"state0 must be ({self.B}, {STATE_COLS}) (got {x.shape})")
        for v, row in zip(self.vehicles, x, strict=True):
            v.reset_buffers(row)
        self.sigma_hat.zero_()
        if self.guidance is not None:
            self.guidance.reset()

    def update(self, tick: Any, state: Any, ref: Any, alive: Any, cmd: Any) -> None:
        """Each living vehicle's command for control tick tick[0] into cmd (B, 4): launches only.
        ref (B, T, 10): the reference every control period; horizon step i reads row
        tick + i * stride (the last row past the table's end)."""
        d, B, K, L, N = self.device, self.B, self.K, self.L, self.N
        assert state.shape == (B, STATE_COLS) and cmd.shape == (B, CMD_COLS) and ref.shape[2] == REF_COLS
        wp.launch(
            mk.gather_batch_kernel, dim=(B, max(STATE_COLS, N + 1)),
            inputs=[self.ios, alive, tick, state, ref, self.stride, N + 1, self.observes], device=d,
        )  # fmt: skip
        nt = self.prepare_threads
        wp.launch(mk.prepare_batch_kernel, dim=(B, nt), inputs=[self.ios, self.ros, alive, nt], device=d)
        if self.guidance is not None:  # after the observer (sigma_hat), before the samples (U_aux)
            self.guidance.step(tick, alive, state, self.sigma_hat, ref, self.ros)
        if d.is_cuda:
            wp.launch(mk.sample_rollout_batch_kernel, dim=(B, K * L), inputs=[self.ros, alive], device=d)
        else:
            lanes = mppi_lanes.LANES
            wp.launch(
                mppi_lanes.sample_lanes_batch_kernel, dim=(B, (K + lanes - 1) // lanes), inputs=[self.ros, alive, K],
                device=d,
            )  # fmt: skip
            wp.launch(
                mppi_lanes.rollout_lanes_batch_kernel, dim=(B, (K * L + lanes - 1) // lanes),
                inputs=[self.ros, alive, K * L], device=d,
            )  # fmt: skip
        wp.launch_tiled(
            mk.post_batch_kernel, dim=[B],
            inputs=[self.ros, self.ses, self.ios, alive, self.post_chunk, self.chunk_us, self.wrench, cmd],
            block_dim=self.post_block, device=d,
        )  # fmt: skip

    def info(self) -> list[dict[str, object]]:
        """Each vehicle's MPPIController.info() (no sample diagnostics in a batch); a guided
        vehicle's guidance with its counts (after a flight: a copy from the device) and the solver
        that flew it, the Warp one, with the one its scenario names."""
        counts = self.guidance.counts() if self.guidance is not None else None
        return [self._info(b, c, counts) for b, c in enumerate(self.cfgs)]

    def _info(self, b: int, c: AnyMPPIConfig, counts: Any) -> dict[str, object]:
        guidance: dict[str, object] = {"requested": c.guidance, "active": False}
        if c.guidance == "on" and counts is not None:
            g = c.nmpc_guidance
            solves, failures, used, stale = (int(v) for v in counts[b])
            guidance = {
                "requested": "on", "active": True, "mode": "simtime", "rate_hz": g.rate_hz, "latency_s": g.latency_s,
                "solves": solves, "failures": failures, "used_steps": used, "stale_steps": stale,
                "solver": "warp", "scenario_solver": g.nmpc.solver,
                "functions": f"warp (the batch's Gauss-Newton NMPC, {self.B} vehicles, {self.device}; a batch always "
                "solves with it, whatever solver the scenario names)",
            }  # fmt: skip
        return {
            "K": c.samples, "L": c.rollouts, "N": c.horizon_steps, "lambda": c.lambda_, "gamma": c.gamma,
            "observer": c.observer, "l1": c.l1.mode if c.observer else "off", "output": c.output,
            "device": str(self.device), "guidance": guidance, "batch": self.B,
        }  # fmt: skip

    def buffer_bytes(self) -> int:
        """Bytes of the batch's device buffers, every vehicle's and the shared ones."""
        own = sum(a.capacity for a in (self.sigma_hat, self.chunk_us, self.observes, self.ros, self.ses, self.ios))
        guide = self.guidance.buffer_bytes() if self.guidance is not None else 0
        return own + guide + sum(v.buffer_bytes() for v in self.vehicles)
