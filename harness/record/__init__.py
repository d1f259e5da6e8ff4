"""Recorders: everything a run leaves behind, written from the FlightLog, the metrics and the
verdict, one module per output. Nothing here re-runs the flight."""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from harness.flightlog import FlightLog
from harness.record.plots import write_plots
from harness.record.report import write_report
from harness.record.rrd import write_rrd
from harness.record.summary import summary_dict, write_summary
from harness.record.table_csv import CSV_COLUMNS, write_csv

__all__ = ["CSV_COLUMNS", "RrdWriter", "summary_dict", "write_all", "write_csv", "write_plots", "write_report",
           "write_rrd", "write_summary"]  # fmt: skip


RRD_PROCESS_TIMEOUT_S = 120.0
RRD_NICE = 10  # the writer started before a flight imports at this niceness: what the flight leaves idle
_SERVE = (
    "import os\n"
    "with __import__('contextlib').suppress(OSError): os.nice({nice})\n"
    "import runpy, sys\n"
    "sys.argv = ['harness.record.rrd', '--serve']\n"
    "runpy.run_module('harness.record.rrd', run_name='__main__')\n"
)


class RrdWriter:
    """run.rrd's process started ahead of the records (harness.record.rrd's `--serve` mode, run
    after a nice(RRD_NICE)): its interpreter and its rerun and numpy imports run while the flight
    flies instead of after it (BENCHMARKS.md: the records' time). `write_all(..., rrd_writer=)`
    hands it the log and closes it; one never handed a log is killed at close(), and ends with its
    input when the flight's process ends first."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        self.proc = proc
        self.handed = False

    @classmethod
    def start(cls) -> RrdWriter | None:
        """The process, or None where it cannot start (write_all then starts one itself)."""
        try:
            proc = subprocess.Popen(
                [sys.executable, "-c", _SERVE.format(nice=RRD_NICE)],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
            )  # fmt: skip
        except OSError:
            return None
        return cls(proc)

    def hand(self, pickled: str, path: Path) -> bool:
        """Give it the pickled (log, summary) to write to path; False if it is gone."""
        if self.proc.poll() is not None or self.proc.stdin is None:
            return False
        try:
            self.proc.stdin.write((json.dumps([pickled, str(path)]) + "\n").encode())
            self.proc.stdin.close()
        except OSError:
            return False
        self.proc.stdin = None  # closed: communicate() would flush it
        self.handed = True
        return True

    def close(self) -> None:
        """End one never handed a log (nothing of it is needed); one handed a log is write_all's
        to wait for, and has been."""
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None and not self.proc.stdin.closed:
                self.proc.stdin.close()
        if not self.handed and self.proc.poll() is None:
            self.proc.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5.0)
        with contextlib.suppress(OSError):
            if self.proc.stderr is not None:
                self.proc.stderr.close()


def _start_rrd_process(
    path: Path, log: FlightLog, summary: dict[str, Any], writer: RrdWriter | None = None
) -> tuple[Any, str] | None:
    """Start writing run.rrd in a process of its own (`python -m harness.record.rrd`: the rerun
    import and its first use beside the plots' matplotlib; `writer`'s, started before, when it is
    still there), in its own session (a terminal's Ctrl-C is the flight's); None where it cannot
    start (then the caller writes it)."""
    tmp = ""
    try:
        fd, tmp = tempfile.mkstemp(prefix="sampi-rrd-", suffix=".pickle")
        with os.fdopen(fd, "wb") as f:
            pickle.dump((log, summary), f, protocol=pickle.HIGHEST_PROTOCOL)
        if writer is not None and writer.hand(tmp, path):
            return writer.proc, tmp
        proc = subprocess.Popen(
            [sys.executable, "-m", "harness.record.rrd", tmp, str(path)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
        )  # fmt: skip
        return proc, tmp
    except Exception:  # no process, no temporary file, an unpicklable summary: write it here
        if tmp:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        return None


def _finish_rrd_process(job: tuple[Any, str]) -> str:
    """"" when the process wrote run.rrd, else why not (the caller writes it again)."""
    proc, tmp = job
    try:
        _, err = proc.communicate(timeout=RRD_PROCESS_TIMEOUT_S)
        if proc.returncode == 0:
            return ""
        lines = err.decode(errors="replace").strip().splitlines()
        return lines[-1][-300:] if lines else f"exit code {proc.returncode}"
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return f"no answer in {RRD_PROCESS_TIMEOUT_S:g} s"
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def write_all(
    out_dir: Path, log: FlightLog, summary: dict[str, Any], rrd_writer: RrdWriter | None = None
) -> list[str]:
    """Write every artefact. The summary and CSV go first; a failure of one later writer (plots,
    the rerun recording, the report) never stops the others. The recording is written in a process
    of its own beside the plots (rrd_writer's, started before the flight, when given: closed here,
    used or not); where that fails it is written here, again. Returns what failed, as messages."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_summary(out_dir / "summary.json", summary)
        write_csv(out_dir / "trajectory.csv", log)
        problems: list[str] = []
        rrd_job = _start_rrd_process(out_dir / "run.rrd", log, summary, rrd_writer)
        plots: list[str] = []
        try:
            try:
                plots = write_plots(out_dir, log, summary)
            except Exception as e:
                problems.append(f"plots: {type(e).__name__}: {e}")
            try:
                write_report(out_dir, summary, plots)
            except Exception as e:
                problems.append(f"report: {type(e).__name__}: {e}")
        finally:  # a Ctrl-C in the plots still leaves the recording
            if rrd_job is None or _finish_rrd_process(rrd_job):
                try:
                    write_rrd(out_dir / "run.rrd", log, summary)
                except Exception as e:
                    problems.append(f"run.rrd: {type(e).__name__}: {e}")
        return problems
    finally:
        if rrd_writer is not None:
            rrd_writer.close()
