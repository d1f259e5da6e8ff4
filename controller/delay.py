"""Delay compensation: any controller, behind a rig with delay, decides on the state its command
will meet.

The state a controller reads is state_delay_s old (the rig's nominal: latency, half a sample
period, half a grid), and its command acts command_delay_s after the tick (compute time, link).
The wrapper predicts the state read forward through the model to the time its command will act,
with the commands still in flight (those issued before and acting in that span, each from the
time it acts), and hands the inner controller that state, the reference at that time and that
time: so the observer inside an L1 controller is fed a state and the command that produced it
consistently timed, instead of a late state against the current command (which it reads as a
disturbance: the closed delayed loop that flew sa_mppi 0.39 m off the circle at 20 + 10 ms).

The model is the controllers' own (harness.core.dynamics with the rate-loop model tau = J K_w
(omega_cmd - omega)), without a disturbance: over the 10-40 ms predicted, an unmodeled 2 N force
moves a 0.77 kg vehicle 0.1-2 mm, and the state read carries the disturbance's effect up to its
stamp. Shapes: x (13,) as harness.core.state.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from harness.core import CTBR, Array, Command, Controller, RefWindow, VehicleParams, rk4_step
from harness.core.dynamics import rate_loop_torque

PREDICT_STEP_S = 0.005  # RK4 steps of the prediction (3 in a 13.5 ms span)


def shifted(ref: RefWindow, lead_s: float) -> RefWindow:
    """The reference window lead_s later: each row linear between the window's points (the last
    segment's slope beyond its end), times lead_s later."""
    if lead_s == 0.0:
        return ref
    t = np.asarray(ref.t_s, dtype=float)
    if t.size < 2:
        return RefWindow(t_s=t + lead_s, pos_w_m=ref.pos_w_m + lead_s * ref.vel_w_mps, vel_w_mps=ref.vel_w_mps,
                         acc_w_mps2=ref.acc_w_mps2, yaw_rad=ref.yaw_rad)  # fmt: skip
    tq = t + lead_s

    def at(v: Array) -> Array:
        v = np.asarray(v, dtype=float)
        i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
        w = (tq - t[i]) / (t[i + 1] - t[i])
        w = w.reshape((-1,) + (1,) * (v.ndim - 1))
        return v[i] + w * (v[i + 1] - v[i])

    return RefWindow(t_s=tq, pos_w_m=at(ref.pos_w_m), vel_w_mps=at(ref.vel_w_mps), acc_w_mps2=at(ref.acc_w_mps2),
                     yaw_rad=at(ref.yaw_rad))  # fmt: skip


class DelayCompensated:
    """A Controller around another: the same commands, decided on the predicted state."""

    def __init__(
        self, inner: Controller, params: VehicleParams, state_delay_s: float, command_delay_s: float,
        rate_gain: tuple[float, float, float], rate_lowpass_alpha: float = 1.0,
    ) -> None:
        self.inner = inner
        self.params = params
        self.state_delay_s, self.command_delay_s = state_delay_s, command_delay_s
        self.rate_gain = np.asarray(rate_gain, dtype=float)
        self.inertia = np.asarray(params.inertia_kgm2, dtype=float)
        self.name = inner.name
        self.ref_steps, self.ref_dt_s, self.realtime = inner.ref_steps, inner.ref_dt_s, inner.realtime
        self._issued: deque[tuple[float, Command]] = deque()  # (acts at, command)
        self._hover: Command = CTBR(params.hover_thrust_n, np.zeros(3))
        self.alpha = rate_lowpass_alpha  # the rig's low-pass on the rates sent: what the vehicle flies
        self._filtered: Array | None = None
        self.predicted_m = float("nan")  # how far the last prediction moved the position

    def reset(self, t_s: float, state: Array) -> None:
        self._issued.clear()
        self._filtered = None
        self.inner.reset(t_s, state)

    def predict(self, t_s: float, state: Array) -> Array:
        """The state read at t_s (state_delay_s old) at t_s + command_delay_s."""
        t0, t1 = t_s - self.state_delay_s, t_s + self.command_delay_s
        x = np.array(state, dtype=float)
        acting = self._hover
        for act, cmd in self._issued:  # the command acting at t0
            if act <= t0:
                acting = cmd
        changes = [(act, cmd) for act, cmd in self._issued if t0 < act < t1]
        t = t0
        for until, nxt in [*changes, (t1, None)]:
            span = until - t
            n = max(1, math.ceil(span / PREDICT_STEP_S - 1e-9)) if span > 0 else 0
            for _ in range(n):
                x = self._step(x, span / n, acting)
            t = until
            if nxt is not None:
                acting = nxt
        return x

    def _step(self, x: Array, dt_s: float, cmd: Command) -> Array:
        if isinstance(cmd, CTBR):
            torque = rate_loop_torque(self.inertia, self.rate_gain, np.asarray(cmd.rate_b_radps), x[10:13])
        else:
            torque = np.asarray(cmd.torque_b_nm, dtype=float)
        return rk4_step(x, dt_s, float(cmd.thrust_n), torque, self.params)

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command:
        x = self.predict(t_s, state)
        self.predicted_m = float(np.linalg.norm(x[:3] - np.asarray(state[:3])))
        lead = self.command_delay_s
        cmd = self.inner.update(t_s + lead, x, shifted(ref, lead))
        flown = cmd
        if self.alpha < 1.0 and isinstance(cmd, CTBR):  # the rates as the rig's low-pass sends them
            rates = np.asarray(cmd.rate_b_radps, dtype=float)
            f = rates.copy() if self._filtered is None else self._filtered + self.alpha * (rates - self._filtered)
            self._filtered = f
            flown = CTBR(cmd.thrust_n, f)
        self._issued.append((t_s + lead, flown))
        while len(self._issued) > 2 and self._issued[1][0] <= t_s - self.state_delay_s:
            self._issued.popleft()  # acting before the oldest state read from now on
        return cmd

    def telemetry(self) -> dict[str, float]:
        return {**self.inner.telemetry(), "predicted_m": self.predicted_m}

    def info(self) -> dict[str, object]:
        return {**self.inner.info(), "delay_compensation": {"state_delay_s": self.state_delay_s,
                                                            "command_delay_s": self.command_delay_s}}  # fmt: skip

    def close(self) -> None:
        self.inner.close()
