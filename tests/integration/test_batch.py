"""The batch (harness.batch, `sampi suite --executor batch`) against the single flight: a batch of
one and each vehicle of a batch fly their own single flight (px4_pid on px4_like, Warp's CPU
device); a crashing vehicle leaves the batch without disturbing the rest; the suite's folder is the
local executor's, and what cannot batch flies on the local executor, said."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("warp")

from harness.batch import Batch, batch_key, fly_batch
from harness.core import ExitStatus
from harness.metrics import compute_metrics
from harness.runner import run_scenario
from harness.scenario_io import load_scenario

pytestmark = pytest.mark.integration


def _scenario(tmp: Path, name: str, **over: object) -> Path:
    data: dict[str, object] = {
        "name": name, "duration_s": 3.0, "seed": 5, "vehicle": "table1",
        "trajectory": {"type": "circle", "radius_m": 1.0, "period_s": 4.0, "altitude_m": 1.0, "ramp_s": 1.0},
        "disturbances": [{"type": "wind", "vel_w_mps": [2.0, 0.0, 0.0]}],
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


def _batch_flies_the_singles(loaded: list[Any]) -> list[tuple[Any, Any, Any]]:
    """Fly `loaded` as one batch and each alone: every vehicle ends as its single flight, as long,
    its MAE within _close. [(loaded, batched log, single log)] for a test's further checks."""
    out = []
    for ls, lg in zip(loaded, fly_batch(loaded).logs, strict=True):
        single = run_scenario(ls)
        assert lg.exit_status is single.exit_status, ls.path
        assert len(lg.t_s) == len(single.t_s), ls.path
        assert _close(_mae(lg), _mae(single)), (ls.path, _mae(lg), _mae(single))
        out.append((ls, lg, single))
    return out


def test_a_batch_of_one_flies_the_single_flight(tmp_path: Path) -> None:
    ((_, batched, single),) = _batch_flies_the_singles([load_scenario(_scenario(tmp_path, "one"))])
    assert batched.exit_status is ExitStatus.COMPLETED
    assert batched.state.shape == single.state.shape
    # float32 against float64: the paths agree to well under a millimetre
    assert np.abs(batched.state[:, 0:3] - single.state[:, 0:3]).max() < 1e-3


def test_each_vehicle_of_a_batch_flies_its_own_single_flight(tmp_path: Path) -> None:
    paths = [
        _scenario(tmp_path, "a"),
        _scenario(tmp_path, "b", seed=9, disturbances=[{"type": "wind", "vel_w_mps": [0.0, -3.0, 0.0]}]),
        _scenario(tmp_path, "c", disturbances=[{"type": "body_force", "force_b_n": [0.5, 0.0, -1.0]}],
                  plant={"type": "px4_like", "mismatch": {"mass": 1.2}}),
        _scenario(tmp_path, "d", trajectory={"type": "hover", "center_m": [0.5, 0.0], "altitude_m": 1.5,
                                             "yaw_rad": 0.7}, duration_s=2.0),
    ]  # fmt: skip
    _batch_flies_the_singles([load_scenario(p) for p in paths])


def test_a_crashing_vehicle_leaves_the_batch_and_the_rest_fly_on(tmp_path: Path) -> None:
    calm = load_scenario(_scenario(tmp_path, "calm"))
    falls = load_scenario(_scenario(tmp_path, "falls", disturbances=[{"type": "body_force",
                                                                       "force_b_n": [0.0, 0.0, -60.0]}]))  # fmt: skip
    alone = fly_batch([calm]).logs[0]
    logs = fly_batch([calm, falls, calm]).logs
    single_fall = run_scenario(falls)
    assert logs[1].exit_status is ExitStatus.GROUND is single_fall.exit_status
    assert abs(logs[1].exit_t_s - single_fall.exit_t_s) <= 0.02
    for lg in (logs[0], logs[2]):  # bit for bit the batch without the crash
        assert lg.exit_status is ExitStatus.COMPLETED
        np.testing.assert_array_equal(lg.state, alone.state)


