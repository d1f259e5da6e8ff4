"""The Warp MPPI family: `mppi`, `l1_mppi` and `sa_mppi` are one engine, configured.

| type     | K    | L  | observer | guidance | gamma |
|----------|------|----|----------|----------|-------|
| mppi     | 5000 | 1  | no       | no       | 0     |
| l1_mppi  | 5000 | 1  | yes      | no       | 0     |
| sa_mppi  | 100  | 20 | yes      | yes*     | > 0   |

(*) the CasADi NMPC of controller.guidance, in simtime (deterministic) or realtime (its own
process) mode. Ablations are scenario overrides: `guidance: off`, `gamma: 0`.

This module imports without Warp; `MPPIEngine` (which needs it) is in controller.mppi_engine.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import ConfigDict, Field, field_validator

from controller.guidance import GuidanceConfig, make_guidance
from controller.l1_observer import L1Config
from harness.core import (
    CTBR,
    NX,
    Array,
    Command,
    ControllerConfigBase,
    RateLoop,
    RefWindow,
    TrackingCost,
    Vec4,
    VehicleParams,
    Wrench,
    attitude_from_acc,
)

if TYPE_CHECKING:
    from controller.mppi_engine import MPPIEngine


class _MPPIConfig(ControllerConfigBase, TrackingCost, RateLoop):
    """Shared fields; the paper's defaults (V-A-2) unless noted. The tracking cost and the
    rate-loop model (TrackingCost, RateLoop) are the guidance NMPC's too."""

    samples: int = Field(5000, ge=2, le=1_000_000, description="K")
    rollouts: int = Field(1, ge=1, le=1000, description="L, nested rollouts per sample")
    horizon_steps: int = Field(10, ge=1, le=100, description="N")
    horizon_s: float = Field(1.0, gt=0)
    substeps: int = Field(1, ge=1, le=20, description="integration substeps per horizon step")
    lambda_: float = Field(1e-4, gt=0, alias="lambda", description="temperature")
    gamma: float = Field(0.0, ge=0, description="sensitivity weight, Eq. (13)")
    # Sigma_w over [dfz, dtx, dty, dtz, dfx, dfy] (variances), paper V-A-2, read in acceleration
    # units as L1Quad's sigma: (m/s^2)^2 for forces / m, (rad/s^2)^2 for torques / J. Read as
    # N^2 and (N m)^2 the torque part is a 0.1 N m std (40 rad/s^2 here) and every rollout tumbles.
    sigma_w: tuple[float, float, float, float, float, float] = (0.1, 0.01, 0.01, 0.01, 0.1, 0.1)
    sigma_u: Vec4 = Field((1.0, 0.5, 0.5, 0.2), description="input noise std [N, rad/s, rad/s, rad/s]")
    noise_corr: float = Field(0.0, ge=0, lt=1, description="AR(1) correlation of the input noise along the horizon")
    observer: bool = False
    l1: L1Config = Field(default_factory=L1Config)
    guidance: Literal["on", "off"] = "off"
    nmpc_guidance: GuidanceConfig = Field(default_factory=GuidanceConfig)
    output: Literal["ctbr", "wrench"] = "ctbr"
    rate_lpf_hz: float | None = Field(30.0, gt=0, description="first-order low-pass on rate commands (V-D)")
    cpu_threads: int | None = Field(
        None, ge=1, le=64, description="CPU device: threads the samples are split over (default: 2 with 2 cores)"
    )

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)

    @field_validator("guidance", mode="before")
    @classmethod
    def _yaml_on_off(cls, v: object) -> object:
        """YAML 1.1 reads a bare on/off as a boolean."""
        return {True: "on", False: "off"}.get(v, v) if isinstance(v, bool) else v


class MPPIConfig(_MPPIConfig):
    type: Literal["mppi"] = "mppi"


class L1MPPIConfig(_MPPIConfig):
    type: Literal["l1_mppi"] = "l1_mppi"
    observer: bool = True


