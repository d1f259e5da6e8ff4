"""Recorders: everything a run leaves behind, written from the FlightLog, the metrics and the
verdict, one module per output. Nothing here re-runs the flight."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from harness.flightlog import FlightLog
from harness.record.plots import write_plots
from harness.record.report import write_report
from harness.record.rrd import write_rrd
from harness.record.summary import summary_dict, write_summary
from harness.record.table_csv import CSV_COLUMNS, write_csv

__all__ = ["CSV_COLUMNS", "summary_dict", "write_all", "write_csv", "write_plots", "write_report", "write_rrd",
           "write_summary"]


RRD_PROCESS_TIMEOUT_S = 120.0


def _rrd_child(conn: Any, path: Path, log: FlightLog, summary: dict[str, Any]) -> None:
    """The recording in a process of its own; sends "" when written, else the error."""
    try:
        write_rrd(path, log, summary)
        conn.send("")
    except BaseException as e:  # every failure goes back: the parent writes it again
        conn.send(f"{type(e).__name__}: {e}")


def _start_rrd_process(path: Path, log: FlightLog, summary: dict[str, Any]) -> tuple[Any, Any] | None:
    """Start writing run.rrd in a spawned process (the rerun import and its first use, about 0.7 s
    on the 2-CPU machine, beside the plots' matplotlib); None where no process starts (then the
    caller writes it)."""
    import multiprocessing

    try:
        ctx = multiprocessing.get_context("spawn")
        recv, send = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_rrd_child, args=(send, path, log, summary), name="sampi-rrd", daemon=True)
        proc.start()
        send.close()
        return proc, recv
    except Exception:  # a daemon's child, no semaphores, unpicklable: write here
        return None


def _finish_rrd_process(job: tuple[Any, Any]) -> str:
    """"" when the process wrote run.rrd, else why not (the caller writes it again)."""
    proc, recv = job
    try:
        if recv.poll(RRD_PROCESS_TIMEOUT_S):
            return str(recv.recv())
        return f"no answer in {RRD_PROCESS_TIMEOUT_S:g} s"
    except (EOFError, OSError) as e:
        return f"the process ended without an answer (exit code {proc.exitcode}): {type(e).__name__}"
    finally:
        proc.join(timeout=5.0)
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=5.0)
        recv.close()


def write_all(out_dir: Path, log: FlightLog, summary: dict[str, Any]) -> list[str]:
    """Write every artefact. The summary and CSV go first; a failure of one later writer (plots,
    the rerun recording, the report) never stops the others. The recording is written in a process
    of its own beside the plots; where that fails it is written here, again. Returns what
    failed, as messages."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(out_dir / "summary.json", summary)
    write_csv(out_dir / "trajectory.csv", log)
    problems: list[str] = []
    rrd_job = _start_rrd_process(out_dir / "run.rrd", log, summary)
    plots: list[str] = []
    try:
        plots = write_plots(out_dir, log, summary)
    except Exception as e:
        problems.append(f"plots: {type(e).__name__}: {e}")
    try:
        write_report(out_dir, summary, plots)
    except Exception as e:
        problems.append(f"report: {type(e).__name__}: {e}")
    if rrd_job is None or _finish_rrd_process(rrd_job):
        try:
            write_rrd(out_dir / "run.rrd", log, summary)
        except Exception as e:
            problems.append(f"run.rrd: {type(e).__name__}: {e}")
    return problems