def test_suite_batch_writes_the_local_executors_folder(root: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cli import app

    scn = _scenario(tmp_path, "suite", duration_s=1.5)
    out = tmp_path / "s"
    result = CliRunner().invoke(app, ["suite", str(scn), "--seeds", "3", "--controllers", "px4_pid,l1_mpc",
                                      "--executor", "batch", "--jobs", "1", "--out", str(out), "-q"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "batch: 3 runs fly on the local executor instead: controller l1_mpc has no batched form" in result.output
    recs = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(recs) == 6 and all(r["completed"] for r in recs)
    assert {(r["controller"], r["seed"]) for r in recs} == {(c, s) for c in ("px4_pid", "l1_mpc") for s in (5, 6, 7)}
    for r in recs:
        summary = json.loads((out / "runs" / r["run_id"] / "summary.json").read_text())
        if r["controller"] == "px4_pid":
            assert summary["batch"]["vehicles"] == 3
        else:
            assert "batch" not in summary
    for name in ("table.md", "table.csv", "report.md"):
        assert (out / name).exists(), name


@pytest.mark.parametrize("ctrl", ["mppi", "l1_mppi"])
def test_mppi_family_vehicles_fly_their_single_flights(tmp_path: Path, ctrl: str) -> None:
    """K x B rollouts a launch: each vehicle (its own seed, one heavier) flies its single flight."""
    controller = {"type": ctrl, "samples": 300}
    paths = [
        _scenario(tmp_path, "m0", controller=controller, duration_s=1.5),
        _scenario(tmp_path, "m1", controller=controller, duration_s=1.5, seed=8,
                  plant={"type": "px4_like", "mismatch": {"mass": 1.15}}),
    ]  # fmt: skip
    for ls, lg, _ in _batch_flies_the_singles([load_scenario(p) for p in paths]):
        assert lg.exit_status is ExitStatus.COMPLETED, ls.path


def test_sa_mppi_with_its_guidance_flies_its_single_flight(tmp_path: Path) -> None:
    """The guidance in the batch (the Warp Gauss-Newton NMPC, a plan acting latency_s after its
    request) against single flights whose guidance is the same solver."""
    controller = {"type": "sa_mppi", "samples": 100, "nmpc_guidance": {"nmpc": {"solver": "warp"}}}
    paths = [_scenario(tmp_path, f"sa{i}", controller=controller, duration_s=1.5, seed=5 + i) for i in range(2)]
    for ls, lg, single in _batch_flies_the_singles([load_scenario(p) for p in paths]):
        assert lg.exit_status is ExitStatus.COMPLETED, ls.path
        g = lg.controller_info["guidance"]
        assert g["solves"] == single.controller_info["guidance"]["solves"] and g["failures"] == 0  # type: ignore[index]


def test_a_device_this_machine_lacks_is_one_line_before_anything_flies(tmp_path: Path) -> None:
    import warp as wp
    from typer.testing import CliRunner

    from cli import app

    if wp.get_cuda_device_count() > 8:
        pytest.skip("this machine has a cuda:8")
    scn = _scenario(tmp_path, "dev", duration_s=0.5)
    out = tmp_path / "s"
    for args in (["suite", str(scn), "--executor", "batch", "--device", "cuda:8", "--out", str(out)],
                 ["bench", "batch", str(scn), "--vehicles", "1", "--device", "cuda:8"]):  # fmt: skip
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2, result.output
        assert "error: --device cuda:8:" in result.output and "Traceback" not in result.output, result.output
    assert not out.exists()


# --- behind the shipped rigs (the rig's parts, the inner loop and the delay compensation batched):
# the rig's draws are the single flight's own streams (drawn on the host at build), so the agreement
# is flight for flight, not statistical; the ideal rig keeps the loop without a rig


def _calm(tmp: Path, name: str, **over: object) -> Path:
    """_scenario without its wind (the rig's own draws only)."""
    return _scenario(tmp, name, **{"disturbances": [], **over})


@pytest.mark.parametrize("rig", ["paper", "px4_sitl"])
def test_a_batch_of_one_behind_a_shipped_rig_flies_the_single_flight(tmp_path: Path, rig: str) -> None:
    ((_, batched, single),) = _batch_flies_the_singles([load_scenario(_calm(tmp_path, f"one_{rig}", rig=rig))])
    assert batched.exit_status is ExitStatus.COMPLETED
    assert batched.state.shape == single.state.shape
    # float32 against float64 (seen: 1-2 micrometres apart, the MAE 3e-7 m)
    assert np.abs(batched.state[:, 0:3] - single.state[:, 0:3]).max() < 1e-4
    assert single.seen_state is not None and batched.seen_state is not None
    assert np.abs(batched.seen_state - single.seen_state).max() < 1e-4
    assert batched.rig_info == single.rig_info
    assert batched.controller_info == single.controller_info  # the delay compensation's record included


def test_each_vehicle_of_a_rig_batch_flies_its_own_single_flight(tmp_path: Path) -> None:
    """Two seeds under paper (each its own draws) and a heavier vehicle, one batch."""
    paths = [
        _calm(tmp_path, "a", rig="paper"),
        _calm(tmp_path, "b", rig="paper", seed=9),
        _calm(tmp_path, "c", rig="paper", plant={"type": "px4_like", "mismatch": {"mass": 1.2}}, duration_s=2.0),
    ]  # fmt: skip
    flown = _batch_flies_the_singles([load_scenario(p) for p in paths])
    for ls, lg, single in flown:
        assert lg.rig_info == single.rig_info, ls.path
    assert not np.array_equal(flown[0][1].seen_state, flown[1][1].seen_state)  # the seeds' own noise


def test_the_rigs_form_keys_the_batch(tmp_path: Path) -> None:
    """An ideal rig and a SimRig never share a batch (the loop differs), nor rigs with and without
    an inner loop; the ideal one records as it did."""
    ideal = load_scenario(_calm(tmp_path, "i"))
    paper = load_scenario(_calm(tmp_path, "p", rig="paper"))
    sitl = load_scenario(_calm(tmp_path, "s", rig="px4_sitl"))
    no_inner = load_scenario(_calm(tmp_path, "n", rig={"name": "late", "command": {"latency_s": 0.01}}))
    assert batch_key(ideal) != batch_key(paper)
    assert batch_key(paper) == batch_key(sitl)
    assert batch_key(no_inner) != batch_key(paper)
    (lg,) = fly_batch([ideal]).logs
    assert lg.seen_state is None and lg.rig_info == {"name": "ideal"}


def test_a_flights_tail_asks_each_parts_info_once_not_once_a_vehicle(tmp_path: Path) -> None:
    """The plant's and the controller's info() are lists over B: asked once per vehicle the tail
    was B squared (10,000 rotorpy vehicles spent minutes in it); each vehicle still gets its own."""
    loaded = [load_scenario(_scenario(tmp_path, f"i{i}", duration_s=0.1, seed=5 + i,
                                      plant={"type": "px4_like", "mismatch": {"mass": 1.0 + 0.1 * i}}))
              for i in range(3)]  # fmt: skip
    batch = Batch(loaded, "cpu")
    calls = {"plant": 0, "controller": 0}
    for part in ("plant", "controller"):
        obj = getattr(batch, part)
        real = obj.info

        def counted(real: Any = real, part: str = part) -> Any:
            calls[part] += 1
            return real()

        obj.info = counted
    logs = batch.fly().logs
    assert calls == {"plant": 1, "controller": 1}
    assert [lg.plant_info["vehicle"] for lg in logs] == [p.name for p in batch.params]
    masses = [lg.plant_info["model_differences"] for lg in logs]
    assert masses[0] != masses[1] != masses[2], masses


def test_a_batchs_runs_are_recorded_by_forked_processes_with_the_same_bytes(tmp_path: Path, monkeypatch: Any) -> None:
    """record_group with jobs = 2: two processes forked from this one judge and write the runs (on a
    GPU the records, not the flights, took most of a Monte Carlo's time), each run's record and
    files as one process makes them, in the batch's order."""
    import os

    from harness.suite import executors, worker
    from harness.suite.matrix import expand

    specs = expand([_scenario(tmp_path, "rec", duration_s=0.3)], seeds=16)
    jobs = [worker.Job(s.run_id, s.loaded, s.meta(), "cpu", {}, s.overrides) for s in specs]
    logs = fly_batch([j.loaded for j in jobs]).logs
    real = worker.record_flight

    def with_pid(*a: Any, **k: Any) -> Any:
        rec, files = real(*a, **k)
        return {**rec, "pid": os.getpid()}, files

    monkeypatch.setattr(worker, "record_flight", with_pid)
    timing = {"build_s": 0.0, "fly_s": 0.0}
    one = executors.record_group(jobs, logs, timing, {}, 1)
    two = executors.record_group(jobs, logs, timing, {}, 2)
    assert {r["pid"] for r, _ in one} == {os.getpid()}
    pids = {r["pid"] for r, _ in two}
    assert len(pids) == 2 and os.getpid() not in pids, pids
    assert [r["run_id"] for r, _ in two] == [j.run_id for j in jobs]
    for (r1, f1), (r2, f2) in zip(one, two, strict=True):
        assert f1.keys() == f2.keys() and all(f1[n] == f2[n] for n in f1), r1["run_id"]
        same = ("run_id", "mae_m", "rmse_m", "passed", "exit_status", "seed")
        assert {k: r1[k] for k in same} == {k: r2[k] for k in same}
