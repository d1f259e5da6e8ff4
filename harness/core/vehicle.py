"""Vehicle parameters (defaults: the paper's Table I) and the quad-X rotor geometry.

Files are found by the harness (harness.scenario_io.vehicle_path); this module only parses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from pydantic import Field, field_validator

from harness.core.config import StrictModel
from harness.core.rotations import Array


class VehicleParams(StrictModel):
    """Physical parameters of a quadrotor (defaults: the paper's Table I)."""

    name: str = "table1"
    mass_kg: float = Field(0.772, gt=0)
    inertia_kgm2: tuple[float, float, float] = (2.5e-3, 2.1e-3, 4.3e-3)
    drag_n_per_mps: tuple[float, float, float] = (0.1, 0.1, 0.1)
    motor_tau_s: float = Field(0.033, gt=0)
    arm_length_m: float = Field(0.08, gt=0)
    torque_constant_m: float = Field(0.016, ge=0)
    thrust_map: tuple[float, float, float] = (1e-6, 8.0, 0.0)
    motor_thrust_min_n: float = Field(0.0, ge=0)
    motor_thrust_max_n: float = Field(8.0, gt=0)
    gravity_mps2: float = Field(9.81, gt=0)

    @field_validator("inertia_kgm2")
    @classmethod
    def _positive_inertia(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(v) <= 0:
            raise ValueError("every principal inertia must be > 0")
        return v

    @field_validator("drag_n_per_mps")
    @classmethod
    def _nonnegative_drag(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(v) < 0:
            raise ValueError("drag coefficients must be >= 0")
        return v

    @property
    def inertia(self) -> Array:
        return np.asarray(self.inertia_kgm2, dtype=float)

    @property
    def drag(self) -> Array:
        return np.asarray(self.drag_n_per_mps, dtype=float)

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * self.gravity_mps2

    @property
    def collective_max_n(self) -> float:
        return 4.0 * self.motor_thrust_max_n

    def thrust_from_command(self, t: Array | float) -> Array:
        """Motor thrust (N) from the normalized motor command t in [0, 1] (paper Eq. 14)."""
        c2, c1, c0 = self.thrust_map
        t = np.clip(t, 0.0, 1.0)
        return np.clip(c2 * t * t + c1 * t + c0, self.motor_thrust_min_n, self.motor_thrust_max_n)

    def command_from_thrust(self, thrust_n: Array | float) -> Array:
        """Inverse of the thrust map: the normalized command t in [0, 1] for a motor thrust."""
        c2, c1, c0 = self.thrust_map
        thrust = np.clip(np.asarray(thrust_n, dtype=float), self.motor_thrust_min_n, self.motor_thrust_max_n)
        # the cancellation-free root of c2 t^2 + c1 t + (c0 - T) = 0
        disc = np.sqrt(np.maximum(c1 * c1 + 4 * c2 * (thrust - c0), 0.0))
        t = 2 * (thrust - c0) / (c1 + disc)
        return np.clip(t, 0.0, 1.0)


def parse_vehicle_file(path: Path) -> VehicleParams:
    """Parse and validate one vehicle YAML file (errors are pydantic's / yaml's)."""
    with path.open() as f:
        data = yaml.safe_load(f)
    return VehicleParams.model_validate(data)


# PX4 quad-X numbering: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right (body FLU).
# Spin (viewed from above, +1 = counter-clockwise): 1 and 2 CCW, 3 and 4 CW. A CCW rotor's
# reaction torque on the body is about -z.
ROTOR_DIRS_XY = np.array([[1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0]]) / np.sqrt(2.0)
ROTOR_SPIN = np.array([1.0, 1.0, -1.0, -1.0])


def rotor_positions_b_m(params: VehicleParams) -> Array:
    """(4, 3) rotor hub positions in the body frame (FLU), PX4 quad-X order."""
    xy = ROTOR_DIRS_XY * params.arm_length_m
    return np.column_stack([xy, np.zeros(4)])


def allocation_matrix(params: VehicleParams) -> Array:
    """A (4, 4): [f_T, tau_x, tau_y, tau_z] = A @ [T1, T2, T3, T4] for the quad-X layout."""
    xy = ROTOR_DIRS_XY * params.arm_length_m
    return np.vstack(
        [
            np.ones(4),
            xy[:, 1],  # tau_x = sum y_i T_i
            -xy[:, 0],  # tau_y = -sum x_i T_i
            -ROTOR_SPIN * params.torque_constant_m,
        ]
    )
