"""write_all: the rerun recording written in a process of its own beside the plots, and written
again in the flight's process wherever that process fails or cannot start (nothing is lost)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

pytest.importorskip("rerun")

from harness import record
from harness.flightlog import FlightLog
from harness.gates import judge
from harness.metrics import compute_metrics
from harness.runner import run_scenario
from harness.scenario_io import apply_overrides, load_scenario


@pytest.fixture(scope="module")
def flown(root: Path) -> tuple[FlightLog, dict[str, object]]:
    loaded = apply_overrides(load_scenario(root / "scenarios" / "hover.yaml"), duration_s=1.0)[0]
    log = run_scenario(loaded)
    metrics = compute_metrics(log)
    return log, record.summary_dict(log, metrics, judge(metrics, loaded.scenario.gates_for()), 1.0)


def _entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return {str(c.entity_path) for c in RrdReader(path).stream().to_chunks()}


WANT = {"/world/reference", "/world/flown", "/world/vehicle", "/plots/error_m", "/verdict"}


def test_the_recording_process_writes_it(flown: tuple[FlightLog, dict[str, object]], tmp_path: Path) -> None:
    log, summary = flown
    job = record._start_rrd_process(tmp_path / "run.rrd", log, summary)
    assert job is not None
    proc, pickled = job
    assert record._finish_rrd_process(job) == ""
    assert proc.returncode == 0 and not Path(pickled).exists()  # the temporary copy of the log is gone
    assert _entities(tmp_path / "run.rrd") >= WANT


def test_a_failing_recording_process_is_written_again_here(
    flown: tuple[FlightLog, dict[str, object]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log, summary = flown
    fake = tmp_path / "fake"
    (fake / "rerun").mkdir(parents=True)
    (fake / "rerun" / "__init__.py").write_text("raise RuntimeError('no rerun in this process')\n")
    monkeypatch.setenv("PYTHONPATH", str(fake))  # the child's, not this process's
    job = record._start_rrd_process(tmp_path / "child.rrd", log, summary)
    assert job is not None
    assert record._finish_rrd_process(job) == "RuntimeError: no rerun in this process"
    out = tmp_path / "out"
    assert record.write_all(out, log, summary) == []
    assert _entities(out / "run.rrd") >= WANT
    assert (out / "xy.png").is_file() and (out / "report.md").is_file()


def test_without_a_process_the_recording_is_written_here(
    flown: tuple[FlightLog, dict[str, object]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log, summary = flown

    def no_processes(*args: object, **kwargs: object) -> object:
        raise OSError("no processes here")

    monkeypatch.setattr(subprocess, "Popen", no_processes)
    assert record._start_rrd_process(tmp_path / "x.rrd", log, summary) is None
    assert record.write_all(tmp_path / "out", log, summary) == []
    assert _entities(tmp_path / "out" / "run.rrd") >= WANT


def test_a_ctrl_c_in_the_plots_still_leaves_the_recording(
    flown: tuple[FlightLog, dict[str, object]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log, summary = flown

    def interrupted(*args: object, **kwargs: object) -> list[str]:
        raise KeyboardInterrupt

    monkeypatch.setattr(record, "write_plots", interrupted)
    with pytest.raises(KeyboardInterrupt):
        record.write_all(tmp_path / "out", log, summary)
    assert _entities(tmp_path / "out" / "run.rrd") >= WANT


def test_a_writer_started_before_the_flight_writes_it_niced(
    flown: tuple[FlightLog, dict[str, object]], tmp_path: Path
) -> None:
    """`sampi run` starts run.rrd's process before flying (its imports while the flight flies),
    at a lower priority than the flight's; write_all hands it the log."""
    import os
    import time

    log, summary = flown
    writer = record.RrdWriter.start()
    assert writer is not None
    ours = os.getpriority(os.PRIO_PROCESS, 0)
    deadline = time.monotonic() + 10.0
    while os.getpriority(os.PRIO_PROCESS, writer.proc.pid) == ours and time.monotonic() < deadline:
        time.sleep(0.02)
    assert os.getpriority(os.PRIO_PROCESS, writer.proc.pid) == min(ours + record.RRD_NICE, 19)
    out = tmp_path / "out"
    assert record.write_all(out, log, summary, writer) == []
    writer.close()
    assert writer.handed and writer.proc.returncode == 0
    assert _entities(out / "run.rrd") >= WANT


def test_a_writer_that_died_or_was_never_used_loses_nothing(
    flown: tuple[FlightLog, dict[str, object]], tmp_path: Path
) -> None:
    log, summary = flown
    dead = record.RrdWriter.start()
    assert dead is not None
    dead.proc.kill()
    dead.proc.wait()
    assert record.write_all(tmp_path / "a", log, summary, dead) == []  # another process writes it
    assert not dead.handed and _entities(tmp_path / "a" / "run.rrd") >= WANT
    unused = record.RrdWriter.start()
    assert unused is not None
    unused.close()  # a run that stopped before its records: the process ends
    assert unused.proc.returncode is not None
