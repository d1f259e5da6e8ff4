"""table.md and table.csv: the suite's results laid out like the paper's Tables II and III.

One table per condition (nominal, wind, composite, ...): rows are controllers, columns the
scenarios (with the plant and the sweep values when the suite has several), headed with their
trajectory as the paper heads them (Circle, Lemniscate, Star). A cell is the MAE mean +- std over
the seeds that flew the whole scenario, the 95 % confidence interval of that mean (Student's t,
its lower end clipped at 0), the mean RMSE and the crash count; the best mean MAE of a column (among the
cells with no crash and no error) is marked. Pure functions of the records, except the writers.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# Two-sided 95 % quantiles of Student's t, t_{0.975}(df) for df = 1..30.
_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
    2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip
_T975_TAIL = ((40, 2.021), (60, 2.000), (120, 1.980))


def t975(df: int) -> float:
    """t_{0.975}(df): the 95 % two-sided critical value (df >= 1; linear in 1/df past 30)."""
    if df < 1:
        raise ValueError("df must be >= 1")
    if df <= 30:
        return _T975[df - 1]
    pts = [(30, _T975[-1]), *_T975_TAIL, (math.inf, 1.960)]
    for (d0, t0), (d1, t1) in itertools.pairwise(pts):
        if df <= d1:
            x0, x1, x = 1 / d0, (0.0 if math.isinf(d1) else 1 / d1), 1 / df
            return t0 + (t1 - t0) * (x0 - x) / (x0 - x1)
    return 1.960


@dataclass(frozen=True)
class Stats:
    n: int
    mean: float
    std: float  # sample standard deviation (ddof 1); nan for n < 2
    ci_low: float
    ci_high: float


def mean_std_ci(values: list[float], floor: float | None = None) -> Stats:
    """Mean, sample std and the 95 % t confidence interval of the mean (nan where undefined);
    the interval's lower end clipped at `floor` where the quantity cannot go below it (an MAE: 0)."""
    n = len(values)
    if n == 0:
        nan = float("nan")
        return Stats(0, nan, nan, nan, nan)
    mean = sum(values) / n
    if n < 2:
        return Stats(1, mean, float("nan"), float("nan"), float("nan"))
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = t975(n - 1) * std / math.sqrt(n)
    low = mean - half if floor is None else max(floor, mean - half)
    return Stats(n, mean, std, low, mean + half)


@dataclass(frozen=True)
class Cell:
    condition: str
    column: str  # scenario [plant] [sweep]
    controller: str
    runs: int
    crashes: int
    errors: int
    incomplete: int  # stopped early without a crash (diverged, controller error)
    mae: Stats
    rmse_mean: float
    best: bool = False
    scenario: str = ""
    trajectory: str = ""  # the column's trajectory type: its label in the paper's words (Circle, Star)


def sweep_label(sweep: dict[str, Any]) -> str:
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in sweep.items())


def column_of(rec: dict[str, Any], many_plants: bool) -> str:
    col = rec["scenario"]
    if many_plants:
        col += f" [{rec['plant']}]"
    if rec.get("sweep"):
        col += f" ({sweep_label(rec['sweep'])})"
    return col


def cells(records: list[dict[str, Any]]) -> list[Cell]:
    """One cell per (condition, column, controller), in the order the records first name them;
    MAE and RMSE over the runs that flew the whole scenario."""
    many_plants = len({r["plant"] for r in records}) > 1
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r.get("condition", ""), column_of(r, many_plants), r["controller"]), []).append(r)
    out = []
    for (cond, col, ctrl), rs in groups.items():
        ok = [r for r in rs if r.get("status") == "ok" and r.get("completed") and not r.get("crashed")]
        ok = [r for r in ok if r.get("exit_status") == "completed"]
        crashes = sum(bool(r.get("crashed")) for r in rs)
        errors = sum(r.get("status") == "error" for r in rs)
        maes = [float(r["mae_m"]) for r in ok if r.get("mae_m") is not None]
        rmses = [float(r["rmse_m"]) for r in ok if r.get("rmse_m") is not None]
        out.append(Cell(cond, col, ctrl, len(rs), crashes, errors, len(rs) - len(ok) - crashes - errors,
                        mean_std_ci(maes, floor=0.0), sum(rmses) / len(rmses) if rmses else float("nan"),
                        scenario=rs[0]["scenario"], trajectory=str(rs[0].get("trajectory") or "")))  # fmt: skip
    return _mark_best(out)


def _mark_best(cs: list[Cell]) -> list[Cell]:
    best: dict[tuple[str, str], float] = {}
    for c in cs:
        if c.crashes == 0 and c.errors == 0 and c.incomplete == 0 and c.mae.n and math.isfinite(c.mae.mean):
            key = (c.condition, c.column)
            best[key] = min(best.get(key, math.inf), c.mae.mean)
    out = []
    for c in cs:
        clean = c.crashes == 0 and c.errors == 0 and c.incomplete == 0 and c.mae.n > 0
        out.append(Cell(**{**c.__dict__, "best": clean and best.get((c.condition, c.column)) == c.mae.mean}))
    return out


