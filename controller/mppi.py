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
from pydantic import ConfigDict, Field, NonNegativeFloat, field_validator

from controller.guidance import GuidanceConfig, make_guidance
from controller.l1_observer import L1Config, l1_from_yaml
from controller.mppi_launches import Launches
from controller.nmpc import window_steps
from harness.core import (
    CTBR,
    Array,
    Command,
    Constraints,
    ControllerConfigBase,
    RateLoop,
    RefWindow,
    TrackingCost,
    Vec4,
    VehicleParams,
    Wrench,
)

if TYPE_CHECKING:
    from controller.mppi_engine import MPPIEngine, Sampler


class _MPPIConfig(ControllerConfigBase, TrackingCost, RateLoop):
    """Shared fields; the paper's defaults (V-A-2) unless noted. The tracking cost and the
    rate-loop model (TrackingCost, RateLoop) are the guidance NMPC's too."""

    samples: int = Field(5000, ge=2, le=1_000_000, description="K")
    rollouts: int = Field(1, ge=1, le=1000, description="L, nested rollouts per sample")
    horizon_steps: int = Field(10, ge=1, le=100, description="N")
    horizon_s: float = Field(1.0, gt=0)
    substeps: int = Field(1, ge=1, le=20, description="integration substeps per horizon step")
    lambda_: float = Field(1e-4, gt=0, alias="lambda", description="temperature")
    cost_scale: Literal["raw", "spread", "robust"] = Field(
        "spread",
        description="raw: Eq. (6) on the cost as computed (with lambda = 1e-4 against costs of order 1-30, a "
        "hard argmin); spread: each step's cost normalized so that the average sample's excess of J_total = J-bar "
        "+ gamma S over the best is spread_excess cost units, on which the paper's lambda acts (the scale grows with "
        "gamma S, so gamma also flattens the weights); robust: the same with the scale_quantile-quantile of the "
        "mean cost's excess J-bar - J-bar_min as the scale, which gamma does not move",
    )
    spread_excess: float = Field(
        1e-3, gt=0, description="spread, robust: the normalized excess of the sample at the scale (tau = "
        "spread_excess / lambda: that sample weighs e^-tau of the best)",
    )  # fmt: skip
    scale_quantile: float = Field(
        0.5, gt=0, lt=1, description="robust: which quantile over the K samples of J-bar - J-bar_min is the cost "
        "scale (0.5: the median sample's excess of the mean cost)",
    )  # fmt: skip
    gamma: float = Field(
        0.0, ge=0, description="sensitivity weight of Eq. (13), in 1 / cost unit (S = Var_l J is in cost units "
        "squared); with cost_scale robust, a gamma S of one scale weighs a sample down by e^-tau",
    )  # fmt: skip
    # Sigma_w over [dfz, dtx, dty, dtz, dfx, dfy] (variances), paper V-A-2, read in acceleration
    # units as L1Quad's sigma: (m/s^2)^2 for forces / m, (rad/s^2)^2 for torques / J. Read as
    # N^2 and (N m)^2 the torque part is a 0.1 N m std (40 rad/s^2 here) and every rollout tumbles.
    sigma_w: tuple[float, float, float, float, float, float] = (0.1, 0.01, 0.01, 0.01, 0.1, 0.1)
    sigma_u: Vec4 = Field((1.0, 0.5, 0.5, 0.2), description="input noise std [N, rad/s, rad/s, rad/s]")
    # the nested rollouts' model uncertainty (L > 1; each of them a draw of rollout l, common to
    # every sample k, as w^l): what makes the rollouts' spread depend on the control (issue 25)
    thrust_gain_std: float = Field(
        0.0, ge=0, le=0.25, description="fraction (unitless): each nested rollout's vehicle makes (1 + g) times "
        "the commanded collective thrust, g ~ N(0, std^2) (motor or battery; 1 + g at least 0.2); 0: off",
    )  # fmt: skip
    mass_std: float = Field(
        0.0, ge=0, le=0.25, description="fraction (unitless): each nested rollout's mass is the vehicle's times "
        "(1 + mu), mu ~ N(0, std^2) (1 + mu at least 0.2); 0: off",
    )  # fmt: skip
    rate_w_std_radps: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat] = Field(
        (0.0, 0.0, 0.0), description="rad/s [x, y, z]: a rate-tracking disturbance added to each nested "
        "rollout's commanded body rates (the rate loop tracks omega_cmd + w_r); held, 0.08 gives a 4.3 deg "
        "roll and pitch std at 1 s of a hover rollout; 0: off",
    )  # fmt: skip
    delay_std_s: float = Field(
        0.0, ge=0, le=0.1, description="s: each nested rollout's input delay d ~ N(0, std^2) around the "
        "compensated one; horizon step i's input is u_i + (d / dt)(u_{i-1} - u_i), d / dt clipped to [-1, 1], "
        "u_{-1} the last step's command; 0: off",
    )  # fmt: skip
    uncertainty_process: Literal["held", "walk"] = Field(
        "held", description="the model uncertainty along the horizon: held (one draw a rollout) or walk (a random "
        "walk from 0 whose std reaches the stated one at the horizon's last step)",
    )  # fmt: skip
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
    launches: Launches = Field(default_factory=Launches, description="how the engine launches a step")
    diagnostics: bool | None = Field(
        None,
        description="per-step ESS, winning sample's origin, the variance term's effect and the cost scale in "
        "telemetry, read from the engine's buffers: free on the CPU device, three K-float readbacks and one float a "
        "step on CUDA; default (None): on for the CPU device, off on CUDA",
    )

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)

    @field_validator("guidance", mode="before")
    @classmethod
    def _yaml_on_off(cls, v: object) -> object:
        """YAML 1.1 reads a bare on/off as a boolean."""
        return {True: "on", False: "off"}.get(v, v) if isinstance(v, bool) else v

    @field_validator("l1", mode="before")
    @classmethod
    def _l1_shorthand(cls, v: object) -> object:
        return l1_from_yaml(v)


