"""The controllers' own model as a plant: harness.core's rigid body (Eq. 8, linear drag on the
air-relative velocity) behind the rate-loop model tau = J K_w (omega_cmd - omega), RK4 at the
plant step. No motors, no mixer, no rate PID: the plant that equals the model, for what only
such a plant can show (a delay compensated through the model: tests/integration/test_rig_flights.py).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from harness.core import CTBR, Array, Command, Effect, RateLoop, VehicleParams, rate_loop_torque, rk4_step
from harness.plants.base import PlantConfigBase


class ModelPlantConfig(PlantConfigBase, RateLoop):
    """The controllers' model itself (rate_gain: the rate-loop model's K_w, as the controllers')."""

    type: Literal["model"] = "model"


class ModelPlant:
    name = "model"

    def __init__(self, params: VehicleParams, config: ModelPlantConfig | None = None) -> None:
        self.params = params
        self.config = config or ModelPlantConfig()
        self.k_w = np.asarray(self.config.rate_gain, dtype=float)
        self.inertia = np.asarray(params.inertia_kgm2, dtype=float)
        self._x = np.zeros(13)
        self._thrust_n = params.hover_thrust_n

    @property
    def state(self) -> Array:
        return self._x.copy()

    @property
    def motor_thrusts_n(self) -> Array:
        """No motors: the collective thrust shared by four."""
        return np.full(4, self._thrust_n / 4.0)

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        self._x = np.array(state, dtype=float)
        self._thrust_n = self.params.hover_thrust_n if motor_thrusts_n is None else float(np.sum(motor_thrusts_n))

    def info(self) -> dict[str, object]:
        return {"type": self.name, "vehicle": self.params.name, "rate_gain": list(self.config.rate_gain)}

    def step(self, dt_s: float, command: Command, effect: Effect) -> None:
        if isinstance(command, CTBR):
            torque = rate_loop_torque(self.inertia, self.k_w, np.asarray(command.rate_b_radps), self._x[10:13])
        else:
            torque = np.asarray(command.torque_b_nm, dtype=float)
        self._thrust_n = float(command.thrust_n)
        self._x = rk4_step(self._x, dt_s, self._thrust_n, torque, self.params, effect.force_b_n, effect.torque_b_nm,
                           effect.air_vel_w_mps)  # fmt: skip
