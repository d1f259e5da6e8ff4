"""The scenario schema: typed, frozen models, every role's union built from its registry.

Loading (YAML, located errors, vehicle files) is harness.scenario_io's job; overrides from the
command line are applied there too, so that they are validated like the file and recorded.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal, NamedTuple

from pydantic import BeforeValidator, Field, field_validator, model_validator

from controller.px4_pid import PX4PIDConfig
from controller.registry import CONTROLLERS
from harness.core import Constraints, ControllerConfigBase, StrictModel
from harness.disturbances import DISTURBANCES
from harness.plants import PLANTS, PX4LikeConfig
from harness.rig import RigConfig
from harness.trajectories import TRAJECTORIES

if TYPE_CHECKING:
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
    """Pass/fail gates: one set. A limit left out is not judged."""

    mae_m_max: float | None = Field(None, gt=0)
    rmse_m_max: float | None = Field(None, gt=0)
    max_error_m_max: float | None = Field(None, gt=0)
    violation_s_max: float | None = Field(
        None, ge=0, description="the time the flight spent past any of the scenario's constraints, s (the union "
        "of their violations; 0: none at all)",
    )
    crash: Literal["must_not", "allowed", "expected"] = "must_not"


DEFAULT_GATES = "default"  # the gate set of every controller the scenario names no set for


class GateSet(NamedTuple):
    """The gates that judge one flight and the name of their set (`default` or a controller type)."""

    name: str
    gates: Gates


def _gate_table(value: Any) -> Any:
    """`gates` is one set (the flat form: the default set) or sets per controller, `{default: {...},
    sa_mppi: {...}}`: a mapping naming `default` or a controller type is the second form."""
    if isinstance(value, Gates):
        return {DEFAULT_GATES: value}
    if not isinstance(value, dict):
        return value
    sets = [k for k in value if k == DEFAULT_GATES or k in CONTROLLERS]
    if not sets:
        return {DEFAULT_GATES: value}
    limits = [k for k in value if k in Gates.model_fields]
    if limits:
        raise ValueError(
            f"either one set of limits (the default) or sets per controller ({', '.join(sets)}), not both: "
            f"put {', '.join(limits)} under `default:`"
        )
    return value


# the flat form, or {default: Gates, <controller type>: Gates, ...}; stored as the second
GateTable = Annotated[
    dict[str, Gates], BeforeValidator(_gate_table, json_schema_input_type=Gates | dict[str, Gates])
]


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
    gates: GateTable = Field(default_factory=lambda: {DEFAULT_GATES: Gates()})
    limits: Limits = Field(default_factory=Limits)
    constraints: Constraints = Field(
        default_factory=Constraints, description="lines the flight is judged on and the model-predictive "
        "controllers keep away from (harness.core.constraints); `limits` is the crash line",
    )
    rig: str | RigConfig = Field(
        "ideal", description="what stands between the plant and the controller: a name in fixtures/rigs/, a file, "
        "or its parts (harness.rig); resolved to its parts when the scenario is loaded",
    )

    @field_validator("gates")
    @classmethod
    def _complete_gate_sets(cls, table: dict[str, Gates]) -> dict[str, Gates]:
        """Sets per controller name `default` and known controllers; a controller's set is the
        default's with the fields it names replaced (`mae_m_max: null` drops a limit)."""
        unknown = [k for k in table if k != DEFAULT_GATES and k not in CONTROLLERS]
        if unknown:
            raise ValueError(
                f"{', '.join(map(repr, unknown))} is not a controller type; gate sets are `default` and "
                f"one of {', '.join(CONTROLLERS.names())}"
            )
        if DEFAULT_GATES not in table:
            raise ValueError("gates per controller need a `default:` set (for every other controller)")
        base = table[DEFAULT_GATES]
        return {
            name: g if name == DEFAULT_GATES else base.model_copy(update={f: getattr(g, f) for f in g.model_fields_set})
            for name, g in table.items()
        }

    def gates_for(self, controller_type: str | None = None) -> GateSet:
        """The gate set that judges a flight of `controller_type` (left out: the scenario's own
        controller, after any --controller override): its own set, else the default."""
        name = self.controller.type if controller_type is None else controller_type
        if name in self.gates:
            return GateSet(name, self.gates[name])
        return GateSet(DEFAULT_GATES, self.gates[DEFAULT_GATES])

    def problems(self) -> list[tuple[tuple[str, ...], str]]:
        """Checks across fields, as (field path, message): empty when the scenario can fly."""
        out: list[tuple[tuple[str, ...], str]] = []
        if isinstance(self.rig, RigConfig):  # a rate the plant's steps cannot give would be a silent cap
            plant_hz = self.rates.plant_hz
            inner_hz = self.rig.inner_loop.rate_hz if self.rig.inner_loop else 0.0
            for path, hz in ((("rig", "state", "rate_hz"), self.rig.state.rate_hz),
                             (("rig", "state", "max_rate_hz"), self.rig.state.max_rate_hz),
                             (("rig", "inner_loop", "rate_hz"), inner_hz)):
                if hz > plant_hz:
                    out.append((path, f"above the plant's {plant_hz} Hz (rates.plant_hz): the rig runs on its steps "
                                      f"(got {hz:g})"))  # fmt: skip
        default_limit = self.gates[DEFAULT_GATES].violation_s_max
        for name, g in self.gates.items():  # a gate on constraints the scenario does not have judges nothing
            named_here = name == DEFAULT_GATES or default_limit is None  # (else the default's is reported)
            if g.violation_s_max is not None and not self.constraints and named_here:
                out.append(
                    (("gates", name, "violation_s_max"), "judges nothing: the scenario has no `constraints` "
                     f"(floor_m, tube_m, box_m) (got {g.violation_s_max!r})")
                )  # fmt: skip
        if round(self.duration_s * self.rates.control_hz) < 1:
            out.append(
                (("duration_s",), f"shorter than one control period ({1.0 / self.rates.control_hz} s at "
                 f"control_hz {self.rates.control_hz}) (got {self.duration_s!r})")
            )  # fmt: skip
        return out
