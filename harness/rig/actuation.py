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

from harness.core import Array, Effect, StrictModel


class BatteryConfig(StrictModel):
    """A thrust loss over the flight (0: none)."""

    sag_frac: float = Field(0.0, ge=0, lt=1.0, description="the thrust a command gives falls by this much")
    over_s: float = Field(600.0, gt=0, description="... over this long, linearly, then held")


class MotorsConfig(StrictModel):
    """Motors that are not alike (0: identical)."""

    thrust_spread: float = Field(0.0, ge=0, le=0.5, description="std of the per-motor thrust factors")


class Battery:
    """The battery part: every motor's factor at time t."""

    def __init__(self, cfg: BatteryConfig) -> None:
        self.cfg = cfg

    def factors(self, t_s: float) -> Array:
        return np.full(4, 1.0 - self.cfg.sag_frac * min(t_s / self.cfg.over_s, 1.0))

    def info(self) -> dict[str, object]:
        return self.cfg.model_dump()


class Motors:
    """The motors part: each motor's factor, drawn once from the run's seed."""

    def __init__(self, cfg: MotorsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.spread = 1.0 + cfg.thrust_spread * rng.normal(0.0, 1.0, 4) if cfg.thrust_spread > 0 else np.ones(4)

    def factors(self, t_s: float) -> Array:
        return self.spread

    def info(self) -> dict[str, object]:
        return {**self.cfg.model_dump(), "factors": [round(float(k), 6) for k in self.spread]}


def actuation_effect(alloc: Array, factors: Array, motor_thrusts_n: Array) -> Effect:
    """The wrench that makes motors of thrusts T give factors * T: alloc @ ((k - 1) * T)."""
    w = alloc @ ((factors - 1.0) * np.asarray(motor_thrusts_n, dtype=float))
    return Effect(force_b_n=np.array([0.0, 0.0, w[0]]), torque_b_nm=w[1:4].copy())
