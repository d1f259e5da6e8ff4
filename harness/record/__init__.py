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


def write_all(out_dir: Path, log: FlightLog, summary: dict[str, Any]) -> list[str]:
    """Write every artefact. The summary and CSV go first; a failure of one later writer (plots,
    the rerun recording, the report) never stops the others. Returns what failed, as messages."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(out_dir / "summary.json", summary)
    write_csv(out_dir / "trajectory.csv", log)
    problems: list[str] = []
    try:
        write_rrd(out_dir / "run.rrd", log, summary)
    except Exception as e:
        problems.append(f"run.rrd: {type(e).__name__}: {e}")
    plots: list[str] = []
    try:
        plots = write_plots(out_dir, log, summary)
    except Exception as e:
        problems.append(f"plots: {type(e).__name__}: {e}")
    try:
        write_report(out_dir, summary, plots)
    except Exception as e:
        problems.append(f"report: {type(e).__name__}: {e}")
    return problems
