"""Controller registry: type name -> (config model, builder). Adding a controller is one module
plus one line here. Config models must import without Warp or CasADi (builders import those)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controller import px4_pid
from controller.base import ControllerConfigBase
from harness.interfaces import Controller
from harness.model import VehicleParams


@dataclass(frozen=True)
class BuildContext:
    """What every controller may need besides its own config."""

    params: VehicleParams
    control_dt_s: float
    device: str
    seed: int


@dataclass(frozen=True)
class ControllerEntry:
    config: type[ControllerConfigBase]
    build: Callable[[ControllerConfigBase, BuildContext], Controller]


def _px4_pid(cfg: ControllerConfigBase, ctx: BuildContext) -> Controller:
    assert isinstance(cfg, px4_pid.PX4PIDConfig)
    return px4_pid.PX4PID(cfg, ctx.params, ctx.control_dt_s)


REGISTRY: dict[str, ControllerEntry] = {
    "px4_pid": ControllerEntry(px4_pid.PX4PIDConfig, _px4_pid),
}


def build_controller(cfg: ControllerConfigBase, ctx: BuildContext) -> Controller:
    name = cfg.type
    return REGISTRY[name].build(cfg, ctx)
