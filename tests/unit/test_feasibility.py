"""Flights that cannot succeed are refused when the scenario loads (harness.feasibility through
harness.scenario_io), naming the field; a thrust above the margin is a warning; every shipped
scenario still loads without either."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from harness import feasibility
from harness.scenario_io import ScenarioError, apply_overrides, load_scenario, load_vehicle
from harness.trajectories import CircleConfig, HoverConfig

TABLE1_MOTORS_N = 32.0  # 4 x 8 N


def _load(tmp_path: Path, text: str, **files: str) -> tuple[list[str], tuple[str, ...]]:
    """(errors, warnings) of a scenario file written with `text` (and side files)."""
    for name, body in files.items():
        (tmp_path / name).write_text(body)
    f = tmp_path / "s.yaml"
    f.write_text(text)
    try:
        return [], load_scenario(f).warnings
    except ScenarioError as e:
        return e.messages, ()


def _circle(period_s: float, extra: str = "") -> str:
    return f"name: c\nduration_s: 4\ntrajectory: {{type: circle, radius_m: 1.0, period_s: {period_s}}}\n{extra}"


def test_the_thrust_arithmetic_on_a_circle(params: object) -> None:
    """m |a + g| with a = r w^2 on the circle (after the ramp), plus the drag of the speed r w."""
    v = load_vehicle("table1")
    ref = feasibility.reference_samples(CircleConfig(type="circle", radius_m=1.0, period_s=2.0), 4.0)
    need = feasibility.thrust_need(v, ref)
    w = 2 * math.pi / 2.0
    f = np.hypot(v.mass_kg * np.hypot(w * w, 9.81), 0.1 * w)  # centripetal and drag are at right angles
    assert need.needed_n == pytest.approx(f, rel=1e-3)
    assert need.available_n == TABLE1_MOTORS_N
    assert need.tilt_rad == pytest.approx(math.atan2(math.hypot(v.mass_kg * w * w, 0.1 * w), v.mass_kg * 9.81),
                                          rel=1e-3)  # fmt: skip


def test_a_steady_wind_adds_its_drag() -> None:
    v = load_vehicle("table1")
    ref = feasibility.reference_samples(HoverConfig(type="hover"), 1.0)
    still = feasibility.thrust_need(v, ref)
    windy = feasibility.thrust_need(v, ref, np.array([10.0, 0.0, 0.0]))
    assert still.needed_n == pytest.approx(v.mass_kg * 9.81)
    assert windy.needed_n == pytest.approx(math.hypot(v.mass_kg * 9.81, 0.1 * 10.0))
    assert windy.tilt_rad == pytest.approx(math.atan2(1.0, v.mass_kg * 9.81))


def test_a_trajectory_beyond_the_motors_is_refused(tmp_path: Path) -> None:
    errors, _ = _load(tmp_path, _circle(0.9))  # a = 48.7 m/s^2: 38.4 N of 32 N
    assert len(errors) == 1 and errors[0].startswith(f"{tmp_path / 's.yaml'}:3: trajectory: ")
    assert "38.4 N" in errors[0] and "32.0 N" in errors[0] and "(got 120% of the motors)" in errors[0]


def test_a_trajectory_above_the_margin_is_a_warning(tmp_path: Path) -> None:
    errors, warnings = _load(tmp_path, _circle(1.05))  # 28.7 N: 90 % of 32 N
    assert errors == [] and len(warnings) == 1
    assert warnings[0].startswith(f"{tmp_path / 's.yaml'}:3: trajectory: ") and "90%" in warnings[0]
    assert _load(tmp_path, _circle(1.3)) == ([], ())  # 62 %: nothing to say


def test_an_under_powered_vehicle_is_refused_at_the_field_that_makes_it(tmp_path: Path) -> None:
    hover = "name: h\nduration_s: 2\ntrajectory: {type: hover}\n"
    errors, _ = _load(tmp_path, hover + "vehicle: heavy.yaml\n", **{"heavy.yaml": "name: heavy\nmass_kg: 4.0\n"})
    assert len(errors) == 1 and ":4: vehicle: " in errors[0] and "cannot lift itself" in errors[0]
    errors, _ = _load(tmp_path, hover + "plant: {type: px4_like, vehicle: heavy.yaml}\n")
    assert len(errors) == 1 and ":4: plant.vehicle: " in errors[0]
    errors, _ = _load(tmp_path, hover + "plant: {type: px4_like, mismatch: {thrust: 0.2}}\n")
    assert len(errors) == 1 and ":4: plant.mismatch: " in errors[0] and "thrust x0.2" in errors[0]


def test_a_reference_tilt_beyond_the_limit_is_refused(tmp_path: Path) -> None:
    errors, _ = _load(tmp_path, _circle(3.0, "limits: {max_tilt_rad: 0.3}\n"))  # asks for 0.42 rad
    assert len(errors) == 1 and ":3: trajectory: " in errors[0] and "limits.max_tilt_rad 0.3" in errors[0]
    assert _load(tmp_path, _circle(3.0, "limits: {max_tilt_rad: 0.5}\n")) == ([], ())


@pytest.mark.parametrize(("floor", "refused"), [(1.5, True), (1.0, True), (0.9, False)])
def test_a_floor_at_or_above_the_reference_is_refused(tmp_path: Path, floor: float, refused: bool) -> None:
    errors, _ = _load(tmp_path, f"name: h\nduration_s: 2\ntrajectory: {{type: hover}}\nlimits: {{floor_m: {floor}}}\n")
    assert bool(errors) == refused
    if refused:
        assert len(errors) == 1 and ":4: limits.floor_m: " in errors[0] and f"(got {floor})" in errors[0]


@pytest.mark.parametrize(
    ("disturbance", "field"),
    [
        ("{type: wind, vel_w_mps: [30.0, 5.0, 0.0]}", "disturbances[1].vel_w_mps"),
        ("{type: fan_gust, pos_w_m: [0, 0, 1], dir_w: [1, 0, 0], outlet_speed_mps: 31}",
         "disturbances[1].outlet_speed_mps"),
        ("{type: dryden, mean_wind_w_mps: [0, 31, 0], severity: light}", "disturbances[1].mean_wind_w_mps"),
        ("{type: dryden, wind_speed_20ft_mps: 40}", "disturbances[1].wind_speed_20ft_mps"),
    ],
)  # fmt: skip
def test_an_air_speed_above_the_bound_is_refused_saying_why(tmp_path: Path, disturbance: str, field: str) -> None:
    text = ("name: w\nduration_s: 2\ntrajectory: {type: hover}\ndisturbances:\n  - {type: process_noise}\n"
            f"  - {disturbance}\n")  # fmt: skip
    errors, _ = _load(tmp_path, text)
    assert len(errors) == 1 and f":6: {field}: " in errors[0], errors
    assert "30 m/s" in errors[0] and "MIL-F-8785C" in errors[0]
    ok = text.replace("30.0, 5.0", "29.0, 5.0").replace("31", "29").replace("40", "29")
    assert _load(tmp_path, ok) == ([], ())


def test_a_plant_turbulence_above_the_bound_is_refused(tmp_path: Path) -> None:
    text = ("name: j\nduration_s: 2\ntrajectory: {type: hover}\n"
            "plant:\n  type: jsbsim\n  turbulence: {model: tustin, wind_speed_20ft_mps: 35}\n")  # fmt: skip
    errors, _ = _load(tmp_path, text)
    assert len(errors) == 1 and ":6: plant.turbulence.wind_speed_20ft_mps: " in errors[0], errors


def test_under_crash_expected_the_refusals_are_warnings(tmp_path: Path) -> None:
    errors, warnings = _load(tmp_path, _circle(0.9, "limits: {floor_m: 2.0}\ngates: {crash: expected}\n"))
    assert errors == [] and len(warnings) == 2 and all("crash: expected" in w for w in warnings)


def test_a_longer_duration_on_the_command_line_is_judged_again(tmp_path: Path) -> None:
    """In its first 0.3 s the ramp asks little; over 4 s the circle asks 120 %."""
    f = tmp_path / "short.yaml"
    f.write_text("name: s\nduration_s: 0.3\ntrajectory: {type: circle, radius_m: 1.0, period_s: 0.9}\n")
    loaded = load_scenario(f)
    with pytest.raises(ScenarioError) as e:
        apply_overrides(loaded, duration_s=4.0)
    assert e.value.messages[0].startswith("command line: --duration 4.0: trajectory: ")


def test_every_shipped_scenario_loads_with_nothing_to_say(root: Path) -> None:
    files = [*root.glob("scenarios/*.yaml"), *root.glob("scenarios/paper/*.yaml"),
             *root.glob("scenarios/paper/*/*.yaml"), *root.glob("fixtures/scenarios/*.yaml")]  # fmt: skip
    assert len(files) > 20
    for f in files:
        assert load_scenario(f).warnings == (), f
