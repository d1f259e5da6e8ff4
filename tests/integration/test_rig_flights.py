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
    as a disturbance), else the rig is not in the loop. MAE > 2.5x the ideal rig's (3.4x measured, 3 s)."""
    ideal = compute_metrics(run_scenario(with_rig("circle_nominal", "ideal", 3.0, controller="sa_mppi"))).mae_m
    off = {**load_rig("paper").model_dump(), "compensation": False}
    late = compute_metrics(run_scenario(with_rig("circle_nominal", off, 3.0, controller="sa_mppi"))).mae_m
    assert late > 2.5 * ideal, (ideal, late)


def _model_plant(loaded: Any) -> Any:
    from harness.plants.model import ModelPlantConfig

    return loaded.model_copy(update={"scenario": loaded.scenario.model_copy(update={"plant": ModelPlantConfig()})})


def test_a_30_ms_delay_compensated_through_the_model_flies_as_the_undelayed() -> None:
    """On the plant that equals the model (the `model` plant), sa_mppi behind a 30 ms state delay,
    its state predicted forward with the commands in flight: MAE within 1.5x of no delay's
    (measured 1.03x: 0.0072 against 0.0070 m, circle_nominal 7 s); without the compensation 4.9x."""
    late = {"name": "late", "state": {"latency_s": 0.03}}
    ideal = compute_metrics(run_scenario(_model_plant(with_rig("circle_nominal", "ideal", 4.0, controller="sa_mppi"))))
    comp = run_scenario(_model_plant(with_rig("circle_nominal", late, 4.0, controller="sa_mppi")))
    off = run_scenario(_model_plant(with_rig("circle_nominal", {**late, "compensation": False}, 4.0,
                                             controller="sa_mppi")))  # fmt: skip
    assert "delay_compensation" in comp.controller_info and "delay_compensation" not in off.controller_info
    assert comp.controller_info["delay_compensation"] == {"state_delay_s": 0.03, "command_delay_s": 0.0}
    m_comp, m_off = compute_metrics(comp).mae_m, compute_metrics(off).mae_m
    assert m_comp <= 1.5 * ideal.mae_m, (ideal.mae_m, m_comp)
    assert m_off > 2.0 * ideal.mae_m, (ideal.mae_m, m_off)  # the test would see a compensation that does nothing


@pytest.mark.parametrize("rig", ["paper", "20+10 ms and noise"])
def test_sa_mppi_flies_the_nominal_circle_within_3_cm_behind_a_real_rig(rig: str) -> None:
    """Issue 24's target, one seed (101, 7 s): the paper rig (measured 0.0100 m, 0.195 m without
    compensation) and the issue's 20 + 10 ms with estimator-like noise (0.0132 m)."""
    cfg: Any = rig if rig == "paper" else {
        "name": "late_noisy", "command": {"latency_s": 0.01},
        "state": {"latency_s": 0.02, "noise": {"pos_m": 0.001, "vel_mps": 0.02, "att_rad": 0.0026, "rate_radps": 0.02}},
    }  # fmt: skip
    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "paper" / "circle_nominal.yaml"), duration_s=7.0,
                                seed=101, controller="sa_mppi")  # fmt: skip
    loaded = loaded.model_copy(update={"scenario": loaded.scenario.model_copy(
        update={"rig": load_rig(cfg) if isinstance(cfg, str) else RigConfig.model_validate(cfg)})})  # fmt: skip
    log = run_scenario(loaded)
    assert log.exit_status.completed and compute_metrics(log).mae_m <= 0.03


def test_the_twin_flight_fails_a_controller_that_would_not_survive_the_vehicles_loop() -> None:
    """Pre-flight's twin flight: the scenario behind the measured loop, compensated as the flight
    over MAVLink then is. A link of 10 Hz states on an 8 ms grid, 200 ms each way, fails
    circle_nominal's gates; a fast one passes; the rig it flew says what was measured."""
    import harness.preflight.checks as ck
    from harness.preflight.limits import PreflightLimits
    from harness.preflight.measure import twin_flight

    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "circle_nominal.yaml"), duration_s=3.0)

    def link(rtt_ms: float, rate_hz: float) -> ck.LinkData:
        n = int(rate_hz) + 1
        return ck.LinkData(connect="x", autopilot=12, vehicle_type=2, system_id=1, armed=False, mode="HOLD",
                           heartbeat_walls=[0.0, 1.0], end_wall=1.0, rtt_timesync_ms=[rtt_ms] * 5,
                           state_walls=[k / rate_hz for k in range(n)],
                           state_times_us=[8000 * round(k * 1e6 / rate_hz / 8000) for k in range(n)],
                           rate_window=(0.0, 1.0))  # fmt: skip

    for rtt, rate, want in ((400.0, 10.0, "fail"), (2.0, 125.0, "pass")):
        loc = ck.LocalData(scenario="circle_nominal", step_ms={"median": 0.5, "p99": 1.0, "max": 1.0, "steps": 300})
        twin_flight(loaded, link(rtt, rate), loc)
        c = ck.twin_flight(loc, PreflightLimits())
        assert c.status == want, c.value
        assert loc.twin is not None and loc.twin["rig"]["state"]["latency_s"] == pytest.approx(rtt / 2e3)
        assert loc.twin["rig"]["state"]["grid_s"] == 0.008 and loc.twin["rig"]["command"]["compute_s"] == 0.0005
        assert loc.twin["rig"]["compensation"] is None  # as the scenario's rig says: on (the flight's too)
