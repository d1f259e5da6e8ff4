"""Can the flight succeed? The arithmetic done before anything flies, by `sampi validate`, `sampi
run` and every suite run (through harness.scenario_io) and by `sampi preflight`'s thrust_margin.

The thrust a reference asks for. To follow it the vehicle's thrust vector must give the reference's
acceleration against gravity and against the linear drag of the air-relative velocity (the core
model, harness.core.dynamics):

    f_W(t) = m (a_ref(t) + g e_z) + D (v_ref(t) - w)

with D the vehicle's linear drag (per body axis, taken here in world axes: exact when the three
coefficients are equal, as Table I's are) and w the scenario's steady wind (each disturbance's
`steady_air_w_mps`: a `wind`, a `dryden`'s mean; a fan's jet is local and left out), taken as
blowing from t = 0. The reference is sampled every SAMPLE_DT_S (at most MAX_SAMPLES points). Its
peak |f_W| is compared with the plant vehicle's four motors at full command, 4 T(1) (the vehicle
the plant flies: the plant's own vehicle, else the scenario's, with the mismatch applied); the
angle of f_W from the vertical is the tilt the reference asks for.

Refused (exit 2, the field named):
  - the plant's vehicle cannot lift itself: m g > 4 T(1) (`vehicle`, `plant.vehicle` or
    `plant.mismatch`);
  - the peak thrust exceeds 4 T(1) (`trajectory`);
  - the reference's tilt exceeds limits.max_tilt_rad (`trajectory`): the runner would end the
    flight as a tilt crash;
  - limits.floor_m at or above the reference's lowest point (`limits.floor_m`): the runner would
    end the flight on the floor at once;
  - an air speed above WIND_MAX_MPS (`disturbances[i].<field>`, `plant.turbulence.<field>`);
  - a constraint that the reference itself breaks (harness.core.constraints): its lowest point at
    or below constraints.floor_m (`constraints.floor_m`), a point of it on or outside
    constraints.box_m (`constraints.box_m`); the tube's centre is the reference, which never
    leaves it. Every flight would be judged on a violation the controller was asked to fly.
Warned, flown: a peak thrust above THRUST_MARGIN of 4 T(1) (little is left to correct errors;
`sampi preflight` fails the same number as `thrust_margin`); a reference inside a constraint but
within its margin_m (the barrier there pushes the vehicle off the reference). Under
`gates.crash: expected` the refusals but the wind's and the constraints' are warnings: that
flight is meant to end early.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.core import Array, RefWindow, VehicleParams
from harness.plants.base import Mismatch, plant_params
from harness.trajectories import make_trajectory, ref_window

if TYPE_CHECKING:
    from harness.scenario import Scenario

THRUST_MARGIN = 0.8  # the fraction of the motors' total a reference may ask for without a warning
SAMPLE_DT_S = 1e-3
MAX_SAMPLES = 200_000
# The highest air speed (steady wind, gust outlet, turbulence W20) a scenario may state. The models
# here are low-speed models: Table I's drag is linear in the airspeed (a fit for the few m/s of
# the paper's tests), RotorPy's aerodynamics are a small-multirotor model, and MIL-F-8785C's
# low-altitude Dryden amplitudes stop at `severe`, a 23 m/s (45 kt) wind at 20 ft. Above 30 m/s
# (a Beaufort 11 storm) a result would be an extrapolation of the models, not a flight.
WIND_MAX_MPS = 30.0
EDGE_TOL_M = 1e-9  # a reference exactly margin_m inside a constraint is not within it (float rounding)
WIND_WHY = (
    "the models here are low-speed ones (Table I's linear drag, RotorPy's small-multirotor "
    "aerodynamics, MIL-F-8785C's low-altitude turbulence, whose `severe` is a 23 m/s wind)"
)

Loc = tuple[str | int, ...]


@dataclass(frozen=True)
class ThrustNeed:
    """What a reference asks of a vehicle's motors."""

    needed_n: float  # peak |f_W|
    needed_at_s: float
    available_n: float  # 4 motors at full command
    tilt_rad: float  # peak angle of f_W from the vertical
    tilt_at_s: float
    weight_n: float

    @property
    def fraction(self) -> float:
        return self.needed_n / self.available_n


def reference_samples(trajectory: Any, duration_s: float) -> RefWindow:
    """The reference over [0, duration_s], every SAMPLE_DT_S (coarser past MAX_SAMPLES points)."""
    n = max(1, min(MAX_SAMPLES, math.ceil(duration_s / SAMPLE_DT_S)))
    return ref_window(make_trajectory(trajectory), 0.0, n, duration_s / n)


