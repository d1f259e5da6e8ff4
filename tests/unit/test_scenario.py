from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.scenario_io import ScenarioError, apply_overrides, load_scenario

BAD = Path(__file__).resolve().parents[2] / "fixtures" / "scenarios" / "bad"

# file -> (line, field, words of the reason)
EXPECTED = {
    "syntax.yaml": (4, "YAML syntax error", ""),
    "unknown_key.yaml": (6, "trajectory.speed", "unknown field"),
    "wrong_type.yaml": (2, "duration_s", "valid number"),
    "negative_duration.yaml": (2, "duration_s", "greater than 0"),
    "unknown_trajectory.yaml": (3, "trajectory", "'spiral' is not known"),
    "unknown_controller.yaml": (4, "controller", "'magic' is not known"),
    "bad_disturbance.yaml": (9, "disturbances[1].outlet_speed_mps", "greater than or equal to 0"),
    "unknown_vehicle.yaml": (3, "vehicle", "no vehicle file"),
}


def test_every_shipped_scenario_validates(root: Path) -> None:
    files = sorted((root / "scenarios").glob("*.yaml"))
    assert files
    for f in files:
        loaded = load_scenario(f)
        assert loaded.scenario.name
        assert loaded.vehicle.mass_kg > 0


def test_every_bad_fixture_is_covered() -> None:
    assert {p.name for p in BAD.glob("*.yaml")} == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_input_names_file_line_and_field(name: str) -> None:
    line, field, words = EXPECTED[name]
    with pytest.raises(ScenarioError) as info:
        load_scenario(BAD / name)
    msg = info.value.messages[0]
    assert msg.startswith(f"{BAD / name}:{line}: {field}"), msg
    assert words in msg


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_a_list_is_not_a_scenario(tmp_path: Path) -> None:
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match=":1: the file must hold a mapping"):
        load_scenario(f)


@settings(max_examples=40, deadline=None)
@given(duration=st.floats(allow_nan=False, allow_infinity=False), pad=st.integers(0, 5))
def test_duration_is_checked_and_located(tmp_path_factory: pytest.TempPathFactory, duration: float, pad: int) -> None:
    f = tmp_path_factory.mktemp("s") / "s.yaml"
    f.write_text("name: prop\n" + "# comment\n" * pad + f"duration_s: {duration!r}\ntrajectory: {{type: hover}}\n")
    if 0 < duration <= 3600 and round(duration * 100) >= 1:  # at least one 10 ms control tick
        assert load_scenario(f).scenario.duration_s == duration
    else:
        with pytest.raises(ScenarioError) as info:
            load_scenario(f)
        assert info.value.messages[0].startswith(f"{f}:{2 + pad}: duration_s:")


def test_overrides_are_validated(root: Path) -> None:
    loaded = load_scenario(root / "scenarios" / "hover.yaml")
    new, applied = apply_overrides(loaded, seed=9, duration_s=0.5)
    assert (new.scenario.seed, new.scenario.duration_s) == (9, 0.5)
    assert [(o["flag"], o["was"], o["now"]) for o in applied] == [("--seed", 1, 9), ("--duration", 5.0, 0.5)]
    with pytest.raises(ScenarioError, match="--controller"):
        apply_overrides(loaded, controller="nope")
    with pytest.raises(ScenarioError, match="--duration"):
        apply_overrides(loaded, duration_s=-1)


def test_rates_must_divide(tmp_path: Path) -> None:
    f = tmp_path / "r.yaml"
    f.write_text("name: r\nduration_s: 1\ntrajectory: {type: hover}\nrates: {plant_hz: 1000, control_hz: 300}\n")
    with pytest.raises(ScenarioError, match=r":4: rates: .*multiple"):
        load_scenario(f)


@pytest.mark.parametrize(
    ("value", "words"), [("1.0", "less than 1"), ("0", "greater than 0"), ("-0.2", "greater than 0")]
)
def test_scale_quantile_out_of_range_is_located(tmp_path: Path, value: str, words: str) -> None:
    f = tmp_path / "q.yaml"
    f.write_text(
        "name: q\nduration_s: 1\ntrajectory: {type: hover}\ncontroller:\n  type: sa_mppi\n  cost_scale: robust\n"
        f"  scale_quantile: {value}\n"
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    msg = info.value.messages[0]
    assert msg.startswith(f"{f}:7: controller.scale_quantile:") and words in msg, msg
    f.write_text(f.read_text().replace(f"scale_quantile: {value}", "scale_quantile: 0.25"))
    ctl = load_scenario(f).scenario.controller
    assert (ctl.cost_scale, ctl.scale_quantile) == ("robust", 0.25)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("line", "field", "words"),
    [
        ("thrust_gain_std: -0.05", "controller.thrust_gain_std", "greater than or equal to 0"),
        ("mass_std: 0.5", "controller.mass_std", "less than or equal to 0.25"),
        ("rate_w_std_radps: [0.08, -0.1, 0.0]", "controller.rate_w_std_radps[1]", "greater than or equal to 0"),
        ("delay_std_s: 0.2", "controller.delay_std_s", "less than or equal to 0.1"),
        ("uncertainty_process: drift", "controller.uncertainty_process", "'held' or 'walk'"),
    ],
)
def test_the_rollouts_model_uncertainty_is_validated_and_located(
    tmp_path: Path, line: str, field: str, words: str
) -> None:
    """The MPPI family's model-uncertainty fields (controller.mppi): a refused value is the
    scenario's located one-line error naming the field; good values load."""
    head = "name: u\nduration_s: 1\ntrajectory: {type: hover}\ncontroller:\n  type: sa_mppi\n  guidance: off\n"
    good = tmp_path / "good.yaml"
    good.write_text(f"{head}  thrust_gain_std: 0.05\n  rate_w_std_radps: [0.08, 0.08, 0.08]\n"
                    "  uncertainty_process: walk\n")  # fmt: skip
    cfg = load_scenario(good).scenario.controller
    assert (cfg.thrust_gain_std, cfg.rate_w_std_radps, cfg.uncertainty_process) == (0.05, (0.08, 0.08, 0.08), "walk")  # type: ignore[union-attr]
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"{head}  {line}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    msg = info.value.messages[0]
    assert msg.startswith(f"{bad}:7: {field}: "), msg
    assert words in msg
