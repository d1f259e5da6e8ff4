"""The rig: what stands between the plant's truth and the controller, both ways (the state it
reads, and when; its command, and when it acts). The runner asks the flight's rig at every tick.

    Rig            the Protocol the runner flies through
    IdealRig       today's loop: the truth at the tick, the command at once (every golden flight)
    state          the state part (harness.rig.state: estimator grid, noise, bias, rate, latency)

A vehicle over MAVLink brings its own rig (harness.mavlink.backend.VehicleRig: the vehicle's
estimate, in the vehicle's time).
"""

from __future__ import annotations

from typing import Protocol

from harness.core import Array, Plant


class Rig(Protocol):
    """What the controller reads at a tick, and at which time."""

    ideal: bool

    def tick_time_s(self, k: int, nominal_s: float) -> float:
        """The time of tick k (scheduled at nominal_s): the reference and the controller use it."""
        ...

    def seen(self, plant: Plant, x_true: Array) -> Array:
        """The state the controller reads at this tick (x_true: the plant's truth now)."""
        ...

    def info(self) -> dict[str, object]:
        """Its record in summary.json."""
        ...


class IdealRig:
    """The truth at the tick, in simulated time: the controller reads what the plant is."""

    ideal = True

    def tick_time_s(self, k: int, nominal_s: float) -> float:
        return nominal_s

    def seen(self, plant: Plant, x_true: Array) -> Array:
        return x_true

    def info(self) -> dict[str, object]:
        return {"name": "ideal"}