def thrust_need(vehicle: VehicleParams, ref: RefWindow, wind_w_mps: Array | None = None) -> ThrustNeed:
    """The peak thrust and tilt `ref` asks of `vehicle` in a steady wind (the module docstring)."""
    wind = np.zeros(3) if wind_w_mps is None else np.asarray(wind_w_mps, dtype=float)
    g = np.array([0.0, 0.0, vehicle.gravity_mps2])
    f = vehicle.mass_kg * (ref.acc_w_mps2 + g) + vehicle.drag * (ref.vel_w_mps - wind)
    norm = np.linalg.norm(f, axis=1)
    tilt = np.arccos(np.clip(f[:, 2] / np.maximum(norm, 1e-12), -1.0, 1.0))
    i, j = int(norm.argmax()), int(tilt.argmax())
    return ThrustNeed(
        needed_n=float(norm[i]), needed_at_s=float(ref.t_s[i]),
        available_n=float(4 * vehicle.thrust_from_command(1.0)),
        tilt_rad=float(tilt[j]), tilt_at_s=float(ref.t_s[j]), weight_n=vehicle.hover_thrust_n,
    )  # fmt: skip


def steady_wind_w_mps(disturbances: list[Any]) -> Array:
    """The sum of the disturbances' steady air velocities (world ENU)."""
    out = np.zeros(3)
    for d in disturbances:
        steady = getattr(d, "steady_air_w_mps", None)
        out += np.asarray(steady() if steady else (0.0, 0.0, 0.0), dtype=float)
    return out


def scenario_thrust_need(scenario: Scenario, vehicle: VehicleParams) -> ThrustNeed:
    """thrust_need of the scenario's whole reference, in its steady wind, for `vehicle`."""
    ref = reference_samples(scenario.trajectory, scenario.duration_s)
    return thrust_need(vehicle, ref, steady_wind_w_mps(list(scenario.disturbances)))


@dataclass
class Findings:
    """Problems as (field path, message): errors refuse the scenario, warnings are printed."""

    errors: list[tuple[Loc, str]] = field(default_factory=list)
    warnings: list[tuple[Loc, str]] = field(default_factory=list)


def check(scenario: Scenario, vehicle: VehicleParams, plant_vehicle: VehicleParams | None = None) -> Findings:
    """Every rule of the module docstring, for the scenario with its vehicles resolved."""
    out = Findings()
    flown = _flown(scenario, vehicle, plant_vehicle)
    expected_crash = scenario.gates_for().gates.crash == "expected"
    refuse = out.warnings if expected_crash else out.errors
    why_not = " (gates.crash: expected: flown anyway)" if expected_crash else ""
    out.errors += _air_speeds(scenario)

    ref = reference_samples(scenario.trajectory, scenario.duration_s)
    wind = steady_wind_w_mps(list(scenario.disturbances))
    need = thrust_need(flown, ref, wind)
    motors = f"{need.available_n:.1f} N, the 4 motors of {_named(scenario, flown)} at full command"
    in_wind = f", in the steady wind of {np.linalg.norm(wind):.1f} m/s" if wind.any() else ""
    if need.weight_n > need.available_n:
        refuse.append(
            (_vehicle_loc(scenario, vehicle, plant_vehicle),
             f"the plant's vehicle cannot lift itself: its weight {need.weight_n:.2f} N ({flown.mass_kg:.3f} kg) "
             f"is more than {motors}; check mass_kg, motor_thrust_max_n and thrust_map"
             f"{why_not} (got {need.weight_n / need.available_n:.0%} of the motors to hover)")
        )  # fmt: skip
    elif need.needed_n > need.available_n:
        refuse.append(
            (("trajectory",),
             f"asks for a peak thrust of {need.needed_n:.1f} N at t = {need.needed_at_s:.2f} s{in_wind}, more than "
             f"{motors}: the flight cannot follow it; slow it down (a longer period_s) or make it smaller"
             f"{why_not} (got {need.fraction:.0%} of the motors)")
        )  # fmt: skip
    elif need.fraction > THRUST_MARGIN:
        out.warnings.append(
            (("trajectory",),
             f"asks for a peak thrust of {need.needed_n:.1f} N at t = {need.needed_at_s:.2f} s{in_wind}, "
             f"{need.fraction:.0%} of {motors}: above the {THRUST_MARGIN:.0%} margin little is left to correct "
             "errors (sampi preflight fails it)")
        )  # fmt: skip
    limit = scenario.limits.max_tilt_rad
    if need.weight_n <= need.available_n and need.tilt_rad > limit:
        refuse.append(
            (("trajectory",),
             f"its reference tilts the vehicle {need.tilt_rad:.2f} rad ({math.degrees(need.tilt_rad):.0f} deg) at "
             f"t = {need.tilt_at_s:.2f} s{in_wind}, beyond limits.max_tilt_rad {limit:g}: the flight would end as a "
             f"tilt crash; slow the trajectory down or raise limits.max_tilt_rad{why_not} (got {need.tilt_rad:.3f})")
        )  # fmt: skip
    k = int(ref.pos_w_m[:, 2].argmin())
    z_min = float(ref.pos_w_m[k, 2])
    floor = scenario.limits.floor_m
    if floor >= z_min:
        refuse.append(
            (("limits", "floor_m"),
             f"at or above the reference's lowest point (z {z_min:g} m at t = {float(ref.t_s[k]):.2f} s): the flight "
             f"would end on the floor at once; put the floor below the trajectory{why_not} (got {floor!r})")
        )  # fmt: skip
    found = _constraints(scenario, ref)
    out.errors += found.errors
    out.warnings += found.warnings
    return out


