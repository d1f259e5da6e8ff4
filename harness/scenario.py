"""The scenario schema: typed, frozen models, every role's union built from its registry.

Loading (YAML, located errors, vehicle files) is harness.scenario_io's job; overrides from the
command line are applied there too, so that they are validated like the file and recorded.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

from pydantic import Field, model_validator

from controller.px4_pid import PX4PIDConfig
from controller.registry import CONTROLLERS
from harness.core import ControllerConfigBase, StrictModel
from harness.disturbances import DISTURBANCES
from harness.plants import PLANTS, PX4LikeConfig
from harness.trajectories import TRAJECTORIES

if TYPE_CHECKING:
    from typing import Any

    from harness.plants import PlantConfigBase

    ControllerConfig = ControllerConfigBase
    PlantConfig = PlantConfigBase
    DisturbanceConfig = Any
    TrajectoryConfig = Any
else:  # the union of every registered entry's config, told apart by `type`
    ControllerConfig = CONTROLLERS.union()
    PlantConfig = PLANTS.union()
    DisturbanceConfig = DISTURBANCES.union()
    TrajectoryConfig = TRAJECTORIES.union()


class Rates(StrictModel):
    plant_hz: int = Field(1000, gt=0)
    control_hz: int = Field(100, gt=0)

    @model_validator(mode="after")
    def _divides(self) -> Rates:
        if self.plant_hz % self.control_hz:
            raise ValueError(f"plant_hz ({self.plant_hz}) must be a multiple of control_hz ({self.control_hz})")
        return self


class Gates(StrictModel):
    """Pass/fail gates. A limit left out is not judged."""

    mae_m_max: float | None = Field(None, gt=0)
    rmse_m_max: float | None = Field(None, gt=0)
    max_error_m_max: float | None = Field(None, gt=0)
    crash: Literal["must_not", "allowed", "expected"] = "must_not"


class Limits(StrictModel):
    """Crash bounds: leaving them ends the flight. At or below floor_m is a crash (GROUND); resting
    within GROUND_CONTACT_M of it while the reference is in the air is one too (GROUNDED, see
    harness.runner). A vehicle flown over MAVLink first flies to the scenario's start point: if it
    ends that approach further than max_start_error_m from it, the scenario is not flown (NO_START):
    0.5 m is twice the worst approach measured on sim-vehicle (px4_pid on star_composite's 3 m/s
    wind and 2 N downward force: 0.27 m) and half the 1 m of a vehicle left on the ground."""

    floor_m: float = 0.0
    max_error_m: float = Field(3.0, gt=0)
    max_tilt_rad: float = Field(math.pi / 2, gt=0, le=math.pi)
    max_start_error_m: float = Field(0.5, gt=0)


class Scenario(StrictModel):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    duration_s: float = Field(gt=0, le=3600)
    seed: int = Field(0, ge=0)
    vehicle: str = "table1"
    plant: PlantConfig = Field(default_factory=PX4LikeConfig)
    trajectory: TrajectoryConfig
    disturbances: list[DisturbanceConfig] = Field(default_factory=list)
    controller: ControllerConfig = Field(default_factory=PX4PIDConfig)
    rates: Rates = Field(default_factory=Rates)
    gates: Gates = Field(default_factory=Gates)
    limits: Limits = Field(default_factory=Limits)

    def problems(self) -> list[tuple[tuple[str, ...], str]]:
        """Checks across fields, as (field path, message): empty when the scenario can fly."""
        out: list[tuple[tuple[str, ...], str]] = []
        if round(self.duration_s * self.rates.control_hz) < 1:
            out.append(
                (("duration_s",), f"shorter than one control period ({1.0 / self.rates.control_hz} s at "
                 f"control_hz {self.rates.control_hz}) (got {self.duration_s!r})")
            )  # fmt: skip
        return out
