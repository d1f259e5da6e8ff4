"""L1 adaptive augmentation at the input, for the baselines as the paper cites them.

- L1-MPPI (Pravitra et al., the paper's [12]): MPPI plans on the nominal model; an L1 adaptive
  controller after it estimates the matched uncertainty and cancels it at the input.
- L1-MPC (the paper's [4]): the same augmentation after an MPC.

The matched uncertainty of a quadrotor is what its inputs can act on directly: the force along
body z (collective thrust) and the three body torques. The lateral body forces are unmatched and
are not compensated here (the paper's SA-MPPI, instead, feeds the whole estimate into its
rollouts). The estimate comes from the same piecewise-constant L1 observer (controller.l1_observer)
run without its own filter, and is low-pass filtered as L1Quad does (Wu et al., "L1Quad: L1
adaptive augmentation of geometric control for agile quadrotors with performance guarantees"):
one first-order filter on the thrust channel, two in cascade on the moment channel. The default
bandwidths, 30 rad/s (thrust) and 5 and 15 rad/s (moments), are L1Quad's real-flight values of
its CTOFFQ1THRUST, CTOFFQ1MOMENT and CTOFFQ2MOMENT parameters as we read them.

The augmentation on a CTBR command: thrust_n - f_z,filtered; the torque part enters through the
rate-loop model tau = J K_w (omega_cmd - omega), so omega_cmd - tau_filtered / (J K_w).
"""

from __future__ import annotations

import numpy as np

from controller.l1_observer import InputFilterConfig, L1Config, L1Observer
from harness.core import CTBR, Array, VehicleParams, lag_alpha


class L1InputAugmentation:
    """Call `update(state)` once per control step before the baseline's command is augmented by
    `augment()`; the observer is told the command actually applied (baseline + augmentation)."""

    def __init__(self, params: VehicleParams, observer: L1Config, rate_gain: Array, dt_s: float) -> None:
        cfg: InputFilterConfig = observer.input_filter
        # the observer without its own output filter: L1Quad's filters below take its place
        raw = observer.model_copy(update={"force_cutoff_hz": None, "torque_cutoff_hz": None})
        self.observer = L1Observer(params, raw, dt_s)
        self.params = params
        self.cfg = cfg
        self.gain = np.asarray(rate_gain, dtype=float)
        self.a_thrust = lag_alpha(dt_s, 1.0 / cfg.thrust_cutoff_radps)
        self.a_m1 = lag_alpha(dt_s, 1.0 / cfg.moment_cutoff1_radps)
        self.a_m2 = lag_alpha(dt_s, 1.0 / cfg.moment_cutoff2_radps)
        self.sigma_raw = np.zeros(6)
        self.fz_f = 0.0
        self.tau_f1 = np.zeros(3)
        self.tau_f = np.zeros(3)
        self._applied_thrust = params.hover_thrust_n
        self._applied_tau = np.zeros(3)

    def reset(self, state: Array) -> None:
        self.observer.reset(state)
        self.sigma_raw = np.zeros(6)
        self.fz_f = 0.0
        self.tau_f1 = np.zeros(3)
        self.tau_f = np.zeros(3)
        self._applied_thrust = self.params.hover_thrust_n
        self._applied_tau = np.zeros(3)

    def update(self, state: Array) -> Array:
        """Advance the observer with the last applied input and filter the matched part.
        Returns the filtered matched estimate [f_z (N), tau (3, N m)]."""
        self.sigma_raw = self.observer.update(state, self._applied_thrust, self._applied_tau).copy()
        self.fz_f += self.a_thrust * (self.sigma_raw[2] - self.fz_f)
        self.tau_f1 += self.a_m1 * (self.sigma_raw[3:] - self.tau_f1)
        self.tau_f += self.a_m2 * (self.tau_f1 - self.tau_f)
        return np.concatenate([[self.fz_f], self.tau_f])

    def augment(self, cmd: CTBR, state: Array, baseline_tau_nm: Array) -> CTBR:
        """The baseline's command with the matched uncertainty cancelled. baseline_tau_nm: the
        torque the rate loop makes of the baseline command (what the observer would have been
        told without the augmentation)."""
        inertia = self.params.inertia
        thrust = float(np.clip(cmd.thrust_n - self.fz_f, 0.0, self.params.collective_max_n))
        rates = np.asarray(cmd.rate_b_radps, dtype=float) - self.tau_f / (inertia * self.gain)
        self._applied_thrust = thrust
        self._applied_tau = np.asarray(baseline_tau_nm, dtype=float) - self.tau_f
        return CTBR(thrust, rates)
