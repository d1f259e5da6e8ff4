"""The rig's inner loop: PX4's rate controller as PX4 runs it, in place of the plant's own.

The gyro (the true body rates, plus white noise of gyro_noise_radps) is low-passed at
gyro_cutoff_hz every plant step (PX4: IMU_GYRO_CUTOFF), and its derivative at dgyro_cutoff_hz
(IMU_DGYRO_CUTOFF); PX4's rate PID (harness.core.RateController, the plants' own law and gains)
runs at rate_hz (IMU_GYRO_RATEMAX) on those, and its torque is held over the plant steps between
two runs. The plant is then given the collective thrust and that torque (a Wrench: its mixer and
motors, not its own rate loop). The filtered gyro is also what the controller reads as the body
rates (PX4's vehicle_angular_velocity).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from harness.core import (
    CTBR,
    Array,
    Command,
    RateController,
    RateGains,
    StrictModel,
    VehicleParams,
    Wrench,
    lowpass_alpha,
)


class InnerLoopConfig(StrictModel):
    """PX4's rate loop (the defaults are PX4 v1.16's parameter defaults)."""

    rate_hz: float = Field(400.0, gt=0, le=8000, description="the rate controller's rate (IMU_GYRO_RATEMAX)")
    gyro_cutoff_hz: float = Field(40.0, gt=0, description="the gyro's low-pass (IMU_GYRO_CUTOFF)")
    dgyro_cutoff_hz: float = Field(30.0, gt=0, description="the rate derivative's low-pass (IMU_DGYRO_CUTOFF)")
    gyro_noise_radps: float = Field(0.0, ge=0, description="white noise on the gyro, per axis, before the filter")


class InnerLoop:
    """step(t_us, cmd, rate_b_radps) every plant step -> the command the plant flies."""

    def __init__(
        self, cfg: InnerLoopConfig, gains: RateGains, params: VehicleParams, plant_dt_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.cfg, self.rng = cfg, rng
        self.pid = RateController(gains, params)
        self.dt_s = plant_dt_s
        self.period_us = round(1e6 / cfg.rate_hz)
        self.a_gyro = lowpass_alpha(plant_dt_s, cfg.gyro_cutoff_hz)
        self.a_dgyro = lowpass_alpha(plant_dt_s, cfg.dgyro_cutoff_hz)
        self.gyro_f: Array | None = None  # (3,) the filtered body rates, FLU
        self.dgyro_f = np.zeros(3)
        self._prev_gyro_f: Array | None = None
        self._next_us = 0
        self._last_run_us: int | None = None
        self._torque = np.zeros(3)
        self._held: Wrench | None = None
        self.runs = 0

    def reset(self, rate_b_radps: Array) -> None:
        self.gyro_f = np.array(rate_b_radps, dtype=float)
        self._prev_gyro_f = self.gyro_f.copy()
        self.dgyro_f = np.zeros(3)
        self.pid.reset()
        self._next_us, self._last_run_us = 0, None

    def filter(self, rate_b_radps: Array) -> Array:
        """One plant step of the gyro path; the filtered rates (3,)."""
        g = np.asarray(rate_b_radps, dtype=float)
        if self.cfg.gyro_noise_radps > 0:
            g = g + self.rng.normal(0.0, self.cfg.gyro_noise_radps, 3)
        if self.gyro_f is None:
            self.reset(g)
        assert self.gyro_f is not None and self._prev_gyro_f is not None
        self._prev_gyro_f = self.gyro_f
        self.gyro_f = self.gyro_f + self.a_gyro * (g - self.gyro_f)
        self.dgyro_f = self.dgyro_f + self.a_dgyro * ((self.gyro_f - self._prev_gyro_f) / self.dt_s - self.dgyro_f)
        return self.gyro_f

    def step(self, t_us: int, cmd: Command) -> Command:
        """The command for this plant step (the gyro filtered up to the state it starts from): a CTBR becomes the
        thrust and the PID's torque, updated at rate_hz and held between; a Wrench passes."""
        if not isinstance(cmd, CTBR):
            return cmd
        if t_us >= self._next_us:
            dt = self.period_us * 1e-6 if self._last_run_us is None else (t_us - self._last_run_us) * 1e-6
            sx, sy, sz = (float(v) for v in cmd.rate_b_radps)
            wx, wy, wz = (float(v) for v in (self.gyro_f if self.gyro_f is not None else np.zeros(3)))
            dx, dy, dz = (float(v) for v in self.dgyro_f)
            self._torque = np.array(self.pid.update3_with_rate_dot(sx, sy, sz, wx, wy, wz, dx, dy, dz, dt), dtype=float)
            self._last_run_us = t_us
            self._next_us = max(self._next_us + self.period_us, t_us + 1)
            self.runs += 1
            self._held = None
        if self._held is None or self._held.thrust_n != cmd.thrust_n:  # (held between runs: no new object)
            self._held = Wrench(cmd.thrust_n, self._torque)
        return self._held

    def info(self) -> dict[str, object]:
        return {**self.cfg.model_dump(), "runs": self.runs}
