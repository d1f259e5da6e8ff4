"""`sampi bench plants`: the wall time of one plant step (timings live here, never in tests).

What is timed: `plant.step(1 ms, command, effect)` as the runner calls it, the rate loop and
mixer included, for every registered plant in its default configuration, from a hover at 1 m
in a 3 m/s wind, under a CTBR command whose body rates and thrust move (a slow sine), after a
warm-up. For reference, RotorPy's own `Multirotor.step` (scipy's solve_ivp, RK45) with the same
parameters is timed too: the integrator the rotorpy plant replaces with RK4.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from harness.core import CTBR, Effect, hover_state
from harness.plants import PLANTS, PlantBuildError, make_plant
from harness.scenario_io import load_vehicle


@dataclass(frozen=True)
class PlantTiming:
    plant: str
    steps: int
    median_ms: float
    p99_ms: float
    max_ms: float
    mean_ms: float
    note: str = ""


def _stats(name: str, times_s: list[float], note: str = "") -> PlantTiming:
    t = np.asarray(times_s) * 1e3
    return PlantTiming(name, len(t), float(np.median(t)), float(np.percentile(t, 99)), float(t.max()), float(t.mean()),
                       note)  # fmt: skip


def _command(k: int, hover_n: float) -> CTBR:
    s = math.sin(2 * math.pi * k / 500.0)
    return CTBR(hover_n * (1.0 + 0.05 * s), np.array([0.3 * s, -0.2 * s, 0.1 * s]))


def bench_plants(names: tuple[str, ...], steps: int = 3000, warmup: int = 300) -> list[PlantTiming]:
    """Median, p99, max and mean of `steps` plant steps for each plant (after `warmup`)."""
    params = load_vehicle("table1")
    effect = Effect(air_vel_w_mps=np.array([3.0, 0.0, 0.0]))
    rows: list[PlantTiming] = []
    for name in names:
        try:
            plant = make_plant(PLANTS[name].config.model_validate({"type": name}), params)  # type: ignore[arg-type]
        except PlantBuildError as e:
            rows.append(PlantTiming(name, 0, math.nan, math.nan, math.nan, math.nan, f"not built: {e}"))
            continue
        note = "" if name != "px4_like" else f"step: {plant.info()['step']}"
        rows.append(_stats(name, _step_times(plant, params.hover_thrust_n, effect, steps, warmup), note))
        if name == "px4_like":  # its Python path, for reference (the C step's states bit for bit)
            py = make_plant(PLANTS[name].config.model_validate({"type": name, "compiled": False}), params)  # type: ignore[arg-type]
            times = _step_times(py, params.hover_thrust_n, effect, steps, warmup)
            rows.append(_stats("px4_like (compiled: false)", times, "the Python path, for reference"))
        if name == "rotorpy":
            rows.append(_rotorpy_solve_ivp(plant, max(steps // 10, 100)))
    return rows


def _step_times(plant: Any, hover_n: float, effect: Effect, steps: int, warmup: int) -> list[float]:
    plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
    times = []
    for k in range(warmup + steps):
        cmd = _command(k, hover_n)
        t0 = time.perf_counter()
        plant.step(1e-3, cmd, effect)
        if k >= warmup:
            times.append(time.perf_counter() - t0)
    return times


def _rotorpy_solve_ivp(plant: Any, steps: int) -> PlantTiming:
    """RotorPy's own step (solve_ivp, RK45) of the same vehicle at rotor speeds near hover."""
    v = plant.vehicle
    state = {"x": np.array([0.0, 0.0, 1.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
             "wind": np.array([3.0, 0.0, 0.0]), "rotor_speeds": np.full(4, plant.w_hover)}  # fmt: skip
    times = []
    for k in range(steps + 20):
        w = plant.w_hover * (1.0 + 0.02 * math.sin(2 * math.pi * k / 500.0)) * np.ones(4)
        t0 = time.perf_counter()
        state = v.step(state, {"cmd_motor_speeds": w}, 1e-3)
        if k >= 20:
            times.append(time.perf_counter() - t0)
    return _stats("rotorpy: its own solve_ivp step", times, "RotorPy's Multirotor.step, for reference")


def as_dicts(rows: list[PlantTiming]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


@dataclass(frozen=True)
class PlantDifference:
    plant: str
    aero: str
    drag_x_n: float  # the horizontal force of a 3 m/s wind on the level vehicle at hover thrust, N
    lift_z_n: float  # its vertical force beyond the hover thrust's (translational lift, inflow), N
    hover_rotor_speed_radps: float | None  # rotorpy: mean rotor speed holding a hover in the wind
    roll_t90_s: float  # a 2 rad/s roll-rate step: time to 90 %
    roll_overshoot: float  # and the overshoot, fraction


CONFIGS: tuple[tuple[str, dict[str, object]], ...] = (
    ("px4_like", {}), ("rotorpy", {"aero": "rotor_drag"}), ("rotorpy", {"aero": "full"}), ("jsbsim", {}),
)  # fmt: skip


def plant_differences() -> list[PlantDifference]:
    """What each plant makes of the same air and the same command (measured, not modelled): the
    force of a 3 m/s wind, RotorPy's rotor speed holding a hover in it (px4_pid, 4 s), and a
    2 rad/s roll-rate step from hover through the rate loop."""
    import tempfile
    from pathlib import Path

    import yaml

    from harness.runner import run_scenario
    from harness.scenario_io import load_scenario

    params = load_vehicle("table1")
    rows = []
    for name, cfg in CONFIGS:
        entry = PLANTS[name]
        try:
            plant = make_plant(entry.config.model_validate({"type": name, **cfg}), params)  # type: ignore[arg-type]
        except PlantBuildError:
            continue
        plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
        wind = Effect(air_vel_w_mps=np.array([3.0, 0.0, 0.0]))
        vel = []
        for _ in range(6):  # the last difference: past JSBSim's one-step delay and its integrator start
            plant.step(1e-3, CTBR(params.hover_thrust_n, np.zeros(3)), wind)
            vel.append(plant.state[3:6])
        force = params.mass_kg * (vel[-1] - vel[-2]) / 1e-3
        plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
        rates = []
        for _ in range(400):
            plant.step(1e-3, CTBR(params.hover_thrust_n, np.array([2.0, 0.0, 0.0])), Effect())
            rates.append(plant.state[10])
        r = np.asarray(rates)
        t90 = float(np.argmax(r > 1.8) + 1) * 1e-3
        hover_w = None
        if name == "rotorpy":
            scn = {"name": "hover_wind", "duration_s": 4.0, "plant": {"type": name, **cfg},
                   "trajectory": {"type": "hover", "altitude_m": 1.0}, "controller": {"type": "px4_pid"},
                   "disturbances": [{"type": "wind", "vel_w_mps": [3.0, 0.0, 0.0]}]}  # fmt: skip
            with tempfile.TemporaryDirectory() as tmp:
                f = Path(tmp) / "hover_wind.yaml"
                f.write_text(yaml.safe_dump(scn))
                log = run_scenario(load_scenario(f))
            k_eta = float(getattr(plant, "k_eta"))  # noqa: B009 - the rotorpy plant's attribute
            last = log.motor_thrusts_n[log.t_s >= 3.0]
            hover_w = float(np.sqrt(last / k_eta).mean())
        rows.append(PlantDifference(name, str(cfg.get("aero", "-")), float(force[0]),
                                    float(force[2]), hover_w, t90, float(r.max() / 2.0 - 1.0)))  # fmt: skip
    return rows
