"""Flights through the rig: what it does to the controllers, and what compensation gives back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from harness.metrics import compute_metrics
from harness.rig import RigConfig
from harness.runner import run_scenario
from harness.scenario_io import apply_overrides, load_rig, load_scenario

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def with_rig(name: str, rig: dict[str, Any] | str, duration_s: float, **kw: Any) -> Any:
    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / f"{name}.yaml"), duration_s=duration_s, **kw)
    cfg = load_rig(rig) if isinstance(rig, str) else RigConfig.model_validate(rig)
    return loaded.model_copy(update={"scenario": loaded.scenario.model_copy(update={"rig": cfg})})


def test_the_paper_rig_costs_a_delay_sensitive_controller_what_the_issue_measured() -> None:
    """Not a tuning target: the paper rig must hurt sa_mppi without compensation (it read the delay
    as a disturbance), else the rig is not in the loop. MAE > 5x the ideal rig's."""
    ideal = compute_metrics(run_scenario(with_rig("circle_nominal", "ideal", 3.0, controller="sa_mppi"))).mae_m
    off = {**load_rig("paper").model_dump(), "compensation": False}
    late = compute_metrics(run_scenario(with_rig("circle_nominal", off, 3.0, controller="sa_mppi"))).mae_m
    assert late > 5 * ideal, (ideal, late)
