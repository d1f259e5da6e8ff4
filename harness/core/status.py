"""How a flight ended. Gates and records match these members, never strings."""

from __future__ import annotations

from enum import Enum


class ExitStatus(Enum):
    """The value is the message shown to the user."""

    COMPLETED = "completed the scenario"
    GROUND = "hit the ground"
    GROUNDED = "rested on the ground while the reference was in the air"
    TILT = "tilted beyond the tilt limit"
    FLY_AWAY = "position error beyond the bound"
    DIVERGED = "the simulation diverged (non-finite state)"
    INTERRUPTED = "interrupted by the user"
    TERMINATED = "terminated by a signal"
    CONTROLLER_ERROR = "the controller raised an error"
    ABORTED = "aborted in flight (watchdog or link)"
    NO_START = "never reached the scenario's start point"

    @property
    def completed(self) -> bool:
        return self is ExitStatus.COMPLETED

    @property
    def crashed(self) -> bool:
        """A physical crash: the vehicle left the flight envelope (never a numerical failure)."""
        return self in (ExitStatus.GROUND, ExitStatus.GROUNDED, ExitStatus.TILT, ExitStatus.FLY_AWAY)

    @property
    def stopped(self) -> bool:
        """Ended early by the operator, a signal, an error or divergence: never a pass."""
        return not (self.completed or self.crashed)