class MPPIConfig(_MPPIConfig):
    type: Literal["mppi"] = "mppi"


class L1MPPIConfig(_MPPIConfig):
    """L1-MPPI as cited (Pravitra et al.): MPPI on the nominal model with the L1 adaptive
    augmentation after it (controller.l1_augment); `l1: model` feeds the estimate into the
    rollouts instead (the variant the tables used before)."""

    type: Literal["l1_mppi"] = "l1_mppi"
    observer: bool = True
    l1: L1Config = Field(default_factory=lambda: L1Config(mode="input"))


class SAMPPIConfig(_MPPIConfig):
    type: Literal["sa_mppi"] = "sa_mppi"
    samples: int = Field(100, ge=2, le=1_000_000)
    rollouts: int = Field(20, ge=1, le=1000)
    observer: bool = True
    guidance: Literal["on", "off"] = "on"
    gamma: float = Field(
        0.0,
        ge=0,
        description="sensitivity weight of Eq. (13), in 1 / cost unit (S = Var_l J is in cost units squared); with "
        "cost_scale robust, a gamma S of one scale weighs a sample down by e^-tau; 0 by default: the Fig. 7 sweep "
        "on the paper scenarios (reports/paper) found every gamma > 0 slightly worse (0.03 mm at 0.02, 0.8 mm at 2), "
        "and the pre-registered risk sweep (reports/paper/risk) every gamma of 0.1, 0.5, 2 worse on all three risk "
        "scenarios",
    )


AnyMPPIConfig = MPPIConfig | L1MPPIConfig | SAMPPIConfig


def build_engine(
    cfg: AnyMPPIConfig, params: VehicleParams, device: str, seed: int, control_dt_s: float,
    launches: Launches | None = None, constraints: Constraints | None = None,
) -> MPPIEngine:  # fmt: skip
    """The Warp engine for a config (imports Warp); launches: how the step is launched
    (default: the config's `launches`); constraints: the scenario's, whose barrier the rollouts'
    cost adds (cfg.barrier_weight)."""
    from controller.mppi_engine import MPPIEngine

    return MPPIEngine.build(
        sampler_of(cfg), cfg, cfg, params, device, seed, control_dt_s, l1=cfg.l1, rate_lpf_hz=cfg.rate_lpf_hz,
        cpu_threads=cfg.cpu_threads, augment=cfg.observer and cfg.l1.mode == "input",
        launches=launches if launches is not None else cfg.launches, constraints=constraints,
    )  # fmt: skip


def sampler_of(cfg: AnyMPPIConfig) -> Sampler:
    """The engine's Sampler for a config (imports Warp): its sizes, noise and model uncertainty."""
    from controller.mppi_engine import Sampler

    return Sampler(
        samples=cfg.samples, rollouts=cfg.rollouts, horizon_steps=cfg.horizon_steps, horizon_s=cfg.horizon_s,
        substeps=cfg.substeps, lam=cfg.lambda_, gamma=cfg.gamma, sigma_w=cfg.sigma_w, sigma_u=cfg.sigma_u,
        noise_corr=cfg.noise_corr, spread_tau=cfg.spread_excess / cfg.lambda_ if cfg.cost_scale != "raw" else None,
        scale_quantile=cfg.scale_quantile if cfg.cost_scale == "robust" else None,
        thrust_gain_std=cfg.thrust_gain_std, mass_std=cfg.mass_std, rate_w_std_radps=cfg.rate_w_std_radps,
        delay_std_s=cfg.delay_std_s, uncertainty_process=cfg.uncertainty_process,
    )  # fmt: skip


