"""Plants the runner can fly: the plant registry (type -> config model, factory).

A factory takes (config, the plant's vehicle parameters) and returns a Plant. Adding a plant is
one module plus one `register` line here.
"""

from __future__ import annotations

from harness.core import Plant, Registry
from harness.plants.base import Mismatch, PlantConfigBase, model_differences, plant_params
from harness.plants.px4_like import PX4LikeConfig, PX4LikePlant

PLANTS: Registry[Plant] = Registry("plant")
PLANTS.register("px4_like", PX4LikeConfig, PX4LikePlant, summary="core rigid body, lagged motors, PX4 rate PID, mixer")


class PlantBuildError(Exception):
    """A plant that cannot be built here (a missing extra, a malformed model file)."""


def make_plant(config: PlantConfigBase, params: object) -> Plant:
    entry = PLANTS[config.type]
    try:
        return entry.build(params, config)
    except ImportError as e:
        hint = f" (install the '{entry.extra}' extra: pip install -e '.[{entry.extra}]')" if entry.extra else ""
        raise PlantBuildError(f"plant {config.type} needs {e.name or e}{hint}") from None


__all__ = [
    "PLANTS", "Mismatch", "PX4LikeConfig", "PX4LikePlant", "PlantBuildError", "PlantConfigBase",
    "make_plant", "model_differences", "plant_params",
]  # fmt: skip
