"""Controller registry: type name -> (config model, builder). Adding a controller is one module
plus one line here. Config models must import without Warp or CasADi (builders import those)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controller import l1_mpc, mppi, px4_pid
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


def _mppi(cfg: ControllerConfigBase, ctx: BuildContext) -> Controller:
    assert isinstance(cfg, mppi.MPPIConfig | mppi.L1MPPIConfig | mppi.SAMPPIConfig)
    return mppi.MPPIController(cfg, ctx.params, ctx.control_dt_s, ctx.device, ctx.seed)


def _l1_mpc(cfg: ControllerConfigBase, ctx: BuildContext) -> Controller:
    assert isinstance(cfg, l1_mpc.L1MPCConfig)
    return l1_mpc.L1MPC(cfg, ctx.params, ctx.control_dt_s)


REGISTRY: dict[str, ControllerEntry] = {
    "px4_pid": ControllerEntry(px4_pid.PX4PIDConfig, _px4_pid),
    "mppi": ControllerEntry(mppi.MPPIConfig, _mppi),
    "l1_mppi": ControllerEntry(mppi.L1MPPIConfig, _mppi),
    "sa_mppi": ControllerEntry(mppi.SAMPPIConfig, _mppi),
    "l1_mpc": ControllerEntry(l1_mpc.L1MPCConfig, _l1_mpc),
}


class ControllerBuildError(Exception):
    """A controller that cannot be built here (a missing extra, an unavailable device)."""


EXTRAS = {"mppi": "warp", "l1_mppi": "warp", "sa_mppi": "warp", "l1_mpc": "nmpc"}


def build_controller(cfg: ControllerConfigBase, ctx: BuildContext) -> Controller:
    try:
        return REGISTRY[cfg.type].build(cfg, ctx)
    except ImportError as e:
        extra = EXTRAS.get(cfg.type, "")
        hint = f" (install the '{extra}' extra: pip install -e '.[{extra}]')" if extra else ""
        raise ControllerBuildError(f"controller {cfg.type} needs {e.name or e}{hint}") from None
    except ValueError as e:  # Warp's answer to a device it does not have
        raise ControllerBuildError(f"controller {cfg.type} on device {ctx.device!r}: {e}") from None