class MPPIController:
    """Controller protocol around MPPIEngine: the guidance and the outputs. The L1 observer, the
    reference states of the horizon, the rate loop's torque and the rate filter run on the
    engine's device, in its captured step (controller/l1_observer.py is their reference)."""

    def __init__(
        self, cfg: AnyMPPIConfig, params: VehicleParams, control_dt_s: float, device: str, seed: int,
        constraints: Constraints | None = None,
    ) -> None:  # fmt: skip
        """constraints: the scenario's; the rollouts' cost and the guidance NMPC's add their barrier."""

        self.cfg = cfg
        self.name: str = cfg.type
        self.params = params
        self.ref_dt_s = cfg.horizon_s / cfg.horizon_steps
        nm = cfg.nmpc_guidance.nmpc
        guided = cfg.guidance == "on"
        guidance_steps = window_steps(nm.horizon_s, self.ref_dt_s) if guided else 0
        self.ref_steps = max(cfg.horizon_steps, guidance_steps)
        # the guidance gets the reference window as it is (its worker makes the NMPC's states)
        self.constraints = constraints or Constraints()
        self.guidance = (
            make_guidance(cfg.nmpc_guidance, cfg, cfg, params, self.ref_steps + 1, self.constraints) if guided else None
        )
        self.realtime = self.guidance is not None and cfg.nmpc_guidance.mode == "realtime"
        self.device = device
        self.engine = build_engine(cfg, params, device, seed, control_dt_s, constraints=self.constraints)
        if self.guidance is not None:
            self.guidance.ready()  # the simtime worker started beside the engine's build
        self.l1_mode = cfg.l1.mode if cfg.observer else "off"
        self._observe = self.l1_mode == "model"  # the engine's observer feeds its rollouts (and the guidance)
        # input: the engine's observer and L1 input augmentation cancel the matched estimate after
        # the MPPI step (controller/l1_augment.py's L1InputAugmentation, on the device)
        self._augment = self.l1_mode == "input"
        self._engine_observes = self.l1_mode != "off"  # model or input: the engine's observer runs
        self._sigma_est = np.zeros(6)  # the observer's last estimate (telemetry)
        self._min_cost = 0.0
        self._pva = self.engine.ref_buffer  # written in place each step
        diag = cfg.diagnostics if cfg.diagnostics is not None else not device.startswith("cuda")
        self._diag = SampleDiagnostics(self.engine, cfg.samples) if diag else None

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
            "l1": self.l1_mode,
            "output": self.cfg.output,
            "device": self.device,
            "guidance": {"requested": self.cfg.guidance, "active": self.guidance_active},
        }
        if self.guidance is not None:
            info["guidance"] = {"requested": "on", "active": True, **self.guidance.summary()}
        if self._diag is not None:
            info["samples"] = self._diag.summary()
        return info

    def close(self) -> None:
        if self.guidance is not None:
            self.guidance.close()

    def reset(self, t_s: float, state: Array) -> None:
        self.engine.reset(state)
        if self.guidance is not None:
            self.guidance.reset()
        if self._diag is not None:
            self._diag.reset()
        self._sigma_est[:] = 0.0

    def profile_parts(self, state: Array, ref: RefWindow) -> dict[str, Callable[[], object]]:
        """Named callables of the parts of one control step, for `sampi bench profile`."""
        e = self.engine
        n = e.N + 1
        pva = e.pva(ref.pos_w_m[:n], ref.vel_w_mps[:n], ref.acc_w_mps2[:n], ref.yaw_rad[:n])
        observe = self._engine_observes
        parts: dict[str, Callable[[], object]] = {
            "update": lambda: self.update(float(ref.t_s[0]), state, ref),
            "engine_step": lambda: e.control(state, pva, None, observe),
            "graph_replay": e.replay,
            "sample_kernel": e.run_samples,
            "rollout_kernel": e.run_rollouts,
        }
        if observe:
            parts["observer_alone"] = lambda: e.observe(state)
        return parts

    def buffers_mib(self) -> float:
        return self.engine.buffer_bytes() / 2**20

    def telemetry(self) -> dict[str, float]:
        names = ("sigma_fx_n", "sigma_fy_n", "sigma_fz_n", "sigma_tx_nm", "sigma_ty_nm", "sigma_tz_nm")
        out = {n: float(v) for n, v in zip(names, self._sigma_est, strict=True)}
        out["min_cost"] = self._min_cost
        if self._diag is not None:
            out.update(self._diag.last)
        return out

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command:
        e = self.engine
        observe = self._observe
        aux = None
        if self.guidance is not None:
            if self.guidance.due(t_s):
                # the NMPC needs this step's estimate in model mode; otherwise none enters a model
                sigma = e.observe(state) if observe else _NO_ESTIMATE
                self.guidance.post(t_s, state, ref, sigma)
            aux = self.guidance.latest(t_s, self.cfg.horizon_steps, self.ref_dt_s)
        n = self.cfg.horizon_steps + 1
        pva = self._pva
        pva[:, 0:3] = ref.pos_w_m[:n]
        pva[:, 3:6] = ref.vel_w_mps[:n]
        pva[:, 6:9] = ref.acc_w_mps2[:n]
        pva[:, 9] = ref.yaw_rad[:n]
        out = e.control(state, None, aux, self._engine_observes)
        if self._engine_observes:
            self._sigma_est[:] = out[OUT_SIGMA : OUT_SIGMA + 6]
        self._min_cost = float(out[OUT_MIN])
        if self._diag is not None:
            self._diag.record(guided=aux is not None)
        if self._augment:  # [thrust, rates (3), torque (3)] with the matched estimate cancelled
            if self.cfg.output == "wrench":
                return Wrench(float(out[OUT_AUG]), out[OUT_AUG + 4 : OUT_AUG + 7].copy())
            return CTBR(float(out[OUT_AUG]), out[OUT_AUG + 1 : OUT_AUG + 4].copy())
        thrust = float(out[OUT_U])
        if self.cfg.output == "wrench":
            return Wrench(thrust, out[OUT_TAU : OUT_TAU + 3].copy())
        return CTBR(thrust, out[OUT_RATE_F : OUT_RATE_F + 3].copy())


