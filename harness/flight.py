"""The one place a flight is built: scenario -> plant, controller, disturbances, trajectory.

The CLI, the runner's callers, suites and benches all go through `build()`; nothing else
constructs these parts for a run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from controller.delay import DelayCompensated
from controller.registry import BuildContext, ControllerBuildError, build_controller
from harness.core import Controller, Plant, RateGains, RateLoop, Trajectory, lowpass_alpha
from harness.disturbances import Combined, make_disturbances
from harness.plants import PlantBuildError, make_plant, model_differences, plant_params
from harness.rig import IdealRig, Rig, RigConfig, SimRig, build_rig
from harness.scenario import Scenario
from harness.scenario_io import LoadedScenario, ScenarioError, load_rig
from harness.trajectories import make_trajectory


class FlightBuildError(Exception):
    """A part of the flight cannot be built here (a missing extra, an unavailable device)."""


@dataclass
class Flight:
    scenario: Scenario
    plant: Plant
    controller: Controller
    disturbances: Combined
    trajectory: Trajectory
    plant_info: dict[str, object] = field(default_factory=dict)
    rig: Rig = field(default_factory=IdealRig)

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.scenario.rates.control_hz


def build(
    loaded: LoadedScenario, device: str = "cpu", controller: Controller | None = None, plant: Plant | None = None,
    rig: Rig | None = None,
) -> Flight:
    """Build every part of the flight. `controller` / `plant` / `rig` replace the scenario's (tests,
    benches and the MAVLink backend pass their own). Raises FlightBuildError."""
    scn = loaded.scenario
    model = loaded.vehicle
    base = loaded.plant_vehicle or model
    pcfg = scn.plant
    p_params = plant_params(base, pcfg.mismatch)  # type: ignore[attr-defined]
    try:
        plant = plant or make_plant(pcfg, p_params)  # type: ignore[arg-type]
        ctx = BuildContext(
            params=model, control_dt_s=1.0 / scn.rates.control_hz, device=device, seed=scn.seed,
            constraints=scn.constraints,
        )  # fmt: skip
        ctrl = controller or build_controller(scn.controller, ctx)
    except (ControllerBuildError, PlantBuildError) as e:
        raise FlightBuildError(str(e)) from None
    if rig is None:
        try:
            cfg = scn.rig if isinstance(scn.rig, RigConfig) else load_rig(scn.rig)
        except ScenarioError as e:
            raise FlightBuildError(str(e)) from None
        gains = getattr(pcfg, "rate_gains", None) or RateGains()
        rig = build_rig(cfg, p_params, gains, 1.0 / scn.rates.plant_hz, 1.0 / scn.rates.control_hz, scn.seed)
        if isinstance(rig, SimRig) and cfg.compensates():  # the controller decides on the state it will meet
            state_s, command_s = cfg.nominal_delay_s
            rate_gain = getattr(scn.controller, "rate_gain", RateLoop().rate_gain)
            alpha = lowpass_alpha(1.0 / scn.rates.control_hz, cfg.command.rate_lowpass_hz)
            ctrl = DelayCompensated(ctrl, model, state_s, command_s, rate_gain, alpha)
    info: dict[str, object] = {**plant.info(), "vehicle": p_params.name}
    info["model_vehicle"] = model.name
    info["model_differences"] = model_differences(model, p_params)
    return Flight(
        scenario=scn,
        plant=plant,
        controller=ctrl,
        disturbances=make_disturbances(list(scn.disturbances), p_params, scn.seed),
        trajectory=make_trajectory(scn.trajectory),
        plant_info=info,
        rig=rig,
    )
