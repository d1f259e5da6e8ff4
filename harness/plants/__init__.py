"""Plants the runner can fly. Registry: plant type -> (config model, factory)."""

from __future__ import annotations

from harness.interfaces import Plant
from harness.model import VehicleParams
from harness.plants.px4_like import PX4LikeConfig, PX4LikePlant

PlantConfig = PX4LikeConfig


def make_plant(config: PlantConfig, params: VehicleParams) -> Plant:
    return PX4LikePlant(params, config)


__all__ = ["PX4LikeConfig", "PX4LikePlant", "PlantConfig", "make_plant"]
