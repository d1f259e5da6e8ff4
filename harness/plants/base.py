"""What every plant config shares: its own vehicle and the declared mismatch against the
controllers' model.

A plant flies `vehicle` (a name in fixtures/vehicles/ or a YAML path; default: the scenario's
vehicle, the one the controllers predict with) scaled by `mismatch`. The run records every
difference (`model_differences`), so "the real quad is 12 % heavier and its motors are slower
than the model" is a scenario line and a line in summary.json.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import yaml
from pydantic import BaseModel, Field, ValidationError

from harness.core import StrictModel, VehicleParams


class PlantBuildError(Exception):
    """A plant that cannot be built here (a missing extra, a missing or malformed model file)."""


class Mismatch(StrictModel):
    """Scale factors applied to the plant's vehicle (1 = as the file says)."""

    mass: float = Field(1.0, gt=0)
    inertia: float = Field(1.0, gt=0)
    drag: float = Field(1.0, ge=0)
    motor_tau: float = Field(1.0, gt=0)
    thrust: float = Field(1.0, gt=0, description="scales the thrust map (thrust coefficient)")


class PlantConfigBase(StrictModel):
    type: str
    vehicle: str | None = Field(None, description="the plant's own vehicle file (default: the scenario's)")
    mismatch: Mismatch = Field(default_factory=Mismatch)

    # Fields naming a model file: field -> (fixtures sub-folder, file suffix). A value is a name in
    # that folder of the shipped fixtures or a path (relative to the scenario file); the scenario
    # loader (harness.scenario_io.resolve) resolves and checks them before anything is built.
    model_files: ClassVar[dict[str, tuple[str, str]]] = {}

    def air_speeds_mps(self) -> dict[tuple[str, ...], float]:
        """The air speeds the plant's own config states (its turbulence), by field path."""
        return {}


def model_file(name_or_path: str, folder: str, suffix: str) -> Path:
    """The file a model-file field names: a path (kept as it is) or a name in the shipped fixtures'
    `folder` (the `sampi_fixtures` package data; scenarios arrive here already resolved, with the
    SAMPI_FIXTURES override applied by harness.scenario_io)."""
    p = Path(name_or_path)
    if p.suffix == suffix or p.is_absolute() or len(p.parts) > 1:
        return p
    return Path(str(resources.files("sampi_fixtures"))) / folder / f"{name_or_path}{suffix}"


def load_yaml_model(path: Path, model: type[BaseModel], field: str) -> Any:
    """Validate a YAML model file; every error names the file, the line and the field (PlantBuildError)."""
    if not path.is_file():
        raise PlantBuildError(f"plant.{field}: no such file {path}")
    try:
        text = path.read_text(encoding="utf-8")
        data = yaml.safe_load(text)
        root = yaml.compose(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise PlantBuildError(f"{path}: plant.{field}: cannot read it: {e}") from None
    if not isinstance(data, dict):
        raise PlantBuildError(f"{path}:1: plant.{field}: the file must hold a mapping of fields")
    try:
        return model.model_validate(data)
    except ValidationError as e:
        msgs = []
        for err in e.errors():
            key = ".".join(str(k) for k in err["loc"]) or "(root)"
            line = _line_of(root, err["loc"][0]) if err["loc"] else 1
            got = f" (got {err['input']!r})" if not isinstance(err.get("input"), dict | list) else ""
            msgs.append(f"{path}:{line}: {key}: {err['msg']}{got}")
        raise PlantBuildError("; ".join(msgs)) from None


def _line_of(root: yaml.Node | None, key: object) -> int:
    if isinstance(root, yaml.MappingNode):
        for k, _ in root.value:
            if isinstance(k, yaml.ScalarNode) and k.value == key:
                return int(k.start_mark.line) + 1
    return 1


def plant_params(base: VehicleParams, mismatch: Mismatch) -> VehicleParams:
    """The vehicle the plant integrates: `base` with the mismatch applied."""
    if mismatch == Mismatch():
        return base
    c2, c1, c0 = base.thrust_map
    k = mismatch.thrust
    return base.model_copy(
        update={
            "mass_kg": base.mass_kg * mismatch.mass,
            "inertia_kgm2": tuple(v * mismatch.inertia for v in base.inertia_kgm2),
            "drag_n_per_mps": tuple(v * mismatch.drag for v in base.drag_n_per_mps),
            "motor_tau_s": base.motor_tau_s * mismatch.motor_tau,
            "thrust_map": (c2 * k, c1 * k, c0 * k),
            "motor_thrust_max_n": base.motor_thrust_max_n * k,
        }
    )


def model_differences(model: VehicleParams, plant: VehicleParams) -> dict[str, dict[str, object]]:
    """Every vehicle field where the plant differs from the controllers' model:
    field -> {model, plant, ratio (for scalars)}."""
    out: dict[str, dict[str, object]] = {}
    a, b = model.model_dump(), plant.model_dump()
    for key in a:
        if key == "name" or a[key] == b[key]:
            continue
        entry: dict[str, object] = {"model": a[key], "plant": b[key]}
        if isinstance(a[key], float) and a[key]:
            entry["ratio"] = round(b[key] / a[key], 6)
        out[key] = entry
    if a["name"] != b["name"]:
        out["name"] = {"model": a["name"], "plant": b["name"]}
    return out