class SAMPPIConfig(_MPPIConfig):
    type: Literal["sa_mppi"] = "sa_mppi"
    samples: int = Field(100, ge=2, le=1_000_000)
    rollouts: int = Field(20, ge=1, le=1000)
    observer: bool = True
    guidance: Literal["on", "off"] = "on"
    gamma: float = Field(
        0.02, ge=0, description="sensitivity weight; scaled to this cost (gamma = 1 made hover 5x worse)"
    )


AnyMPPIConfig = MPPIConfig | L1MPPIConfig | SAMPPIConfig


def build_engine(cfg: AnyMPPIConfig, params: VehicleParams, device: str, seed: int, control_dt_s: float) -> MPPIEngine:
    """The Warp engine for a config (imports Warp)."""
    from controller.mppi_engine import MPPIEngine, Sampler

    sampler = Sampler(
        samples=cfg.samples, rollouts=cfg.rollouts, horizon_steps=cfg.horizon_steps, horizon_s=cfg.horizon_s,
        substeps=cfg.substeps, lam=cfg.lambda_, gamma=cfg.gamma, sigma_w=cfg.sigma_w, sigma_u=cfg.sigma_u,
        noise_corr=cfg.noise_corr,
    )  # fmt: skip
    return MPPIEngine.build(
        sampler, cfg, cfg, params, device, seed, control_dt_s, l1=cfg.l1, rate_lpf_hz=cfg.rate_lpf_hz,
        cpu_threads=cfg.cpu_threads,
    )  # fmt: skip


def reference_states(ref: RefWindow, gravity_mps2: float) -> Array:
    """(N+1, nx) reference states: position, velocity, the flatness attitude from the
    reference acceleration and yaw, zero body rates."""
    out = np.zeros((len(ref.t_s), NX))
    out[:, 0:3] = ref.pos_w_m
    out[:, 3:6] = ref.vel_w_mps
    out[:, 6:10] = attitude_from_acc(ref.acc_w_mps2, ref.yaw_rad, gravity_mps2)
    return out


