"""A PX4-like quadrotor plant: rigid body (RK4), four lagged motors, a quad-X mixer with PX4's
desaturation priorities, and a PX4-structured body-rate PID.

It accepts what PX4 accepts in offboard mode, collective thrust plus body rates (CTBR), and also
a direct wrench (collective thrust plus body torques) for controllers that output torques.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from harness.core import (
    CTBR,
    RATE,
    Array,
    Command,
    Effect,
    StrictModel,
    VehicleParams,
    Wrench,
    allocation_matrix,
    lag_alpha,
    rk4_step,
)
from harness.plants.base import PlantConfigBase


class RateGains(StrictModel):
    """Body-rate PID, PX4 structure (P on error, I with a clamp, D on the measured rate, FF).

    Gains are angular accelerations per rate error so that they scale with the inertia:
    tau = J (P e + I int(e) - D d(omega)/dt + FF omega_sp). The defaults reach 90% of a roll-rate
    step in about 0.1 s with under 10% overshoot against the 33 ms motors (tests/test_plant.py).
    """

    p: tuple[float, float, float] = (25.0, 25.0, 10.0)
    i: tuple[float, float, float] = (25.0, 25.0, 10.0)
    d: tuple[float, float, float] = (0.4, 0.4, 0.0)
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    i_limit: tuple[float, float, float] = (30.0, 30.0, 15.0)  # clamp on I * int(e), rad/s^2


class PX4LikeConfig(PlantConfigBase):
    """The native plant: the core rigid-body dynamics (linear drag on the air-relative velocity)
    behind lagged motors, a quad-X mixer and a PX4-style rate PID."""

    type: Literal["px4_like"] = "px4_like"
    rate_gains: RateGains = Field(default_factory=RateGains)


class RateController:
    """PX4-style body-rate PID run at the plant rate. Inputs and outputs in FLU."""

    def __init__(self, gains: RateGains, params: VehicleParams) -> None:
        self.p = np.asarray(gains.p)
        self.i = np.asarray(gains.i)
        self.d = np.asarray(gains.d)
        self.ff = np.asarray(gains.ff)
        self.i_limit = np.asarray(gains.i_limit)
        self.inertia = params.inertia
        self.integral = np.zeros(3)
        self.prev_rate: Array | None = None

    def reset(self) -> None:
        self.integral = np.zeros(3)
        self.prev_rate = None

    def update(self, rate_sp_radps: Array, rate_radps: Array, dt_s: float) -> Array:
        err = rate_sp_radps - rate_radps
        rate_dot = np.zeros(3) if self.prev_rate is None else (rate_radps - self.prev_rate) / dt_s
        self.prev_rate = rate_radps.copy()
        self.integral = np.clip(self.integral + self.i * err * dt_s, -self.i_limit, self.i_limit)
        acc = self.p * err + self.integral - self.d * rate_dot + self.ff * rate_sp_radps
        return self.inertia * acc


class Mixer:
    """Quad-X mixer: wrench -> four motor thrusts within [min, max].

    Desaturation follows PX4's priorities: roll and pitch first, then collective thrust (shifted
    uniformly to fit), then yaw (scaled down to what is left).
    """

    def __init__(self, params: VehicleParams) -> None:
        self.alloc = allocation_matrix(params)
        self.alloc_inv = np.linalg.inv(self.alloc)
        self.t_min = params.motor_thrust_min_n
        self.t_max = params.motor_thrust_max_n

    def mix(self, thrust_n: float, torque_b_nm: Array) -> Array:
        lo, hi = self.t_min, self.t_max
        base = self.alloc_inv[:, 0] * thrust_n
        rp = self.alloc_inv[:, 1] * torque_b_nm[0] + self.alloc_inv[:, 2] * torque_b_nm[1]
        spread = rp.max() - rp.min()
        if spread > hi - lo:  # roll/pitch alone exceed the motor range: scale them down
            rp *= (hi - lo) / spread
        m = base + rp
        if m.max() > hi:
            m -= m.max() - hi
        if m.min() < lo:
            m += lo - m.min()
        yaw = self.alloc_inv[:, 3] * torque_b_nm[2]
        scale = 1.0
        for mi, yi in zip(m, yaw, strict=True):
            if yi > 0:
                scale = min(scale, max(hi - mi, 0.0) / yi)
            elif yi < 0:
                scale = min(scale, max(mi - lo, 0.0) / -yi)
        return np.clip(m + scale * yaw, lo, hi)

    def wrench(self, motor_thrusts_n: Array) -> Array:
        """[f_T, tau_x, tau_y, tau_z] (4,) produced by the motor thrusts."""
        return self.alloc @ motor_thrusts_n


class PX4LikePlant:
    """The native plant. Integrates at whatever dt_s the runner steps it (1 kHz by default)."""

    name = "px4_like"

    def __init__(self, params: VehicleParams, config: PX4LikeConfig | None = None) -> None:
        self.params = params
        self.config = config or PX4LikeConfig()
        self.rate_ctrl = RateController(self.config.rate_gains, params)
        self.mixer = Mixer(params)
        self._state = np.zeros(13)
        self._motor_cmd = np.zeros(4)  # normalized motor command t in [0, 1], after the lag

    @property
    def state(self) -> Array:
        return self._state.copy()

    @property
    def motor_thrusts_n(self) -> Array:
        return self.params.thrust_from_command(self._motor_cmd)

    def reset(self, state: Array) -> None:
        """Start at `state` with the motors spun up to hover thrust."""
        self._state = np.asarray(state, dtype=float).copy()
        self._motor_cmd = self.params.command_from_thrust(np.full(4, self.params.hover_thrust_n / 4.0))
        self.rate_ctrl.reset()

    def info(self) -> dict[str, object]:
        return {"type": self.name, "vehicle": self.params.name}

    def step(self, dt_s: float, command: Command, effect: Effect) -> None:
        if isinstance(command, CTBR):
            torque_sp = self.rate_ctrl.update(np.asarray(command.rate_b_radps), self._state[RATE], dt_s)
        elif isinstance(command, Wrench):
            torque_sp = np.asarray(command.torque_b_nm, dtype=float)
        else:  # pragma: no cover - the type union is closed
            raise TypeError(f"unknown command {command!r}")
        motor_sp = self.mixer.mix(float(command.thrust_n), torque_sp)
        cmd_sp = self.params.command_from_thrust(motor_sp)
        alpha = lag_alpha(dt_s, self.params.motor_tau_s)
        self._motor_cmd = self._motor_cmd + alpha * (cmd_sp - self._motor_cmd)
        w = self.mixer.wrench(self.motor_thrusts_n)
        self._state = rk4_step(
            self._state, dt_s, w[0], w[1:], self.params, effect.force_b_n, effect.torque_b_nm, effect.air_vel_w_mps
        )
