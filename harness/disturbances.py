"""Disturbances: each a small class returning its Effect at (t_s, state): the air velocity at the
vehicle and/or an external body wrench. Each plant turns air into force with its own
aerodynamics (the native plant with the model's linear drag on the air-relative velocity).

Every disturbance has a pydantic config (the scenario's `disturbances[]` entries, told apart by
`type`) and is built with the vehicle parameters and its own seeded random generator, so that a
scenario's seed fixes every random draw.

- `wind`: constant wind, an air velocity (world ENU).
- `fan_gust`: a fan at pos_w_m blowing along dir_w with outlet speed outlet_speed_mps. The air
  speed at a point with axial distance s and off-axis angle theta is
  outlet_speed * min(1, core_length_m / s) * exp(-(theta / spread_rad)^2 / 2), zero behind the
  fan; the jet is an air velocity, as wind is. It blows during the `on_s` intervals of its schedule.
- `body_force`: an unmodeled constant force (and torque) in the body frame; the paper's
  composite case is a force along body z.
- `actuator_noise`: zero-mean Gaussian noise on each motor's thrust, mapped to a wrench through
  the quad-X allocation.
- `process_noise`: zero-mean Gaussian force and torque, drawn every plant step.
- `dryden`: a steady wind with Dryden turbulence on it (MIL-F-8785C, low altitude, the form
  JSBSim's Milspec model uses): along the mean wind (u), across it (v) and vertical (w), each a
  first-order Gauss-Markov process with sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w /
  (0.177 + 0.000823 h)^0.4, scale lengths L_u = L_v = h / (0.177 + 0.000823 h)^1.2, L_w = h
  (h in ft, clipped to [10, 1000] ft) and correlation times L_u / V, L_u / (2V), L_w / (2V), V
  the airspeed; discretized exactly at each step. W20 is the wind speed at 20 ft, given or from
  the severity (light 15 kt, moderate 30 kt, severe 45 kt). An air velocity, for every plant
  (the jsbsim plant can instead run JSBSim's own turbulence: its `turbulence` option).

Every type also flies in a batch (many vehicles in lockstep, harness.core.batch): its registry
entry's `batch` builds it for B vehicles from each vehicle's own single-vehicle object, in Warp
kernels (harness.disturbances_batch, imported only then); `batch_disturbances` builds a batch's
slots, each vehicle seeded as its single flight is (disturbance_seeds). Deterministic types give
the single flight's effect, force_pulses its own pulse times; the noise types draw per-vehicle
streams on the device (the same distribution, not numpy's draws).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field, field_validator, model_validator

from harness.core import POS, VEL, Array, Disturbance, Effect, Registry, StrictModel, VehicleParams, allocation_matrix
from harness.core.batch import BatchBuildError, BatchDisturbance

Vec3 = tuple[float, float, float]


class _Config(StrictModel):
    start_s: float = Field(0.0, ge=0, description="the disturbance acts from this time on")

    def steady_air_w_mps(self) -> Vec3:
        """The steady air velocity it adds everywhere (world ENU; zero: none, or only a local one)."""
        return (0.0, 0.0, 0.0)

    def air_speeds_mps(self) -> dict[tuple[str, ...], float]:
        """The air speeds it states, by field path (for the scenario's bound on them)."""
        return {}


class WindConfig(_Config):
    type: Literal["wind"]
    vel_w_mps: Vec3 = Field(description="wind velocity, world ENU")

    def steady_air_w_mps(self) -> Vec3:
        return self.vel_w_mps

    def air_speeds_mps(self) -> dict[tuple[str, ...], float]:
        return {("vel_w_mps",): float(np.linalg.norm(self.vel_w_mps))}


class FanGustConfig(_Config):
    type: Literal["fan_gust"]
    pos_w_m: Vec3
    dir_w: Vec3 = Field(description="blowing direction (normalized on load)")
    outlet_speed_mps: float = Field(4.1, ge=0)
    core_length_m: float = Field(0.5, gt=0, description="distance over which the jet keeps its outlet speed")
    spread_rad: float = Field(0.35, gt=0, description="off-axis angle scale of the jet")
    on_s: list[tuple[float, float]] | None = Field(
        None, description="[start_s, end_s] intervals when the fan blows (left out: always, from start_s)"
    )

    def air_speeds_mps(self) -> dict[tuple[str, ...], float]:
        return {("outlet_speed_mps",): self.outlet_speed_mps}

    @field_validator("dir_w")
    @classmethod
    def _nonzero(cls, v: Vec3) -> Vec3:
        if np.linalg.norm(v) < 1e-9:
            raise ValueError("dir_w must not be the zero vector")
        return v

    @field_validator("on_s")
    @classmethod
    def _ordered(cls, v: list[tuple[float, float]] | None) -> list[tuple[float, float]] | None:
        for a, b in v or []:
            if not b > a:
                raise ValueError(f"interval [{a}, {b}] must have end > start")
        return v


class BodyForceConfig(_Config):
    type: Literal["body_force"]
    force_b_n: Vec3 = (0.0, 0.0, 0.0)
    torque_b_nm: Vec3 = (0.0, 0.0, 0.0)


class ForcePulsesConfig(_Config):
    type: Literal["force_pulses"]
    force_b_n: Vec3 = Field(description="each pulse's force, body FLU, N")
    width_s: float = Field(0.3, gt=0, le=10.0, description="each pulse's length, s")
    rate_hz: float = Field(
        0.5, gt=0, le=10.0,
        description="mean pulses a second: the gaps between pulses are exponential (Poisson arrivals), drawn "
        "from the run's seed, so no controller can learn when the next one comes",
    )  # fmt: skip
    end_s: float | None = Field(None, gt=0, description="no pulse starts at or after this time (left out: none)")


class ActuatorNoiseConfig(_Config):
    type: Literal["actuator_noise"]
    std_n: float = Field(0.05, ge=0, description="std of each motor's thrust noise, N")


class ProcessNoiseConfig(_Config):
    type: Literal["process_noise"]
    force_std_n: float = Field(0.02, ge=0)
    torque_std_nm: float = Field(2e-4, ge=0)


# MIL-F-8785C (Fig. 11): the wind speed at 20 ft of light, moderate and severe turbulence, m/s.
DRYDEN_W20_MPS = {"light": 15 * 0.514444, "moderate": 30 * 0.514444, "severe": 45 * 0.514444}


class DrydenConfig(_Config):
    type: Literal["dryden"]
    mean_wind_w_mps: Vec3 = Field((0.0, 0.0, 0.0), description="the steady wind the turbulence rides on (applied)")
    severity: Literal["light", "moderate", "severe"] | None = None
    wind_speed_20ft_mps: float | None = Field(None, ge=0, description="W20 (overrides the severity's)")

    @model_validator(mode="after")
    def _given(self) -> DrydenConfig:
        if self.severity is None and self.wind_speed_20ft_mps is None:
            raise ValueError("give severity (light, moderate, severe) or wind_speed_20ft_mps")
        return self

    def steady_air_w_mps(self) -> Vec3:
        return self.mean_wind_w_mps

    def air_speeds_mps(self) -> dict[tuple[str, ...], float]:
        out: dict[tuple[str, ...], float] = {("mean_wind_w_mps",): float(np.linalg.norm(self.mean_wind_w_mps))}
        if self.wind_speed_20ft_mps is not None:
            out[("wind_speed_20ft_mps",)] = self.wind_speed_20ft_mps
        return out


class Wind:
    def __init__(self, cfg: WindConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.start_s = cfg.start_s
        self.vel_w_mps = np.asarray(cfg.vel_w_mps, dtype=float)

    def effect(self, t_s: float, state: Array) -> Effect:
        if t_s < self.start_s:
            return Effect()
        return Effect(air_vel_w_mps=self.vel_w_mps.copy())


class FanGust:
    def __init__(self, cfg: FanGustConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.pos_w_m = np.asarray(cfg.pos_w_m, dtype=float)
        d = np.asarray(cfg.dir_w, dtype=float)
        self.dir_w = d / np.linalg.norm(d)

    def blowing(self, t_s: float) -> bool:
        if t_s < self.cfg.start_s:
            return False
        return self.cfg.on_s is None or any(a <= t_s < b for a, b in self.cfg.on_s)

    def air_speed_mps(self, pos_w_m: Array) -> float:
        """Jet speed at a point (0 behind the fan)."""
        rel = pos_w_m - self.pos_w_m
        s = float(rel @ self.dir_w)
        if s <= 0.0:
            return 0.0
        radial = float(np.linalg.norm(rel - s * self.dir_w))
        theta = np.arctan2(radial, s)
        axial = min(1.0, self.cfg.core_length_m / s)
        return float(self.cfg.outlet_speed_mps * axial * np.exp(-0.5 * (theta / self.cfg.spread_rad) ** 2))

    def effect(self, t_s: float, state: Array) -> Effect:
        if not self.blowing(t_s):
            return Effect()
        return Effect(air_vel_w_mps=self.air_speed_mps(state[POS]) * self.dir_w)


class BodyForce:
    def __init__(self, cfg: BodyForceConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.start_s = cfg.start_s
        self.force = np.asarray(cfg.force_b_n, dtype=float)
        self.torque = np.asarray(cfg.torque_b_nm, dtype=float)

    def effect(self, t_s: float, state: Array) -> Effect:
        if t_s < self.start_s:
            return Effect()
        return Effect(self.force.copy(), self.torque.copy())


class ForcePulses:
    """Unmodeled force pulses at seeded Poisson arrival times, each width_s long; the next starts
    an exponential gap after the last ends (drawn as the flight reaches it: one draw a pulse)."""

    def __init__(self, cfg: ForcePulsesConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.force = np.asarray(cfg.force_b_n, dtype=float)
        self.rng = rng
        self.next_start_s = cfg.start_s + float(rng.exponential(1.0 / cfg.rate_hz))

    def effect(self, t_s: float, state: Array) -> Effect:
        while t_s >= self.next_start_s + self.cfg.width_s:  # past this pulse: draw the next
            self.next_start_s += self.cfg.width_s + float(self.rng.exponential(1.0 / self.cfg.rate_hz))
        end = self.cfg.end_s
        if t_s < self.next_start_s or (end is not None and self.next_start_s >= end):
            return Effect()
        return Effect(self.force.copy(), np.zeros(3))


class ActuatorNoise:
    def __init__(self, cfg: ActuatorNoiseConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.start_s = cfg.start_s
        self.std_n = cfg.std_n
        self.alloc = allocation_matrix(params)
        self.rng = rng

    def effect(self, t_s: float, state: Array) -> Effect:
        noise = self.alloc @ self.rng.normal(0.0, self.std_n, 4)
        if t_s < self.start_s:
            return Effect()
        return Effect(np.array([0.0, 0.0, noise[0]]), noise[1:].copy())


class ProcessNoise:
    def __init__(self, cfg: ProcessNoiseConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.start_s = cfg.start_s
        self.cfg = cfg
        self.rng = rng

    def effect(self, t_s: float, state: Array) -> Effect:
        f = self.rng.normal(0.0, self.cfg.force_std_n, 3)
        tau = self.rng.normal(0.0, self.cfg.torque_std_nm, 3)
        if t_s < self.start_s:
            return Effect()
        return Effect(f, tau)


class Dryden:
    """Dryden turbulence (see the module docstring) on a steady mean wind; seeded by `rng`."""

    FT = 0.3048

    def __init__(self, cfg: DrydenConfig, params: VehicleParams, rng: np.random.Generator) -> None:
        self.start_s = cfg.start_s
        self.mean = np.asarray(cfg.mean_wind_w_mps, dtype=float)
        w20 = cfg.wind_speed_20ft_mps
        self.w20_mps = w20 if w20 is not None else DRYDEN_W20_MPS[cfg.severity or "light"]
        horiz = np.array([self.mean[0], self.mean[1], 0.0])
        u = horiz / np.linalg.norm(horiz) if np.linalg.norm(horiz) > 1e-9 else np.array([1.0, 0.0, 0.0])
        self.axes = np.column_stack([u, np.cross([0.0, 0.0, 1.0], u), [0.0, 0.0, 1.0]])  # world <- (u, v, w)
        self.rng = rng
        self.xi: Array | None = None  # (u, v, w) turbulence, m/s
        self.t_last = 0.0

    def scales(self, height_m: float) -> tuple[Array, Array]:
        """(sigma (3,) m/s, scale lengths (3,) m of u, v, w) at a height."""
        h = min(max(height_m / self.FT, 10.0), 1000.0)
        k = 0.177 + 0.000823 * h
        sig_w = 0.1 * self.w20_mps
        sig_u = sig_w / k**0.4
        l_u = h / k**1.2 * self.FT
        return np.array([sig_u, sig_u, sig_w]), np.array([l_u, l_u / 2.0, h * self.FT / 2.0])

    def effect(self, t_s: float, state: Array) -> Effect:
        sigma, length = self.scales(float(state[2]))
        if self.xi is None:
            self.xi = sigma * self.rng.standard_normal(3)  # the stationary distribution
            self.t_last = t_s
        dt = t_s - self.t_last
        if dt > 0.0:
            airspeed = float(np.linalg.norm(state[VEL] - self.mean - self.axes @ self.xi))
            a = np.exp(-dt * airspeed / length)
            self.xi = a * self.xi + sigma * np.sqrt(1.0 - a * a) * self.rng.standard_normal(3)
            self.t_last = t_s
        if t_s < self.start_s:
            return Effect()
        return Effect(air_vel_w_mps=self.mean + self.axes @ self.xi)


class Combined:
    """The sum of several disturbances."""

    def __init__(self, parts: list[Disturbance]) -> None:
        self.parts = parts

    def effect(self, t_s: float, state: Array) -> Effect:
        """Effect() + each part's, in order (summed in place: the same additions)."""
        force, torque, air = np.zeros(3), np.zeros(3), np.zeros(3)
        for part in self.parts:
            e = part.effect(t_s, state)
            force += e.force_b_n
            torque += e.torque_b_nm
            air += e.air_vel_w_mps
        return Effect(force, torque, air)


def _batched(kind: str) -> Callable[..., BatchDisturbance]:
    """`kind`'s batched builder (harness.core.batch's disturbance signature, and duration_s: the
    flight's length, which force_pulses without an end_s needs). Each vehicle's disturbance is first
    built as the local executor builds it, with np.random.default_rng(its seed); the batch
    (harness.disturbances_batch, which imports Warp) takes its parameters from those objects.
    seeds[b]: the SeedSequence of vehicle b's generator for it (batch_disturbances passes the child
    make_disturbances spawns), or an int (SeedSequence(int)); ignored where configs[b] is None."""

    def build(
        configs: list[BaseModel | None], params: list[VehicleParams], seeds: list[int | np.random.SeedSequence],
        device: str, duration_s: float | None = None,
    ) -> BatchDisturbance:  # fmt: skip
        import harness.disturbances_batch as disturbances_batch  # Warp: only where a batch is built

        seqs = [s if isinstance(s, np.random.SeedSequence) else np.random.SeedSequence(s) for s in seeds]
        singles = [None if c is None else make_disturbance(c, p, np.random.default_rng(q))
                   for c, p, q in zip(configs, params, seqs, strict=True)]  # fmt: skip
        return disturbances_batch.build(kind, configs, singles, seqs, device, duration_s)

    return build


DISTURBANCES: Registry[Disturbance] = Registry("disturbance", group="sampi.disturbances")
DISTURBANCES.register("wind", WindConfig, Wind, summary="steady wind (air velocity)", batch=_batched("wind"))
DISTURBANCES.register(
    "fan_gust", FanGustConfig, FanGust, summary="a fan jet (air velocity field), scheduled", batch=_batched("fan_gust")
)
DISTURBANCES.register(
    "body_force", BodyForceConfig, BodyForce, summary="unmodeled constant body force and torque",
    batch=_batched("body_force"),
)  # fmt: skip
DISTURBANCES.register(
    "force_pulses", ForcePulsesConfig, ForcePulses, summary="unmodeled body force pulses at seeded Poisson times",
    batch=_batched("force_pulses"),
)  # fmt: skip
DISTURBANCES.register(
    "actuator_noise", ActuatorNoiseConfig, ActuatorNoise, summary="Gaussian motor thrust noise",
    batch=_batched("actuator_noise"),
)  # fmt: skip
DISTURBANCES.register(
    "process_noise", ProcessNoiseConfig, ProcessNoise, summary="Gaussian body force and torque",
    batch=_batched("process_noise"),
)  # fmt: skip
DISTURBANCES.register(
    "dryden", DrydenConfig, Dryden, summary="steady wind with Dryden turbulence (air velocity)",
    batch=_batched("dryden"),
)  # fmt: skip


def make_disturbance(cfg: BaseModel, params: VehicleParams, rng: np.random.Generator) -> Disturbance:
    return DISTURBANCES[cfg.type].build(cfg, params, rng)  # type: ignore[attr-defined]


def make_disturbances(cfgs: list[BaseModel], params: VehicleParams, seed: int) -> Combined:
    """Build every disturbance, each with its own generator spawned from the scenario seed."""
    seeds = disturbance_seeds(seed, len(cfgs))
    return Combined([make_disturbance(c, params, np.random.default_rng(s)) for c, s in zip(cfgs, seeds, strict=True)])


def disturbance_seeds(seed: int, n: int) -> list[np.random.SeedSequence]:
    """The seeds of a flight's n disturbances' generators (the i-th disturbance's the i-th child of
    the scenario seed): the single flight's and the batch's."""
    return np.random.SeedSequence(seed).spawn(n)


def batch_disturbances(
    per_vehicle_cfgs: list[list[BaseModel]], params: list[VehicleParams], seeds: list[int], device: str,
    duration_s: float | None = None,
) -> list[BatchDisturbance]:  # fmt: skip
    """The disturbances of B vehicles as the batch's slots: one BatchDisturbance per (type,
    occurrence), in the order they first appear (vehicle b's second `wind` is slot (wind, 1); a
    vehicle lacking a slot gets nothing added there). Vehicle b's disturbances are seeded from
    seeds[b] as make_disturbances seeds its single flight (disturbance_seeds: the same seed means
    the same generators). duration_s: the longest flight, s (force_pulses without an end_s draws
    its schedule over it). A type that cannot batch raises BatchBuildError naming it, before
    anything is built."""
    n = len(per_vehicle_cfgs)
    if len(params) != n or len(seeds) != n:
        raise ValueError(f"{n} vehicles' disturbances, {len(params)} params and {len(seeds)} seeds")
    slots: dict[tuple[str, int], tuple[list[BaseModel | None], list[int | np.random.SeedSequence]]] = {}
    for b, (cfgs, seed) in enumerate(zip(per_vehicle_cfgs, seeds, strict=True)):
        seen: dict[str, int] = {}
        for cfg, child in zip(cfgs, disturbance_seeds(seed, len(cfgs)), strict=True):
            kind: str = cfg.type  # type: ignore[attr-defined]
            k = seen[kind] = seen.get(kind, -1) + 1
            slot_cfgs, slot_seeds = slots.setdefault((kind, k), ([None] * n, list(seeds)))
            slot_cfgs[b], slot_seeds[b] = cfg, child
    for kind, _ in slots:
        if DISTURBANCES[kind].batch is None:
            raise BatchBuildError(f"disturbance {kind!r} cannot fly in a batch (its type has no batched builder)")
    extra = {} if duration_s is None else {"duration_s": duration_s}
    out: list[BatchDisturbance] = []
    for (kind, _), (slot_cfgs, slot_seeds) in slots.items():
        builder = DISTURBANCES[kind].batch
        assert builder is not None
        out.append(builder(slot_cfgs, params, slot_seeds, device, **extra))
    return out


def active_windows(cfgs: list[BaseModel], duration_s: float) -> list[dict[str, object]]:
    """When each disturbance acts, as {index, type, start_s, end_s} within [0, duration_s] (for
    the report's shading and the recording). Noise acts throughout from its start_s."""
    out: list[dict[str, object]] = []
    for i, cfg in enumerate(cfgs):
        start = float(getattr(cfg, "start_s", 0.0))
        spans = [(start, duration_s)]
        on = getattr(cfg, "on_s", None)
        if on is not None:
            spans = [(max(a, start), min(b, duration_s)) for a, b in on]
        for a, b in spans:
            if b > a:
                out.append({"index": i, "type": getattr(cfg, "type", "?"), "start_s": a, "end_s": b})
    return out