class MPPIController:
    """Controller protocol around MPPIEngine: the guidance and the outputs. The L1 observer, the
    reference states of the horizon, the rate loop's torque and the rate filter run on the
    engine's device, in its captured step (controller/l1_observer.py is their reference)."""

    def _resample(self, t_rel: Array, ref_states: Array) -> Array:
        """Reference states at the NMPC's step from the window at the MPPI's step."""
        if len(t_rel) == len(self._nmpc_t) and np.allclose(t_rel, self._nmpc_t):
            return ref_states
        out = np.column_stack([np.interp(self._nmpc_t, t_rel, ref_states[:, c]) for c in range(NX)])
        out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
        return out

    def __init__(self, cfg: AnyMPPIConfig, params: VehicleParams, control_dt_s: float, device: str, seed: int) -> None:

        self.cfg = cfg
        self.name: str = cfg.type
        self.params = params
        self.ref_dt_s = cfg.horizon_s / cfg.horizon_steps
        self.guidance = make_guidance(cfg.nmpc_guidance, cfg, cfg, params) if cfg.guidance == "on" else None
        self.realtime = self.guidance is not None and cfg.nmpc_guidance.mode == "realtime"
        nm = cfg.nmpc_guidance.nmpc
        self._nmpc_t = np.arange(nm.horizon_steps + 1) * (nm.horizon_s / nm.horizon_steps)
        guidance_steps = int(np.ceil(nm.horizon_s / self.ref_dt_s - 1e-9)) if self.guidance else 0
        self.ref_steps = max(cfg.horizon_steps, guidance_steps)
        self.device = device
        self.engine = build_engine(cfg, params, device, seed, control_dt_s)
        self._sigma = np.zeros(6)
        self._min_cost = 0.0
        self._pva = np.zeros((cfg.horizon_steps + 1, 10))

    @property
    def guidance_active(self) -> bool:
        return self.guidance is not None

    def info(self) -> dict[str, object]:
        info: dict[str, object] = {
            "K": self.cfg.samples,
            "L": self.cfg.rollouts,
            "N": self.cfg.horizon_steps,
            "lambda": self.cfg.lambda_,
            "gamma": self.cfg.gamma,
            "observer": self.cfg.observer,
            "output": self.cfg.output,
            "device": self.device,
            "guidance": {"requested": self.cfg.guidance, "active": self.guidance_active},
        }
        if self.guidance is not None:
            info["guidance"] = {"requested": "on", "active": True, **self.guidance.stats.summary()}
        return info

    def close(self) -> None:
        if self.guidance is not None:
            self.guidance.close()

    def reset(self, t_s: float, state: Array) -> None:
        self.engine.reset(state)
        if self.guidance is not None:
            self.guidance.reset()
        self._sigma = np.zeros(6)

    def profile_parts(self, state: Array, ref: RefWindow) -> dict[str, Callable[[], object]]:
        """Named callables of the parts of one control step, for `sampi bench profile`."""
        e = self.engine
        n = e.N + 1
        pva = e.pva(ref.pos_w_m[:n], ref.vel_w_mps[:n], ref.acc_w_mps2[:n], ref.yaw_rad[:n])
        observe = self.cfg.observer
        parts: dict[str, Callable[[], object]] = {
            "update": lambda: self.update(float(ref.t_s[0]), state, ref),
            "engine_step": lambda: e.control(state, pva, None, observe),
            "graph_replay": e.replay,
            "rollout_kernel": e.run_rollouts,
            "reference_states_numpy": lambda: reference_states(ref, self.params.gravity_mps2),
        }
        if observe:
            parts["observer_alone"] = lambda: e.observe(state)
        return parts

    def buffers_mib(self) -> float:
        return self.engine.buffer_bytes() / 2**20

    def telemetry(self) -> dict[str, float]:
        names = ("sigma_fx_n", "sigma_fy_n", "sigma_fz_n", "sigma_tx_nm", "sigma_ty_nm", "sigma_tz_nm")
        out = {n: float(v) for n, v in zip(names, self._sigma, strict=True)}
        out["min_cost"] = self._min_cost
        return out

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command:
        e = self.engine
        observe = self.cfg.observer
        aux = None
        if self.guidance is not None:
            if self.guidance.due(t_s):
                sigma = e.observe(state) if observe else self._sigma  # the NMPC needs this step's estimate
                ref_states = reference_states(ref, self.params.gravity_mps2)
                self.guidance.post(t_s, state, self._resample(ref.t_s - t_s, ref_states), sigma)
            aux = self.guidance.latest(t_s, self.cfg.horizon_steps, self.ref_dt_s)
        n = self.cfg.horizon_steps + 1
        pva = self._pva
        pva[:, 0:3] = ref.pos_w_m[:n]
        pva[:, 3:6] = ref.vel_w_mps[:n]
        pva[:, 6:9] = ref.acc_w_mps2[:n]
        pva[:, 9] = ref.yaw_rad[:n]
        out = e.control(state, pva, aux, observe)
        if observe:
            self._sigma = out[OUT_SIGMA : OUT_SIGMA + 6].copy()
        self._min_cost = float(out[OUT_MIN])
        thrust = float(out[OUT_U])
        if self.cfg.output == "wrench":
            return Wrench(thrust, out[OUT_TAU : OUT_TAU + 3].copy())
        return CTBR(thrust, out[OUT_RATE_F : OUT_RATE_F + 3].copy())


# the engine's float64 output (controller.mppi_kernels.OUT_*; here without importing Warp)
OUT_U, OUT_MIN, OUT_RATE_F, OUT_TAU, OUT_SIGMA = 0, 7, 8, 11, 14
