"""L1 disturbance observer (paper IV-A; structure of L1Quad): estimates the body-frame force and
torque disturbance sigma_hat = [delta_f (3), delta_tau (3)] from the measured state and the
applied input.

State predictor on v and omega (Hurwitz A_v, A_omega), with the model of harness.core::

    v_hat'     = g + R (f_T e3 - D R^T v) / m + sigma_v + A_v (v_hat - v)
    omega_hat' = J^-1 (tau - omega x J omega) + sigma_omega + A_omega (omega_hat - omega)

Piecewise-constant adaptation at the sampling time T: with x~ = x_hat - x and a scalar A = a,
sigma = -Phi^-1 e^{aT} x~, Phi = (e^{aT} - 1) / a, i.e. sigma = -a e^{aT} / (e^{aT} - 1) x~.
That law settles at e^{aT} times the true sigma (x~ -> -Phi sigma), so the estimate reported is
the predictor's balance sigma_hat + a x~, which is unbiased; then, in body units,
delta_f = m R^T sigma_v and delta_tau = J sigma_omega, each through a first-order low-pass filter
(cut-offs force_cutoff_hz, torque_cutoff_hz).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

from harness.core import QUAT, RATE, VEL, Array, StrictModel, VehicleParams, dynamics, lowpass_alpha, quat_to_rot


class InputFilterConfig(StrictModel):
    """L1Quad's filters on the matched estimate for the input augmentation (controller.l1_augment):
    one first-order filter on thrust, two in cascade on the moments, rad/s."""

    thrust_cutoff_radps: float = Field(30.0, gt=0)
    moment_cutoff1_radps: float = Field(5.0, gt=0)
    moment_cutoff2_radps: float = Field(15.0, gt=0)


class L1Config(StrictModel):
    """The observer, and where its estimate goes: `model` feeds sigma_hat into the controller's
    prediction model (the SA-MPPI way); `input` cancels the matched part at the input after the
    controller (the cited L1-MPPI and L1-MPC baselines; controller.l1_augment). A bare string
    `l1: model` or `l1: input` in a scenario sets the mode alone."""

    mode: Literal["model", "input"] = "model"
    input_filter: InputFilterConfig = Field(default_factory=InputFilterConfig)
    a_v: float = Field(-5.0, lt=0, description="predictor pole on v, 1/s")
    a_omega: float = Field(-10.0, lt=0, description="predictor pole on omega, 1/s")
    force_cutoff_hz: float | None = Field(3.0, gt=0, description="output filter; None: unfiltered")
    torque_cutoff_hz: float | None = Field(3.0, gt=0, description="output filter; None: unfiltered")
    estimate_torque: bool = True


def l1_from_yaml(v: Any) -> Any:
    """`l1: model` / `l1: input` as shorthand for {mode: ...} (a field validator's helper)."""
    return {"mode": v} if isinstance(v, str) else v


class L1Observer:
    """Call `update(state, thrust_n, torque_b_nm)` once per sample with the input applied over
    the interval that just ended; `sigma_hat` (6,) is the filtered estimate."""

    def __init__(self, params: VehicleParams, cfg: L1Config, dt_s: float) -> None:
        self.params = params
        self.cfg = cfg
        self.dt_s = dt_s
        self.gain_v = _adaptation_gain(cfg.a_v, dt_s)
        self.gain_w = _adaptation_gain(cfg.a_omega, dt_s)
        self.alpha_f = lowpass_alpha(dt_s, cfg.force_cutoff_hz)
        self.alpha_t = lowpass_alpha(dt_s, cfg.torque_cutoff_hz)
        self.sigma_hat = np.zeros(6)
        self._v_hat = np.zeros(3)
        self._w_hat = np.zeros(3)
        self._sigma_v = np.zeros(3)
        self._sigma_w = np.zeros(3)
        self._prev: Array | None = None
        self._inertia = params.inertia

    def reset(self, state: Array) -> None:
        self._v_hat = state[VEL].copy()
        self._w_hat = state[RATE].copy()
        self._sigma_v = np.zeros(3)
        self._sigma_w = np.zeros(3)
        self.sigma_hat = np.zeros(6)
        self._prev = state.copy()

    def update(self, state: Array, thrust_n: float, torque_b_nm: Array) -> Array:
        """Advance the predictor over the last interval, adapt, filter; returns sigma_hat (6,)."""
        if self._prev is None:
            self.reset(state)
            return self.sigma_hat
        p = self.params
        prev = self._prev
        dt = self.dt_s
        v, w = prev[VEL], prev[RATE]
        j = self._inertia
        xdot = dynamics(prev, thrust_n, torque_b_nm, p)  # the model, with no disturbance
        acc, w_dot = xdot[VEL], xdot[RATE]
        self._v_hat = self._v_hat + dt * (acc + self._sigma_v + self.cfg.a_v * (self._v_hat - v))
        self._w_hat = self._w_hat + dt * (w_dot + self._sigma_w + self.cfg.a_omega * (self._w_hat - w))

        err_v = self._v_hat - state[VEL]
        err_w = self._w_hat - state[RATE]
        self._sigma_v = -self.gain_v * err_v
        self._sigma_w = -self.gain_w * err_w
        # The piecewise-constant law settles at e^{aT} sigma with x~ = -Phi sigma; the balance of
        # the predictor, sigma = sigma_hat + A x~, is the unbiased estimate reported.
        r_now = quat_to_rot(state[QUAT])
        force_b = p.mass_kg * (r_now.T @ (self._sigma_v + self.cfg.a_v * err_v))
        torque_b = j * (self._sigma_w + self.cfg.a_omega * err_w) if self.cfg.estimate_torque else np.zeros(3)
        self.sigma_hat[:3] += self.alpha_f * (force_b - self.sigma_hat[:3])
        self.sigma_hat[3:] += self.alpha_t * (torque_b - self.sigma_hat[3:])
        self._prev = state.copy()
        return self.sigma_hat


def _adaptation_gain(a: float, dt_s: float) -> float:
    e = math.exp(a * dt_s)
    return a * e / (e - 1.0)
