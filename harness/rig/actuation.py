"""The rig's actuation parts: what a motor gives for what it is commanded, on the real vehicle.

    battery   the thrust every motor gives falls by sag_frac over over_s (linearly, then held): a
              pack's voltage sag under load, which the autopilot does not see
    motors    per-motor thrust factors 1 + thrust_spread * N(0, 1), drawn once from the run's seed
              (props, motors and ESCs that are not alike)

Both are a per-motor factor k_i(t) on the thrust the plant's motors make; the rig applies the
difference as an external wrench, alloc @ ((k - 1) * T) from the plant's motor thrusts T at the
start of each plant step (one step late: 1 ms against a 33 ms motor), so every plant has it.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from harness.core import Array, Effect, StrictModel, VehicleParams, allocation_matrix


class BatteryConfig(StrictModel):
    """A thrust loss over the flight (0: none)."""

    sag_frac: float = Field(0.0, ge=0, lt=1.0, description="the thrust a command gives falls by this much")
    over_s: float = Field(600.0, gt=0, description="... over this long, linearly, then held")


class MotorsConfig(StrictModel):
    """Motors that are not alike (0: identical)."""

    thrust_spread: float = Field(0.0, ge=0, le=0.5, description="std of the per-motor thrust factors")


class Actuation:
    """The motors' factors k (4,) at time t, and the wrench that makes the difference."""

    def __init__(
        self, battery: BatteryConfig, motors: MotorsConfig, params: VehicleParams, rng: np.random.Generator
    ) -> None:
        self.battery = battery
        self.motors = motors
        self.alloc = allocation_matrix(params)  # (4, 4): [f_T, tau] = alloc @ T
        self.spread = 1.0 + motors.thrust_spread * rng.normal(0.0, 1.0, 4) if motors.thrust_spread > 0 else np.ones(4)

    @property
    def active(self) -> bool:
        return self.battery.sag_frac > 0 or self.motors.thrust_spread > 0

    def factors(self, t_s: float) -> Array:
        sag = 1.0 - self.battery.sag_frac * min(t_s / self.battery.over_s, 1.0)
        return self.spread * sag

    def effect(self, t_s: float, motor_thrusts_n: Array) -> Effect:
        w = self.alloc @ ((self.factors(t_s) - 1.0) * np.asarray(motor_thrusts_n, dtype=float))
        return Effect(force_b_n=np.array([0.0, 0.0, w[0]]), torque_b_nm=w[1:4].copy())

    def info(self) -> dict[str, object]:
        return {"battery": self.battery.model_dump(), "motors": {**self.motors.model_dump(),
                "factors": [round(float(k), 6) for k in self.spread]}}  # fmt: skip
