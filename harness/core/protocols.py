"""The roles of a flight: one small Protocol each. Implementations: trajectories in
`harness.trajectories`, disturbances in `harness.disturbances`, plants in `harness.plants`,
controllers in `controller`; each role has a registry (harness.core.registry)."""

from __future__ import annotations

from typing import Protocol

from harness.core.rotations import Array
from harness.core.types import Command, Effect, RefWindow


class Trajectory(Protocol):
    """A reference with analytic position, velocity and acceleration (world ENU)."""

    def pos_vel_acc(self, t_s: float) -> tuple[Array, Array, Array]: ...

    def yaw_rad(self, t_s: float) -> float: ...


class Disturbance(Protocol):
    """The air velocity and external wrench it applies at (t_s, state). Seeded at construction."""

    def effect(self, t_s: float, state: Array) -> Effect: ...


class Plant(Protocol):
    """The vehicle the runner flies: takes a command, advances, reports its state."""

    name: str

    @property
    def state(self) -> Array:
        """The 13-state (nx,) of harness.core.state."""
        ...

    @property
    def motor_thrusts_n(self) -> Array:
        """The four motor thrusts (4,), N."""
        ...

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        """Start at `state` with the motors at `motor_thrusts_n` (4,), N (default: hover thrust) and
        the rate loop cleared. A ground contact calls it every plant step with the motors as they
        are (the ground holds the body; the motors keep spinning up; PX4 clears the rate loop's
        integral while landed)."""
        ...

    def step(self, dt_s: float, command: Command, effect: Effect) -> None: ...

    def info(self) -> dict[str, object]:
        """What summary.json says about the plant (its type, vehicle, model differences)."""
        ...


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
