from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.core import CTBR, Array, Command, ExitStatus, RefWindow, hover_state
from harness.runner import check_crash, run_scenario
from harness.scenario import Limits
from harness.scenario_io import apply_overrides, load_scenario


def test_check_crash_reasons() -> None:
    lim = Limits(floor_m=0.0, max_error_m=2.0)
    ok = hover_state(np.array([0.0, 0.0, 1.0]))
    assert check_crash(ok, np.array([0.0, 0.0, 1.0]), lim) is None
    low = hover_state(np.array([0.0, 0.0, -0.01]))
    assert check_crash(low, np.zeros(3), lim) is ExitStatus.GROUND
    far = hover_state(np.array([3.0, 0.0, 1.0]))
    assert check_crash(far, np.array([0.0, 0.0, 1.0]), lim) is ExitStatus.FLY_AWAY
    flipped = ok.copy()
    flipped[6:10] = [np.cos(np.deg2rad(50)), np.sin(np.deg2rad(50)), 0, 0]  # 100 degrees of roll
    assert check_crash(flipped, np.array([0.0, 0.0, 1.0]), lim) is ExitStatus.TILT
    bad = ok.copy()
    bad[3] = np.nan
    assert check_crash(bad, np.zeros(3), lim) is ExitStatus.DIVERGED
    assert ExitStatus.TILT.crashed and not ExitStatus.INTERRUPTED.crashed
    at_floor = hover_state(np.array([0.0, 0.0, 0.0]))  # held there by a ground (sim-vehicle's, a real one)
    assert check_crash(at_floor, np.array([0.0, 0.0, 1.0]), lim) is ExitStatus.GROUND
    assert ExitStatus.GROUNDED.crashed and not ExitStatus.NO_START.completed and ExitStatus.NO_START.stopped


class _Resting:
    """A vehicle that sits 1 cm above the floor whatever it is commanded (a ground holding it, a
    mocap or an estimate reading a little above the floor)."""

    name = "resting"
    motor_thrusts_n = np.zeros(4)

    def __init__(self, z_m: float) -> None:
        self.state = hover_state(np.array([0.0, 0.0, z_m]))

    def reset(self, state: Array, motor_thrusts_n: Array | None = None) -> None:
        pass

    def step(self, dt_s: float, command: Command, effect: object) -> None:
        pass

    def info(self) -> dict[str, object]:
        return {}


def test_a_vehicle_resting_on_the_floor_under_an_airborne_reference_is_grounded(root: Path) -> None:
    """Never 'completed': 0.2 s on the floor while the reference is at 1 m ends the flight as
    GROUNDED; the same vehicle under a reference on the floor flies its whole duration."""
    loaded = apply_overrides(load_scenario(root / "scenarios" / "hover.yaml"), duration_s=2.0)[0]
    log = run_scenario(loaded, plant=_Resting(0.01))  # type: ignore[arg-type]
    assert log.exit_status is ExitStatus.GROUNDED
    assert log.exit_t_s == pytest.approx(0.19, abs=1e-9)  # the 20th tick on the floor ends it
    low = loaded.model_copy(update={"scenario": loaded.scenario.model_copy(
        update={"trajectory": loaded.scenario.trajectory.model_copy(update={"altitude_m": 0.1})})})  # fmt: skip
    assert run_scenario(low, plant=_Resting(0.01)).exit_status is ExitStatus.COMPLETED  # type: ignore[arg-type]


def test_same_seed_same_flight_other_seed_other_flight(root: Path) -> None:
    loaded = load_scenario(root / "scenarios" / "hover.yaml")
    short = apply_overrides(loaded, duration_s=0.5)[0]
    a, b = run_scenario(short), run_scenario(short)
    assert np.array_equal(a.state, b.state)
    other = apply_overrides(loaded, duration_s=0.5, seed=99)[0]
    assert not np.array_equal(a.state, run_scenario(other).state)
    assert len(a.t_s) == 50 and a.exit_status is ExitStatus.COMPLETED


def test_a_crash_ends_the_flight_with_its_reason(root: Path) -> None:
    log = run_scenario(load_scenario(root / "fixtures" / "scenarios" / "falls.yaml"))
    assert log.exit_status is ExitStatus.GROUND
    assert 0.5 < log.exit_t_s < 4.0
    assert len(log.t_s) == round(log.exit_t_s / log.control_dt_s)


class _InterruptAt:
    """A hovering controller whose operator presses Ctrl-C at t_s."""

    name = "interrupt"
    ref_steps = 0
    ref_dt_s = 0.01
    realtime = False

    def __init__(self, t_s: float, exc: type[BaseException]) -> None:
        self.t_s, self.exc = t_s, exc

    def reset(self, t_s: float, state: Array) -> None:
        pass

    def telemetry(self) -> dict[str, float]:
        return {"t_seen_s": 0.0}

    def info(self) -> dict[str, object]:
        return {}

    def close(self) -> None:
        pass

    def update(self, t_s: float, state: Array, ref: RefWindow) -> Command:
        if t_s >= self.t_s:
            raise self.exc("stop")
        return CTBR(7.57, np.zeros(3))


@pytest.mark.parametrize(
    ("exc", "status"), [(KeyboardInterrupt, ExitStatus.INTERRUPTED), (RuntimeError, ExitStatus.CONTROLLER_ERROR)]
)
def test_an_interrupted_flight_keeps_what_it_recorded(root: Path, exc: type[BaseException], status: ExitStatus) -> None:
    loaded = load_scenario(root / "scenarios" / "hover.yaml")
    log = run_scenario(loaded, controller=_InterruptAt(0.3, exc))
    assert log.exit_status is status
    assert len(log.t_s) == 30 and log.t_s[-1] == pytest.approx(0.29)
    assert log.telemetry["t_seen_s"].shape == (30,)