def _constraints(scenario: Scenario, ref: RefWindow) -> Findings:
    """The constraints the reference itself breaks (errors) or comes within margin_m of (warnings)."""
    out = Findings()
    c = scenario.constraints
    m = c.margin_m
    if c.floor_m is not None:
        k = int(ref.pos_w_m[:, 2].argmin())
        z_min, t = float(ref.pos_w_m[k, 2]), float(ref.t_s[k])
        if z_min <= c.floor_m:
            out.errors.append(
                (("constraints", "floor_m"),
                 f"at or above the reference's lowest point (z {z_min:g} m at t = {t:.2f} s): every flight would break "
                 f"the constraint it was asked to keep; put the floor below the trajectory (got {c.floor_m!r})")
            )  # fmt: skip
        elif z_min < c.floor_m + m - EDGE_TOL_M:
            out.warnings.append(
                (("constraints", "floor_m"),
                 f"within margin_m ({m:g} m) of the reference's lowest point (z {z_min:g} m at t = {t:.2f} s): the "
                 f"barrier there pushes the vehicle above the reference (got {c.floor_m!r})")
            )  # fmt: skip
    if c.box_m is not None:
        lo, hi = np.asarray(c.box_m[0]), np.asarray(c.box_m[1])
        p = ref.pos_w_m
        outside = np.maximum(lo - p, p - hi).max(axis=1)  # > 0 outside, 0 on a face, < -m well inside
        k = int(outside.argmax())
        point = ", ".join(f"{round(float(v), 4):g}" for v in p[k])
        box = "[" + ", ".join("[" + ", ".join(f"{v:g}" for v in corner) + "]" for corner in c.box_m) + "]"
        if outside[k] >= 0:
            out.errors.append(
                (("constraints", "box_m"),
                 f"the reference leaves the box (at [{point}] m, t = {float(ref.t_s[k]):.2f} s): every flight would "
                 f"break the constraint it was asked to keep; make the box hold the trajectory (got {box})")
            )  # fmt: skip
        elif outside[k] > -m + EDGE_TOL_M:
            out.warnings.append(
                (("constraints", "box_m"),
                 f"the reference comes within margin_m ({m:g} m) of a face (at [{point}] m, t = "
                 f"{float(ref.t_s[k]):.2f} s): the barrier there pushes the vehicle off the reference (got {box})")
            )  # fmt: skip
    return out


def _flown(scenario: Scenario, vehicle: VehicleParams, plant_vehicle: VehicleParams | None) -> VehicleParams:
    """The vehicle the plant flies: its own, else the scenario's, with the mismatch applied."""
    return plant_params(plant_vehicle or vehicle, _mismatch(scenario))


def _named(scenario: Scenario, flown: VehicleParams) -> str:
    m = _mismatch(scenario)
    if m == Mismatch():
        return flown.name
    scaled = ", ".join(f"{k} x{v:g}" for k, v in m.model_dump().items() if v != 1.0)
    return f"{flown.name} with plant.mismatch ({scaled})"


def _mismatch(scenario: Scenario) -> Mismatch:
    m = getattr(scenario.plant, "mismatch", None)
    return m if isinstance(m, Mismatch) else Mismatch()


def _vehicle_loc(scenario: Scenario, vehicle: VehicleParams, plant_vehicle: VehicleParams | None) -> Loc:
    """Where an under-powered plant vehicle comes from: the mismatch, the plant's file, the scenario's."""
    base = plant_vehicle or vehicle
    if _mismatch(scenario) != Mismatch() and base.hover_thrust_n <= 4 * float(base.thrust_from_command(1.0)):
        return ("plant", "mismatch")
    return ("plant", "vehicle") if plant_vehicle is not None else ("vehicle",)


def _air_speeds(scenario: Scenario) -> list[tuple[Loc, str]]:
    """Every air speed the scenario states above WIND_MAX_MPS, at its field."""
    found: list[tuple[Loc, float]] = []
    for i, d in enumerate(scenario.disturbances):
        speeds = getattr(d, "air_speeds_mps", None)  # (a disturbance of another package may state none)
        found += [(("disturbances", i, *f), v) for f, v in (speeds() if speeds else {}).items()]
    found += [(("plant", *f), v) for f, v in scenario.plant.air_speeds_mps().items()]
    return [
        (loc, f"an air speed of {v:.1f} m/s is above the {WIND_MAX_MPS:g} m/s a scenario may state: {WIND_WHY}, "
              f"and beyond it a result would extrapolate them (got {v:g} m/s)")
        for loc, v in found
        if v > WIND_MAX_MPS
    ]  # fmt: skip