def _f(x: float, digits: int = 4) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def cell_text(c: Cell) -> str:
    if c.mae.n == 0:
        what = []
        if c.crashes:
            what.append(f"crash {c.crashes}/{c.runs}")
        if c.errors:
            what.append(f"error {c.errors}/{c.runs}")
        if c.incomplete:
            what.append(f"stopped {c.incomplete}/{c.runs}")
        return ", ".join(what) or "-"
    mae = f"{_f(c.mae.mean)} ± {_f(c.mae.std)}" if c.mae.n > 1 else _f(c.mae.mean)
    if c.best:
        mae = f"**{mae}**"
    parts = [mae]
    if c.mae.n > 1:
        parts.append(f"[{_f(c.mae.ci_low)}, {_f(c.mae.ci_high)}]")
    parts.append(f"RMSE {_f(c.rmse_mean)}")
    bad = c.runs - c.mae.n
    if bad:
        parts.append(f"crash {c.crashes}/{c.runs}" + (f", other {bad - c.crashes}" if bad - c.crashes else ""))
    return " ".join(parts)


CONDITIONS = ("nominal", "wind", "force", "composite")  # the tables' order (the paper's II, then III)


def layout(cs: list[Cell]) -> dict[str, tuple[list[str], list[str], dict[tuple[str, str], Cell]]]:
    """condition -> (columns, controllers, (controller, column) -> cell), in first-seen order."""
    out: dict[str, tuple[list[str], list[str], dict[tuple[str, str], Cell]]] = {}
    for c in cs:
        cols, rows, grid = out.setdefault(c.condition, ([], [], {}))
        if c.column not in cols:
            cols.append(c.column)
        if c.controller not in rows:
            rows.append(c.controller)
        grid[(c.controller, c.column)] = c
    order = {c: i for i, c in enumerate(CONDITIONS)}
    return dict(sorted(out.items(), key=lambda kv: order.get(kv[0], len(order))))


def column_labels(cols: list[str], grid: dict[tuple[str, str], Cell]) -> list[str]:
    """The columns of one condition's table as the paper names them: the trajectory (Circle,
    Lemniscate, Star), then the plant and the sweep values where the suite has several; the
    scenario's name beside it where two columns would read the same."""
    by_col = {c.column: c for c in grid.values()}
    base = []
    for col in cols:
        c = by_col[col]
        name = c.trajectory.capitalize() if c.trajectory else c.scenario
        base.append(name + col[len(c.scenario) :] if col.startswith(c.scenario) else col)
    return [f"{b} ({by_col[col].scenario})" if base.count(b) > 1 else b for b, col in zip(base, cols, strict=True)]


def markdown(records: list[dict[str, Any]]) -> str:
    cs = cells(records)
    n_seeds = sorted({r["seed"] for r in records})
    lines = [
        "# Suite results",
        "",
        f"{len(records)} runs; seeds {', '.join(map(str, n_seeds))}. Cells: MAE (m) mean ± std over the seeds that "
        "flew the whole scenario, [95 % confidence interval of the mean, Student's t; its lower end clipped at 0, "
        "as an MAE is never negative], mean RMSE (m), crashes. **Bold**: the best mean MAE of the column (cells "
        "with no crash or error). Columns: the trajectory (the scenario's name where two share one).",
    ]
    for cond, (cols, rows, grid) in layout(cs).items():
        lines += ["", f"## {cond or 'all'}", "", "| controller | " + " | ".join(column_labels(cols, grid)) + " |",
                  "|---|" + "---|" * len(cols)]  # fmt: skip
        for ctrl in rows:
            texts = [cell_text(grid[(ctrl, c)]) if (ctrl, c) in grid else "" for c in cols]
            lines.append(f"| {ctrl} | " + " | ".join(texts) + " |")
    return "\n".join(lines) + "\n"


CSV_HEADER = ("condition", "column", "controller", "runs", "ok_runs", "crashes", "errors", "other_stops", "mae_mean_m",
              "mae_std_m", "mae_ci95_low_m", "mae_ci95_high_m", "rmse_mean_m", "best")  # fmt: skip


def write_tables(out_dir: Path, records: list[dict[str, Any]]) -> None:
    (out_dir / "table.md").write_text(markdown(records))
    with (out_dir / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        for c in cells(records):
            w.writerow([c.condition, c.column, c.controller, c.runs, c.mae.n, c.crashes, c.errors, c.incomplete,
                        *(f"{x:.6g}" if math.isfinite(x) else "" for x in
                          (c.mae.mean, c.mae.std, c.mae.ci_low, c.mae.ci_high, c.rmse_mean)),
                        int(c.best)])  # fmt: skip
