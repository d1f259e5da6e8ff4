"""The values that cross between the roles of a flight (all ENU/FLU, SI units in the names)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harness.core.rotations import Array


@dataclass(frozen=True)
class CTBR:
    """Collective thrust (N, along body z) and body rates (rad/s, FLU): PX4's offboard input."""

    thrust_n: float
    rate_b_radps: Array


@dataclass(frozen=True)
class Wrench:
    """Collective thrust (N) and body torques (N m, FLU), for the plant's direct input."""

    thrust_n: float
    torque_b_nm: Array


Command = CTBR | Wrench


@dataclass(frozen=True)
class RefWindow:
    """The reference at t_s and at N future points spaced dt_s apart.

    Shapes: t_s (N+1,), pos_w_m / vel_w_mps / acc_w_mps2 (N+1, 3), yaw_rad (N+1,).
    Row 0 is the reference now.
    """

    t_s: Array
    pos_w_m: Array
    vel_w_mps: Array
    acc_w_mps2: Array
    yaw_rad: Array


def _zeros3() -> Array:
    return np.zeros(3)


@dataclass
class Effect:
    """What the disturbances do at one instant: the air velocity at the vehicle (world ENU, m/s;
    each plant turns it into force with its own aerodynamics) and an external wrench in the body
    frame (N, N m) that no aerodynamics explains (an unmodeled force, actuator noise)."""

    force_b_n: Array = field(default_factory=_zeros3)
    torque_b_nm: Array = field(default_factory=_zeros3)
    air_vel_w_mps: Array = field(default_factory=_zeros3)

    def __add__(self, other: Effect) -> Effect:
        return Effect(
            self.force_b_n + other.force_b_n,
            self.torque_b_nm + other.torque_b_nm,
            self.air_vel_w_mps + other.air_vel_w_mps,
        )