ORIGINS = ("guided_plan", "nominal", "noisy_guided", "noisy_nominal")


class SampleDiagnostics:
    """What the importance weights did at each step, from the engine's buffers after the step:

    - ess: the effective sample size (sum w)^2 / sum w^2 of Eq. (6)'s weights, in samples (1: the
      weighted mean is the argmin; K: a plain average);
    - winner origin: the sample of largest weight is the guidance plan itself (k = 0), the
      previous plan (k = 1), or a noisy sample around either (even k around U_aux, odd around the
      nominal; without guidance every sample is around the nominal);
    - variance_changed: the sample that minimises mean + gamma var is not the one that minimises
      the mean alone (the sensitivity term changed the choice; 0 with L = 1 or gamma = 0);
    - cost_scale: the step's cost scale of Eq. (6) (cost_scale spread or robust; in cost units),
      against which gamma S is weighed.
    """

    def __init__(self, engine: MPPIEngine, samples: int) -> None:
        self.engine = engine
        self.K = samples
        self.last: dict[str, float] = {}
        self.reset()

    def reset(self) -> None:
        self.ess: list[float] = []
        self.origins = dict.fromkeys(ORIGINS, 0)
        self.changed = 0
        self.steps = 0
        self.scales: list[float] = []

    def record(self, guided: bool) -> None:
        views = self.engine.sample_views()
        w, mean, total = views["weights"], views["mean"], views["total"]
        s1 = float(w.sum())
        s2 = float((w * w).sum())
        ess = s1 * s1 / s2 if s2 > 0 else float("nan")
        best = int(np.argmax(w))
        if best == 0 and guided:
            origin = "guided_plan"
        elif best <= 1:
            origin = "nominal"
        elif guided and best % 2 == 0:
            origin = "noisy_guided"
        else:
            origin = "noisy_nominal"
        changed = int(np.argmin(mean)) != int(np.argmin(total))
        scale = float(views["scale"][0])
        self.scales.append(scale)
        self.ess.append(ess)
        self.origins[origin] += 1
        self.changed += changed
        self.steps += 1
        self.last = {
            "ess": ess, "ess_frac": ess / self.K, "winner": float(best), "variance_changed": float(changed),
            "cost_scale": scale,
        }  # fmt: skip

    def summary(self) -> dict[str, object]:
        ess = np.asarray(self.ess, dtype=float)
        pct = {f"p{q}": float(np.percentile(ess, q)) for q in (10, 90)} if ess.size else {}
        return {
            "ess": {"median": float(np.median(ess)) if ess.size else None, **pct, "of_K": self.K},
            "ess_frac_median": float(np.median(ess)) / self.K if ess.size else None,
            "winner_origin": {k: v / self.steps for k, v in self.origins.items()} if self.steps else {},
            "variance_changed_frac": self.changed / self.steps if self.steps else None,
            "cost_scale_median": float(np.median(self.scales)) if self.scales else None,
            "steps": self.steps,
        }


_NO_ESTIMATE = np.zeros(6)  # sigma_hat for the guidance when the estimate is not in the models

# the engine's float64 output (controller.mppi_kernels.OUT_*; here without importing Warp)
OUT_U, OUT_MIN, OUT_RATE_F, OUT_TAU, OUT_SIGMA, OUT_AUG = 0, 7, 8, 11, 14, 20
