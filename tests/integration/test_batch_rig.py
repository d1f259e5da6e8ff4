"""The batch (harness.batch) behind the shipped rigs against the single flight: a batch of one under
fixtures/rigs/paper.yaml and px4_sitl.yaml (the rig's parts, the inner loop and the delay
compensation batched; px4_pid on px4_like, Warp's CPU device) gives the single flight's MAE within
1 % or 0.2 mm, the state it saw and the rig's record; the rig's draws are the single flight's own
streams (drawn on the host at build), so the agreement is flight for flight, not statistical. The
ideal rig keeps the loop without a rig (no seen state, its record {"name": "ideal"}). (Beside
tests/integration/test_batch.py, which the branch this was written on did not have yet.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("warp")

from harness.batch import batch_key, fly_batch
from harness.core import ExitStatus
from harness.metrics import compute_metrics
from harness.runner import run_scenario
from harness.scenario_io import load_scenario

pytestmark = pytest.mark.integration


def _scenario(tmp: Path, name: str, **over: object) -> Path:
    data: dict[str, object] = {
        "name": name, "duration_s": 3.0, "seed": 5, "vehicle": "table1",
        "trajectory": {"type": "circle", "radius_m": 1.0, "period_s": 4.0, "altitude_m": 1.0, "ramp_s": 1.0},
        "controller": {"type": "px4_pid"},
    }  # fmt: skip
    data.update(over)
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _mae(log: object) -> float:
    return float(compute_metrics(log).mae_m)  # type: ignore[arg-type]


def _close(a: float, b: float) -> bool:
    """Issue 27's bar: within 1 % or 0.2 mm."""
    return abs(a - b) <= max(0.01 * abs(b), 2e-4)


@pytest.mark.parametrize("rig", ["paper", "px4_sitl"])
def test_a_batch_of_one_behind_a_shipped_rig_flies_the_single_flight(tmp_path: Path, rig: str) -> None:
    loaded = load_scenario(_scenario(tmp_path, f"one_{rig}", rig=rig))
    single = run_scenario(loaded)
    (batched,) = fly_batch([loaded]).logs
    assert batched.exit_status is single.exit_status is ExitStatus.COMPLETED
    assert batched.state.shape == single.state.shape
    assert _close(_mae(batched), _mae(single)), (_mae(batched), _mae(single))
    # float32 against float64 (seen: 1-2 micrometres apart, the MAE 3e-7 m)
    assert np.abs(batched.state[:, 0:3] - single.state[:, 0:3]).max() < 1e-4
    assert single.seen_state is not None and batched.seen_state is not None
    assert np.abs(batched.seen_state - single.seen_state).max() < 1e-4
    assert batched.rig_info == single.rig_info
    assert batched.controller_info == single.controller_info  # the delay compensation's record included


def test_each_vehicle_of_a_rig_batch_flies_its_own_single_flight(tmp_path: Path) -> None:
    """Two seeds under paper (each its own draws) and a heavier vehicle, one batch."""
    paths = [
        _scenario(tmp_path, "a", rig="paper"),
        _scenario(tmp_path, "b", rig="paper", seed=9),
        _scenario(tmp_path, "c", rig="paper", plant={"type": "px4_like", "mismatch": {"mass": 1.2}}, duration_s=2.0),
    ]  # fmt: skip
    loaded = [load_scenario(p) for p in paths]
    logs = fly_batch(loaded).logs
    for ls, lg in zip(loaded, logs, strict=True):
        single = run_scenario(ls)
        assert lg.exit_status is single.exit_status, ls.path
        assert len(lg.t_s) == len(single.t_s), ls.path
        assert _close(_mae(lg), _mae(single)), (ls.path, _mae(lg), _mae(single))
        assert lg.rig_info == single.rig_info, ls.path
    assert not np.array_equal(logs[0].seen_state, logs[1].seen_state)  # the seeds' own noise


def test_the_rigs_form_keys_the_batch(tmp_path: Path) -> None:
    """An ideal rig and a SimRig never share a batch (the loop differs), nor rigs with and without
    an inner loop; the ideal one records as it did."""
    ideal = load_scenario(_scenario(tmp_path, "i"))
    paper = load_scenario(_scenario(tmp_path, "p", rig="paper"))
    sitl = load_scenario(_scenario(tmp_path, "s", rig="px4_sitl"))
    no_inner = load_scenario(_scenario(tmp_path, "n", rig={"name": "late", "command": {"latency_s": 0.01}}))
    assert batch_key(ideal) != batch_key(paper)
    assert batch_key(paper) == batch_key(sitl)
    assert batch_key(no_inner) != batch_key(paper)
    (lg,) = fly_batch([ideal]).logs
    assert lg.seen_state is None and lg.rig_info == {"name": "ideal"}
