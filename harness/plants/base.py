"""What every plant config shares: its own vehicle and the declared mismatch against the
controllers' model.

A plant flies `vehicle` (a name in fixtures/vehicles/ or a YAML path; default: the scenario's
vehicle, the one the controllers predict with) scaled by `mismatch`. The run records every
difference (`model_differences`), so "the real quad is 12 % heavier and its motors are slower
than the model" is a scenario line and a line in summary.json.
"""

from __future__ import annotations

from pydantic import Field

from harness.core import StrictModel, VehicleParams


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
