"""Controller registry: type name -> (config model, builder), the one mechanism of
harness.core.registry. Adding a controller is one module plus one `register` line here. Config
models must import without Warp or CasADi (builders import those)."""

from __future__ import annotations

from dataclasses import dataclass, field

from controller import l1_mpc, mppi, px4_pid
from harness.core import Constraints, Controller, ControllerConfigBase, Registry, VehicleParams
from harness.core.batch import BatchController


@dataclass(frozen=True)
class BuildContext:
    """What every controller may need besides its own config. constraints: the scenario's
    (harness.core.constraints), which every controller is given: the MPPI family's rollouts and
    the NMPC (the guidance, l1_mpc) add their barrier to their cost; px4_pid, a cascade of PIDs
    with no cost to add it to, flies without them (they are judged all the same)."""

    params: VehicleParams
    control_dt_s: float
    device: str
    seed: int
    constraints: Constraints = field(default_factory=Constraints)


def _px4_pid(cfg: px4_pid.PX4PIDConfig, ctx: BuildContext) -> Controller:
    return px4_pid.PX4PID(cfg, ctx.params, ctx.control_dt_s)


def _mppi(cfg: mppi.AnyMPPIConfig, ctx: BuildContext) -> Controller:
    return mppi.MPPIController(cfg, ctx.params, ctx.control_dt_s, ctx.device, ctx.seed, ctx.constraints)


def _px4_pid_batch(cfgs: list[px4_pid.PX4PIDConfig], ctxs: list[BuildContext], device: str) -> BatchController:
    from controller import px4_pid_batch  # Warp, imported only by a batch

    return px4_pid_batch.build(cfgs, ctxs, device)


def _mppi_batch(cfgs: list[mppi.AnyMPPIConfig], ctxs: list[BuildContext], device: str) -> BatchController:
    from controller.mppi_batch import BatchMPPI

    return BatchMPPI(cfgs, ctxs, device)


def _l1_mpc(cfg: l1_mpc.L1MPCConfig, ctx: BuildContext) -> Controller:
    return l1_mpc.L1MPC(cfg, ctx.params, ctx.control_dt_s, ctx.constraints)


CONTROLLERS: Registry[Controller] = Registry("controller", group="sampi.controllers")
CONTROLLERS.register("px4_pid", px4_pid.PX4PIDConfig, _px4_pid, summary="PX4-style cascaded PID (CPU)",
                     batch=_px4_pid_batch)
CONTROLLERS.register("mppi", mppi.MPPIConfig, _mppi, extra="warp", summary="MPPI, K = 5000 (Warp)", batch=_mppi_batch)
CONTROLLERS.register(
    "l1_mppi", mppi.L1MPPIConfig, _mppi, extra="warp", summary="MPPI with the L1 observer (Warp)", batch=_mppi_batch
)
# sa_mppi batches with guidance: off only (its guidance in the batch waits for the Warp NMPC solver)
CONTROLLERS.register(
    "sa_mppi", mppi.SAMPPIConfig, _mppi, extra="warp", summary="SA-MPPI (Warp + CasADi guidance)", batch=_mppi_batch
)
CONTROLLERS.register("l1_mpc", l1_mpc.L1MPCConfig, _l1_mpc, extra="nmpc", summary="NMPC with the L1 observer (CasADi)")


class ControllerBuildError(Exception):
    """A controller that cannot be built here (a missing extra, an unavailable device)."""


def build_controller(cfg: ControllerConfigBase, ctx: BuildContext) -> Controller:
    entry = CONTROLLERS[cfg.type]
    try:
        return entry.build(cfg, ctx)
    except ImportError as e:
        raise ControllerBuildError(entry.missing("controller", e)) from None
    except ValueError as e:  # Warp's answer to a device it does not have
        raise ControllerBuildError(f"controller {cfg.type} on device {ctx.device!r}: {e}") from None
