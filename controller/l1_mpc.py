"""`l1_mpc`: the paper's L1-MPC baseline ([4]: an L1 augmentation of an MPC): the CasADi NMPC
solved at the control rate (every control step, 100 Hz: its 2-3 ms solve fits the 10 ms period, as
the paper's 3.21 ms on the Jetson does; in simulated time the solve never delays the flight, its
wall time is recorded), and by default (`l1: input`) the L1 adaptive augmentation of
controller.l1_augment after it: the NMPC plans on the nominal model and the matched uncertainty
(body-z force, torques), estimated and filtered as L1Quad does, is cancelled at the input.
`l1: model` keeps the older variant that feeds the estimate into the NMPC's model instead (the
mechanism of SA-MPPI itself). Outputs collective thrust and body rates (CTBR)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from controller.l1_augment import L1InputAugmentation
from controller.l1_observer import L1Config, L1Observer, l1_from_yaml
from controller.nmpc import NMPCConfig, NMPCSpec, make_nmpc, reference_states
from harness.core import (
    CTBR,
    RATE,
    Array,
    Command,
    Constraints,
    ControllerConfigBase,
    RateLoop,
    RefWindow,
    TrackingCost,
    VehicleParams,
    lowpass_alpha,
    percentiles,
    rate_loop_torque,
)


class L1MPCConfig(ControllerConfigBase, TrackingCost, RateLoop):
    type: Literal["l1_mpc"] = "l1_mpc"
    nmpc: NMPCConfig = Field(default_factory=NMPCConfig)
    l1: L1Config = Field(default_factory=lambda: L1Config(mode="input"))
    observer: bool = True
    rate_lpf_hz: float | None = Field(30.0, gt=0)

    @field_validator("l1", mode="before")
    @classmethod
    def _l1_shorthand(cls, v: object) -> object:
        return l1_from_yaml(v)


class L1MPC:
    realtime = False

    def __init__(
        self, cfg: L1MPCConfig, params: VehicleParams, control_dt_s: float, constraints: Constraints | None = None
    ) -> None:
        """constraints: the scenario's; the NMPC's cost adds their barrier (cfg.barrier_weight)."""
        self.cfg = cfg
        self.control_dt_s = control_dt_s
        self.name: str = cfg.type
        self.params = params
        self.nmpc = make_nmpc(NMPCSpec.of(cfg.nmpc, cfg, cfg, constraints), params)
        self.ref_steps = cfg.nmpc.horizon_steps
        self.ref_dt_s = cfg.nmpc.horizon_s / cfg.nmpc.horizon_steps
        self.mode = cfg.l1.mode if cfg.observer else "off"
        self._gain = np.asarray(cfg.rate_gain)
        self.observer = L1Observer(params, cfg.l1, control_dt_s) if self.mode == "model" else None
        self.augment = (
            L1InputAugmentation(params, cfg.l1, self._gain, control_dt_s) if self.mode == "input" else None
        )
        self.alpha = lowpass_alpha(control_dt_s, cfg.rate_lpf_hz)
        self._sigma = np.zeros(6)
        self._last = (params.hover_thrust_n, np.zeros(3))
        self._rate_f = np.zeros(3)
        self._solve_ms: list[float] = []
        self._failures = 0

    def reset(self, t_s: float, state: Array) -> None:
        self.nmpc.reset()
        if self.observer is not None:
            self.observer.reset(state)
        if self.augment is not None:
            self.augment.reset(state)
        self._rate_f = state[RATE].copy()
        self._last = (self.params.hover_thrust_n, np.zeros(3))

    def telemetry(self) -> dict[str, float]:
        names = ("sigma_fx_n", "sigma_fy_n", "sigma_fz_n", "sigma_tx_nm", "sigma_ty_nm", "sigma_tz_nm")
        sigma = self.augment.sigma_raw if self.augment is not None else self._sigma
        return {n: float(v) for n, v in zip(names, sigma, strict=True)}

    def info(self) -> dict[str, object]:
        ms = self._solve_ms
        return {
            "N": self.cfg.nmpc.horizon_steps,
            "horizon_s": self.cfg.nmpc.horizon_s,
            "solver": self.cfg.nmpc.solver,
            "observer": self.cfg.observer,
            "l1": self.mode,
            "solve_ms": percentiles(ms, (50, 99)),
            "failures": self._failures,
        }

    def close(self) -> None:
        pass

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command:
        if self.observer is not None:
            self._sigma = self.observer.update(state, self._last[0], self._last[1])
        if self.augment is not None:
            self.augment.update(state)
        sol = self.nmpc.solve(
            state, reference_states(ref, self.params.gravity_mps2), self._sigma, elapsed_s=self.control_dt_s
        )
        self._solve_ms.append(sol.solve_ms)
        if not sol.ok:  # keep flying the last command's thrust, level the rates
            self._failures += 1
            u = np.array([self._last[0], 0.0, 0.0, 0.0])
        else:
            u = sol.u[0]
        tau = rate_loop_torque(self.params.inertia, self._gain, u[1:], state[RATE])
        self._last = (float(u[0]), tau)
        self._rate_f = self._rate_f + self.alpha * (u[1:] - self._rate_f)
        cmd = CTBR(float(u[0]), self._rate_f.copy())
        if self.augment is not None:
            cmd = self.augment.augment(cmd, state, tau)
        return cmd
