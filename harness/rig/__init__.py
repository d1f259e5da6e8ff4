"""The rig: what stands between the plant's truth and the controller, both ways (the state it
reads, and when; its command, and when it acts, and what it gives). The runner flies every
flight through the flight's rig.

    Rig            the Protocol the runner flies through
    IdealRig       today's loop: the truth at the tick, the command at once (every golden flight)
    SimRig         a rig of parts (RigConfig), each a RIG_PARTS entry with its own record:
                     state       harness.rig.state: estimator grid, noise, bias, rate, latency
                     command     harness.rig.command: compute time, link latency, rate low-pass
                     inner_loop  harness.rig.inner: PX4's rate loop at its rate, its gyro filters
                     battery     harness.rig.actuation: the thrust sag over the flight
                     motors      harness.rig.actuation: per-motor thrust factors

A vehicle over MAVLink brings its own rig (harness.mavlink.backend.VehicleRig: the vehicle's
estimate, in the vehicle's time). Random draws come from the run's seed (a stream of the rig's own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pydantic import Field

from harness.core import (
    CTBR,
    RATE,
    Array,
    Command,
    Effect,
    Plant,
    RateGains,
    Registry,
    StrictModel,
    VehicleParams,
    allocation_matrix,
)
from harness.rig.actuation import Battery, BatteryConfig, Motors, MotorsConfig, actuation_effect
from harness.rig.command import CommandConfig, CommandPath
from harness.rig.inner import InnerLoop, InnerLoopConfig
from harness.rig.state import Seen, StateConfig, StateSource


class Rig(Protocol):
    """What the controller reads at a tick and when, and what the plant flies at each step."""

    ideal: bool

    def reset(self, x0: Array) -> None: ...

    def tick_time_s(self, k: int, nominal_s: float) -> float:
        """The time of tick k (scheduled at nominal_s): the reference and the controller use it."""
        ...

    def seen(self, t_s: float, plant: Plant, x_true: Array) -> Array:
        """The state the controller reads at this tick (x_true: the plant's truth now)."""
        ...

    def issue(self, t_s: float, cmd: Command) -> None:
        """The controller's command at this tick."""
        ...

    def command_at(self, t_s: float, cmd: Command, plant: Plant) -> Command:
        """What the plant flies in the step from t_s (cmd: this tick's command)."""
        ...

    def effect(self, t_s: float, plant: Plant) -> Effect | None:
        """An external wrench the rig adds in this step (actuation), or None."""
        ...

    def after_step(self, t_s: float, plant: Plant) -> None:
        """The plant's truth at t_s, after a step."""
        ...

    def info(self) -> dict[str, object]:
        """Its record in summary.json."""
        ...


class IdealRig:
    """The truth at the tick, in simulated time: the controller reads what the plant is, and its
    command acts at once (the runner's own loop, bit for bit the flights before the rig)."""

    ideal = True

    def reset(self, x0: Array) -> None:
        pass

    def tick_time_s(self, k: int, nominal_s: float) -> float:
        return nominal_s

    def seen(self, t_s: float, plant: Plant, x_true: Array) -> Array:
        return x_true

    def issue(self, t_s: float, cmd: Command) -> None:
        pass

    def command_at(self, t_s: float, cmd: Command, plant: Plant) -> Command:
        return cmd

    def effect(self, t_s: float, plant: Plant) -> Effect | None:
        return None

    def after_step(self, t_s: float, plant: Plant) -> None:
        pass

    def info(self) -> dict[str, object]:
        return {"name": "ideal"}


class ConnectionConfig(StrictModel):
    """The real rig's connection, so that `sampi run SCENARIO --rig FILE --backend mavlink` needs no
    other flag and its simulated twin flies the same numbers."""

    connect: str | None = None
    mocap: str | None = None
    preflight_limits: str | None = Field(None, description="a preflight limits YAML (relative to the rig file)")


class RigConfig(StrictModel):
    """A rig of parts (each left out: ideal). `sources` says where each number comes from (field
    path -> a PX4 parameter default, the paper, a datasheet, a measurement); a shipped rig has one
    for every number it sets."""

    name: str = Field("custom", pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    state: StateConfig = Field(default_factory=StateConfig)
    command: CommandConfig = Field(default_factory=CommandConfig)
    inner_loop: InnerLoopConfig | None = None
    battery: BatteryConfig = Field(default_factory=BatteryConfig)
    motors: MotorsConfig = Field(default_factory=MotorsConfig)
    compensation: bool | None = Field(
        None, description="the controllers predict the delayed state forward (None: on when the rig has delay)"
    )
    connection: ConnectionConfig | None = None
    sources: dict[str, str] = Field(default_factory=dict)

    @property
    def ideal(self) -> bool:
        return (self.state.ideal and self.command.ideal and self.inner_loop is None
                and self.battery == BatteryConfig() and self.motors == MotorsConfig())  # fmt: skip

    @property
    def nominal_delay_s(self) -> tuple[float, float]:
        """(state, command): the delays a controller can compensate, at their means: the state's
        latency and jitter's mean plus half its sample period and half its grid; the command's
        compute time, latency and jitter's mean."""
        st, cm = self.state, self.command
        rate = st.rate_hz if st.max_rate_hz <= 0 else min(st.rate_hz or math.inf, st.max_rate_hz)
        state = st.latency_s + st.jitter_s / 2 + (0.5 / rate if 0 < rate < math.inf else 0.0) + st.grid_s / 2
        return state, cm.compute_s + cm.latency_s + cm.jitter_s / 2

    @property
    def has_delay(self) -> bool:
        s, c = self.nominal_delay_s
        return s + c > 0

    def compensates(self) -> bool:
        return self.has_delay if self.compensation is None else self.compensation


@dataclass(frozen=True)
class PartContext:
    """What a rig part may need besides its own config: the vehicle, the plant's rate gains, the
    steps, and its own random stream (spawned from the run's seed, apart from the plant's draws)."""

    params: VehicleParams
    gains: RateGains
    plant_dt_s: float
    control_dt_s: float
    rng: np.random.Generator


# The parts, one registry as every role has: name -> (its config, build(config, PartContext)).
RIG_PARTS: Registry[Any] = Registry("rig part")
RIG_PARTS.register("state", StateConfig, lambda c, x: StateSource(c, x.rng, round(x.plant_dt_s * 1e6)),
                   summary="the state the controller reads: sampled, noisy, late")
RIG_PARTS.register("command", CommandConfig,
                   lambda c, x: CommandPath(c, x.rng, x.control_dt_s, CTBR(x.params.hover_thrust_n, np.zeros(3))),
                   summary="when the command acts: compute, link, low-pass")
RIG_PARTS.register("inner_loop", InnerLoopConfig, lambda c, x: InnerLoop(c, x.gains, x.params, x.plant_dt_s, x.rng),
                   summary="PX4's rate loop at its rate, its gyro filters")
RIG_PARTS.register("battery", BatteryConfig, lambda c, x: Battery(c), summary="the thrust falling over the flight")
RIG_PARTS.register("motors", MotorsConfig, lambda c, x: Motors(c, x.rng), summary="per-motor thrust factors")


class SimRig:
    """A simulated rig of parts (RigConfig), in simulated time, each part built by its RIG_PARTS entry."""

    ideal = False

    def __init__(
        self, cfg: RigConfig, params: VehicleParams, gains: RateGains, plant_dt_s: float, control_dt_s: float,
        seed: int,
    ) -> None:
        self.cfg = cfg
        names = list(RIG_PARTS)
        streams = dict(zip(names, np.random.default_rng([seed, 0x51A]).spawn(len(names)), strict=True))
        parts: dict[str, Any] = {}
        for name in names:
            part_cfg = getattr(cfg, name)
            if part_cfg is not None:
                parts[name] = RIG_PARTS[name].build(part_cfg, PartContext(params, gains, plant_dt_s, control_dt_s,
                                                                          streams[name]))  # fmt: skip
        self.parts = parts
        self.source: StateSource = parts["state"]
        self.path: CommandPath = parts["command"]
        self.inner: InnerLoop | None = parts.get("inner_loop")
        self.factor_parts = [parts["battery"], parts["motors"]]
        self.acting = cfg.battery != BatteryConfig() or cfg.motors != MotorsConfig()
        self.alloc = allocation_matrix(params)

    def reset(self, x0: Array) -> None:
        x = np.asarray(x0, dtype=float)
        if self.inner is not None:
            self.inner.reset(x[RATE])
        self.source.push(0, x)
        self.source.read(0)
        if self.source.newest is None:  # before the first message arrives, the start state is known
            self.source.newest = Seen(0, 0, x.copy())

    def tick_time_s(self, k: int, nominal_s: float) -> float:
        return nominal_s

    def seen(self, t_s: float, plant: Plant, x_true: Array) -> Array:
        s = self.source.read(round(t_s * 1e6))
        assert s is not None
        return s.x.copy()

    def issue(self, t_s: float, cmd: Command) -> None:
        self.path.issue(round(t_s * 1e6), cmd)

    def command_at(self, t_s: float, cmd: Command, plant: Plant) -> Command:
        t_us = round(t_s * 1e6)
        acting = self.path.active(t_us)
        return acting if self.inner is None else self.inner.step(t_us, acting)

    def effect(self, t_s: float, plant: Plant) -> Effect | None:
        if not self.acting:
            return None
        k = np.prod([p.factors(t_s) for p in self.factor_parts], axis=0)
        return actuation_effect(self.alloc, k, plant.motor_thrusts_n)

    def after_step(self, t_s: float, plant: Plant) -> None:
        x = plant.state
        if self.inner is not None:  # the gyro path on the rates just reached; the controller reads it
            x[RATE] = self.inner.filter(x[RATE])
        self.source.push(round(t_s * 1e6), x)

    def info(self) -> dict[str, object]:
        state_s, command_s = self.cfg.nominal_delay_s
        return {
            "name": self.cfg.name,
            "nominal_delay_s": {"state": state_s, "command": command_s},
            "compensation": self.cfg.compensates(),
            "state": {**self.cfg.state.model_dump(), "sent": self.source.sent, "dropped": self.source.dropped},
            "command": self.path.info(),
            "inner_loop": None if self.inner is None else self.inner.info(),
            "battery": self.parts["battery"].info(),
            "motors": self.parts["motors"].info(),
            "sources": dict(self.cfg.sources),
        }


def build_rig(
    cfg: RigConfig | None, params: VehicleParams, gains: RateGains, plant_dt_s: float, control_dt_s: float, seed: int
) -> Rig:
    """The flight's rig: IdealRig for no rig or an all-ideal one (the runner's own loop, bit for bit)."""
    if cfg is None or cfg.ideal:
        return IdealRig()
    return SimRig(cfg, params, gains, plant_dt_s, control_dt_s, seed)
