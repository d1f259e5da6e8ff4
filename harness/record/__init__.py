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


def write_all(out_dir: Path, log: FlightLog, summary: dict[str, Any]) -> None:
    """Write every artefact. The summary and CSV go first, so an error in plotting or in the
    rerun writer never loses them."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(out_dir / "summary.json", summary)
    write_csv(out_dir / "trajectory.csv", log)
    write_rrd(out_dir / "run.rrd", log)
    plots = write_plots(out_dir, log)
    write_report(out_dir, summary, plots)
