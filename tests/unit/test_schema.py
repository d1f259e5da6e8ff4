"""`sampi schema`: the JSON Schema of a scenario file takes every shipped scenario and refuses
what `sampi validate` refuses for its shape (an unknown field or type, a wrong type, a bound)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from controller.registry import CONTROLLERS
from harness.catalog import scenario_schema
from harness.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
SHAPE_ERRORS = ("unknown_key", "wrong_type", "negative_duration", "unknown_trajectory", "unknown_controller",
                "bad_disturbance")  # fmt: skip (the rest are a YAML syntax error and a missing vehicle file)


def test_the_schema_is_json_with_every_field_and_every_registered_type() -> None:
    schema = json.loads(json.dumps(scenario_schema()))
    assert set(schema["properties"]) == set(Scenario.model_fields)
    text = json.dumps(schema)
    assert all(f'"const": "{name}"' in text for name in CONTROLLERS.names())
    assert schema["additionalProperties"] is False


def test_shipped_scenarios_validate_and_bad_shapes_do_not() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    check = jsonschema.Draft202012Validator(scenario_schema())
    shipped = sorted((ROOT / "scenarios").rglob("*.yaml")) + sorted((ROOT / "fixtures" / "scenarios").glob("*.yaml"))
    assert len(shipped) > 10
    for f in shipped:
        errors = [e.message for e in check.iter_errors(yaml.safe_load(f.read_text()))]
        assert errors == [], (f, errors)
    for name in SHAPE_ERRORS:
        data = yaml.safe_load((ROOT / "fixtures" / "scenarios" / "bad" / f"{name}.yaml").read_text())
        assert not check.is_valid(data), name
    per_controller = {"name": "g", "duration_s": 1, "trajectory": {"type": "hover"},
                      "gates": {"default": {"mae_m_max": 0.01}, "sa_mppi": {"mae_m_max": 0.02}}}  # fmt: skip
    assert check.is_valid(per_controller)
    assert not check.is_valid({**per_controller, "gates": {"default": {"mae_m_max": -1}}})
