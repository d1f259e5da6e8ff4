"""Scenario files: YAML validated into typed, frozen models.

Every error names the file, the line and the field path, for example::

    scenarios/star_wind.yaml:14: disturbances[1].outlet_speed_mps: Input should be greater than
    or equal to 0 (got -4.1)

and `load_scenario` raises `ScenarioError` carrying all of them; nothing is run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from controller.base import ControllerConfigBase
from controller.px4_pid import PX4PIDConfig
from controller.registry import REGISTRY
from harness.disturbances import DisturbanceConfig
from harness.model import FIXTURES_DIR, VehicleParams
from harness.plants import PX4LikeConfig
from harness.trajectories import TrajectoryConfig

if TYPE_CHECKING:
    ControllerConfig = ControllerConfigBase
else:  # the union of every registered controller's config, told apart by `type`
    ControllerConfig = Annotated[
        Union[tuple(entry.config for entry in REGISTRY.values())],  # noqa: UP007
        Field(discriminator="type"),
    ]


class Rates(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    plant_hz: int = Field(1000, gt=0)
    control_hz: int = Field(100, gt=0)

    @model_validator(mode="after")
    def _divides(self) -> Rates:
        if self.plant_hz % self.control_hz:
            raise ValueError(f"plant_hz ({self.plant_hz}) must be a multiple of control_hz ({self.control_hz})")
        return self


class Gates(BaseModel):
    """Pass/fail gates. A limit left out is not judged."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mae_m_max: float | None = Field(None, gt=0)
    rmse_m_max: float | None = Field(None, gt=0)
    max_error_m_max: float | None = Field(None, gt=0)
    crash: Literal["must_not", "allowed", "expected"] = "must_not"


class Limits(BaseModel):
    """Crash bounds: leaving them ends the flight."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    floor_m: float = 0.0
    max_error_m: float = Field(3.0, gt=0)
    max_tilt_rad: float = Field(math.pi / 2, gt=0, le=math.pi)


class Scenario(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    duration_s: float = Field(gt=0, le=3600)
    seed: int = Field(0, ge=0)
    vehicle: str = "table1"
    plant: PX4LikeConfig = Field(default_factory=PX4LikeConfig)
    trajectory: TrajectoryConfig
    disturbances: list[DisturbanceConfig] = Field(default_factory=list)
    controller: ControllerConfig = Field(default_factory=PX4PIDConfig)
    rates: Rates = Field(default_factory=Rates)
    gates: Gates = Field(default_factory=Gates)
    limits: Limits = Field(default_factory=Limits)

    def with_overrides(
        self, controller: str | None = None, seed: int | None = None, duration_s: float | None = None
    ) -> Scenario:
        """A copy with the CLI's overrides applied and validated like the file."""
        data = self.model_dump()
        if controller is not None:
            data["controller"] = {"type": controller}
        if seed is not None:
            data["seed"] = seed
        if duration_s is not None:
            data["duration_s"] = duration_s
        try:
            return Scenario.model_validate(data)
        except ValidationError as e:
            flags = {"controller": "--controller", "seed": "--seed", "duration_s": "--duration"}
            raise ScenarioError(
                [f"command line: {flags.get(str(err['loc'][0]), err['loc'][0])}: {_message(err)}" for err in e.errors()]
            ) from None


class LoadedScenario(BaseModel):
    """A validated scenario with its vehicle resolved."""

    model_config = ConfigDict(frozen=True)

    path: Path
    scenario: Scenario
    vehicle: VehicleParams


class ScenarioError(Exception):
    """Invalid scenario input; `messages` are file:line: field: reason lines."""

    def __init__(self, messages: list[str]) -> None:
        super().__init__("\n".join(messages))
        self.messages = messages


def load_scenario(path: str | Path) -> LoadedScenario:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ScenarioError([f"{path}: cannot read: {e.strerror or e}"]) from None
    try:
        data = yaml.safe_load(text)
        root = yaml.compose(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else f"{path}"
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError([f"{where}: YAML syntax error: {problem}"]) from None
    if not isinstance(data, dict):
        raise ScenarioError([f"{path}:1: the file must hold a mapping of scenario fields"])
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as e:
        raise ScenarioError([f"{_where(path, root, err['loc'])}: {_message(err)}" for err in e.errors()]) from None
    vehicle = _load_vehicle(path, root, scenario.vehicle)
    return LoadedScenario(path=path, scenario=scenario, vehicle=vehicle)


def _load_vehicle(scenario_path: Path, root: yaml.Node | None, name: str) -> VehicleParams:
    vpath = Path(name)
    if vpath.suffix in (".yaml", ".yml"):
        if not vpath.is_absolute():
            vpath = scenario_path.parent / vpath
    else:
        vpath = FIXTURES_DIR / "vehicles" / f"{name}.yaml"
    if not vpath.is_file():
        known = sorted(p.stem for p in (FIXTURES_DIR / "vehicles").glob("*.yaml"))
        raise ScenarioError(
            [f"{_where(scenario_path, root, ('vehicle',))}: no vehicle file {vpath} (known names: {', '.join(known)})"]
        )
    text = vpath.read_text()
    try:
        data = yaml.safe_load(text)
        vroot = yaml.compose(text)
        return VehicleParams.model_validate(data)
    except yaml.YAMLError as e:
        raise ScenarioError([f"{vpath}: YAML syntax error: {e}"]) from None
    except ValidationError as e:
        raise ScenarioError([f"{_where(vpath, vroot, err['loc'])}: {_message(err)}" for err in e.errors()]) from None


def _message(err: Any) -> str:
    msg = str(err["msg"])
    if err["type"] == "extra_forbidden":
        return "unknown field"
    if err["type"] == "union_tag_invalid":
        ctx = err.get("ctx", {})
        return f"type {ctx.get('tag')!r} is not known; expected one of {ctx.get('expected_tags')}"
    if err["type"] == "union_tag_not_found":
        return "missing field 'type'"
    if "input" in err and not isinstance(err["input"], dict | list):
        return f"{msg} (got {err['input']!r})"
    return msg


def _where(path: Path, root: yaml.Node | None, loc: tuple[Any, ...]) -> str:
    """`file:line: field.path` for a pydantic error location, following the YAML node tree.

    Discriminated-union tags (the `circle` in trajectory.circle.radius_m) are dropped from the
    path: they are the value of `type`, not a key the user wrote."""
    node = root
    line = 1 if node is None else node.start_mark.line + 1
    dotted = ""
    for part in loc:
        if isinstance(node, yaml.MappingNode) and isinstance(part, str):
            keys = {k.value: (k, v) for k, v in node.value if isinstance(k, yaml.ScalarNode)}
            type_node = keys.get("type", (None, None))[1]
            if part not in keys and isinstance(type_node, yaml.ScalarNode) and type_node.value == part:
                continue  # a union tag
            if part in keys:
                key, node = keys[part]
                line = key.start_mark.line + 1
            else:
                node = None
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and part < len(node.value):
            node = node.value[part]
            line = node.start_mark.line + 1
        dotted += f"[{part}]" if isinstance(part, int) else ("." if dotted else "") + str(part)
    return f"{path}:{line}: {dotted or '(root)'}"
