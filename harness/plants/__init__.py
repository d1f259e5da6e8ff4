"""Plants the runner can fly: the plant registry (type -> config model, factory).

A factory takes (config, the plant's vehicle parameters) and returns a Plant. Adding a plant is
one module plus one `register` line here.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from harness.core import Plant, Registry
from harness.plants.base import Mismatch, PlantBuildError, PlantConfigBase, model_differences, plant_params
from harness.plants.jsbsim_plant import JSBSimConfig, JSBSimPlant
from harness.plants.model import ModelPlant, ModelPlantConfig
from harness.plants.px4_like import PX4LikeConfig, PX4LikePlant
from harness.plants.rotorpy_plant import RotorPyConfig, RotorPyPlant


def _batch(module: str) -> Any:
    """The batched builder of harness.plants.<module> (harness.core.batch), its module (and Warp)
    imported at the first build, so that this registry imports without Warp."""

    def build(configs: list[Any], params: list[Any], device: str) -> Any:
        return import_module(f"harness.plants.{module}").build_batch(configs, params, device)

    return build


PLANTS: Registry[Plant] = Registry("plant", group="sampi.plants")
PLANTS.register("px4_like", PX4LikeConfig, PX4LikePlant, summary="core rigid body, lagged motors, PX4 rate PID, mixer",
                batch=_batch("px4_like_batch"))  # fmt: skip
PLANTS.register("rotorpy", RotorPyConfig, RotorPyPlant, extra="rotorpy", summary="RotorPy aerodynamics, air-relative",
                batch=_batch("rotorpy_batch"))  # fmt: skip
PLANTS.register("jsbsim", JSBSimConfig, JSBSimPlant, extra="sim", summary="JSBSim 6-DOF, atmosphere, turbulence")
PLANTS.register("model", ModelPlantConfig, ModelPlant, summary="the controllers' model: rate-loop model, no motors")


def make_plant(config: PlantConfigBase, params: object) -> Plant:
    entry = PLANTS[config.type]
    try:
        return entry.build(params, config)
    except ImportError as e:
        raise PlantBuildError(entry.missing("plant", e)) from None


__all__ = [
    "PLANTS", "Mismatch", "PX4LikeConfig", "PX4LikePlant", "PlantBuildError", "PlantConfigBase",
    "make_plant", "model_differences", "plant_params",
]  # fmt: skip
