"""The roles of a flight: one small Protocol each, and the values that cross between them.

Reference implementations: plants in `harness.plants`, disturbances in `harness.disturbances`,
trajectories in `harness.trajectories`, controllers in `controller`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from harness.model import Array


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


@dataclass
class BodyWrench:
    """A disturbance's force (N) and torque (N m) in the body frame."""

    force_b_n: Array = field(default_factory=lambda: np.zeros(3))
    torque_b_nm: Array = field(default_factory=lambda: np.zeros(3))


class Trajectory(Protocol):
    """A reference with analytic position, velocity and acceleration (world ENU)."""

    def pos_vel_acc(self, t_s: float) -> tuple[Array, Array, Array]: ...

    def yaw_rad(self, t_s: float) -> float: ...


class Disturbance(Protocol):
    """Returns the body wrench it applies at (t_s, state). Seeded at construction."""

    def wrench(self, t_s: float, state: Array) -> BodyWrench: ...


class Plant(Protocol):
    """The vehicle the runner flies: takes a command, advances, reports its state."""

    name: str

    @property
    def state(self) -> Array:
        """The 13-state (nx,) of harness.model."""
        ...

    @property
    def motor_thrusts_n(self) -> Array:
        """The four motor thrusts (4,), N."""
        ...

    def reset(self, state: Array) -> None: ...

    def step(self, dt_s: float, command: Command, disturbance: BodyWrench) -> None: ...


class Controller(Protocol):
    """Maps the measured state and the reference to a command, once per control period.

    `ref_steps` and `ref_dt_s` say which reference window the controller wants (N future points
    spaced ref_dt_s apart). `telemetry()` returns named scalars to record (may be empty);
    `info()` what summary.json should say about the controller's configuration. A controller
    with `realtime` set needs simulated time paced to the wall clock (its guidance runs on it);
    `close()` releases what it holds (processes, shared memory).
    """

    name: str
    ref_steps: int
    ref_dt_s: float
    realtime: bool

    def reset(self, t_s: float, state: Array) -> None: ...

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command: ...

    def telemetry(self) -> dict[str, float]: ...

    def info(self) -> dict[str, object]: ...

    def close(self) -> None: ...
