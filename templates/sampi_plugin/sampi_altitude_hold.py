"""A sampi plug-in: one controller and one disturbance from another package (the template of
README's "Controllers, plants and disturbances from other packages").

Import from sampi only `harness.core` (the state layout, the command and reference types, the
config bases, `Entry`) and, for a controller, `controller.registry.BuildContext`: the registries
load this module while they are built, so the rest of the harness is not there yet.

What each role's `build` receives:
    controller   build(cfg, ctx)          ctx.params (VehicleParams), ctx.control_dt_s, ctx.device, ctx.seed
    disturbance  build(cfg, params, rng)  rng: numpy Generator, seeded from the scenario's seed
    plant        build(params, cfg)       cfg subclasses harness.plants.PlantConfigBase
    trajectory   build(cfg)
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from controller.registry import BuildContext
from harness.core import CTBR, POS, QUAT, VEL, Array, ControllerConfigBase, Effect, Entry, RefWindow, StrictModel


class AltitudeHoldConfig(ControllerConfigBase):
    """Altitude hold, level: a PD loop on z; x and y are not tracked (a template, not a tracker)."""

    type: Literal["altitude_hold"] = "altitude_hold"
    z_p: float = Field(6.0, ge=0, description="1/s^2 per m")
    z_d: float = Field(4.0, ge=0, description="1/s")
    level_p: float = Field(8.0, ge=0, description="body rate per rad of tilt, 1/s")


class AltitudeHold:
    """The Controller protocol of harness.core: name, ref_steps, ref_dt_s, realtime, reset,
    update, telemetry, info, close."""

    name = "altitude_hold"
    ref_steps = 0  # only the reference now (row 0 of the window)
    realtime = False

    def __init__(self, cfg: AltitudeHoldConfig, ctx: BuildContext) -> None:
        self.cfg, self.params, self.ref_dt_s = cfg, ctx.params, ctx.control_dt_s

    def reset(self, t_s: float, state: Array) -> None:
        pass

    def update(self, t_s: float, state: Array, ref: RefWindow) -> CTBR:
        c, p = self.cfg, self.params
        acc_z = c.z_p * (ref.pos_w_m[0, 2] - state[POS][2]) + c.z_d * (ref.vel_w_mps[0, 2] - state[VEL][2])
        qw, qx, qy, qz = state[QUAT]
        up_b = np.array([2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx**2 + qy**2)])  # world z, in body
        thrust_n = p.mass_kg * (p.gravity_mps2 + acc_z + ref.acc_w_mps2[0, 2]) / max(up_b[2], 0.5)
        rate = c.level_p * np.array([-up_b[1], up_b[0], 0.0])  # turn body z onto world z: level
        return CTBR(thrust_n=float(thrust_n), rate_b_radps=rate)

    def telemetry(self) -> dict[str, float]:
        return {}

    def info(self) -> dict[str, object]:
        return {"output": "ctbr"}

    def close(self) -> None:
        pass


class SidePushConfig(StrictModel):
    """A constant force along body +y during the `on_s` intervals (a shove from the side)."""

    type: Literal["side_push"] = "side_push"
    force_n: float = 0.2
    # [[start, end], ...] in s, as fan_gust's: the report shades these windows; None: always on
    on_s: list[tuple[float, float]] | None = None


class SidePush:
    """The Disturbance protocol of harness.core: effect(t_s, state) -> Effect."""

    def __init__(self, cfg: SidePushConfig, params: object, rng: np.random.Generator) -> None:
        self.cfg = cfg

    def effect(self, t_s: float, state: Array) -> Effect:
        on = self.cfg.on_s is None or any(a <= t_s < b for a, b in self.cfg.on_s)
        return Effect(force_b_n=np.array([0.0, self.cfg.force_n if on else 0.0, 0.0]))


# The entry points' objects (pyproject.toml): the name must be the entry point's name.
CONTROLLER = Entry("altitude_hold", AltitudeHoldConfig, AltitudeHold, summary="altitude hold, level (a plug-in)")
DISTURBANCE = Entry("side_push", SidePushConfig, SidePush, summary="constant body +y force, scheduled (a plug-in)")
