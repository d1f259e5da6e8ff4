"""results.jsonl: one record per finished run, appended (and synced) as it finishes, so that a
suite interrupted or killed keeps every finished run; `--resume` skips them.

A record is the run's meta (run_id, scenario, controller, plant, seed, sweep, condition, ...),
its status ("ok" or "error"), verdict, the gates it failed (failed_gates: name, value, limit,
note), metrics (mae_m, rmse_m, ... as in summary.json),
timing (build_s, fly_s, record_s, wall_s) and worker (pid, init_s, rss_mib, peak_rss_mib).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

# Flights that ended because the suite was stopped: not finished, so --resume runs them again.
UNFINISHED = ("interrupted", "terminated")


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def append(path: Path, record: dict[str, Any]) -> None:
    cut = False
    if path.is_file() and path.stat().st_size:
        with path.open("rb") as f:  # a line cut short by a kill must not swallow this one
            f.seek(-1, os.SEEK_END)
            cut = f.read(1) != b"\n"
    with path.open("a") as f:
        if cut:
            f.write("\n")
        f.write(json.dumps(_finite(record), sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())


def read(path: Path) -> list[dict[str, Any]]:
    """Every complete record (a line cut short by a kill is skipped); the last record of a
    run_id wins."""
    if not path.is_file():
        return []
    by_id: dict[str, dict[str, Any]] = {}
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and "run_id" in rec:
            by_id[rec["run_id"]] = rec
    return list(by_id.values())


def finished(records: list[dict[str, Any]]) -> set[str]:
    return {r["run_id"] for r in records if r.get("exit_status") not in UNFINISHED}


def _value(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def failed_gates(record: dict[str, Any]) -> list[dict[str, str]]:
    """The gates a run failed, each {name, value, limit, note} as text (none: none failed, or a
    record from before they were recorded)."""
    return [{"name": str(g.get("name")), "value": _value(g.get("value")), "limit": _value(g.get("limit")),
             "note": str(g.get("note") or "")} for g in record.get("failed_gates") or []]  # fmt: skip


def why_not_passed(record: dict[str, Any]) -> str:
    """One line: what kept a run from passing (its failed gates with value and limit, or how it ended)."""
    if record.get("status") == "error":
        return f"raised: {record.get('error')}"
    parts = [f"{g['name']} {g['value']} (limit {g['limit']})" + (f": {g['note']}" if g["note"] else "")
             for g in failed_gates(record)]  # fmt: skip
    if not parts or not record.get("completed", True):
        parts.append(str(record.get("exit_message") or record.get("verdict") or "did not pass"))
    return "; ".join(parts)
