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
