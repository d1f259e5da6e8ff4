"""table.md and table.csv: the suite's results laid out like the paper's Tables II and III.

One table per condition (nominal, wind, composite, ...): rows are controllers, columns the
scenarios (with the plant and the sweep values when the suite has several), headed with their
trajectory as the paper heads them (Circle, Lemniscate, Star). A cell is the MAE mean +- std over
the seeds that flew the whole scenario, the 95 % confidence interval of that mean (Student's t,
its lower end clipped at 0), the mean RMSE and the crash count; the best mean MAE of a column (among the
cells with no crash and no error) is marked. A second table per condition holds the Monte Carlo
statements of each cell: the crash rate over the runs flown with its 95 % Wilson score interval,
and the MAE quantiles (p5, p50, p95) over the flights that completed. Pure functions of the
records, except the writers.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.core.stats import percentiles, wilson_interval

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
    maes: tuple[float, ...] = ()  # the MAE of each flight that completed (what `mae` summarizes), in seed order

    @property
    def flown(self) -> int:
        """The runs that flew (a run that raised before or outside its flight did not)."""
        return self.runs - self.errors

    @property
    def crash_ci(self) -> tuple[float, float]:
        """The 95 % Wilson score interval of the crash rate crashes / flown ((nan, nan): none flown)."""
        return wilson_interval(self.crashes, self.flown)

    @property
    def mae_quantiles(self) -> dict[str, float | None]:
        """{'p5', 'median', 'p95'}: the MAE quantiles over the flights that completed (linear
        interpolation between order statistics; None where none completed)."""
        return percentiles(self.maes, QUANTILES)


    @property
    def seed_corr(self) -> float:
        """The correlation of the MAEs' ranks of neighbouring seeds (lag 1 in seed order, over the
        flights that completed; nan below SEED_CORR_MIN of them): about 0 +- 1/sqrt(n) for
        independent runs. Well above that the seeds share randomness, and every interval assumes
        they do not. Ranks, not the MAEs: two neighbouring outliers of a heavy tail alone would
        give the MAEs a correlation of 0.5. (Randomness shared by every seed alike shows in no
        lag: no flag is not a proof of independence.)"""
        n = len(self.maes)
        if n < SEED_CORR_MIN:
            return math.nan
        rank = [0.0] * n
        for r, i in enumerate(sorted(range(n), key=self.maes.__getitem__)):
            rank[i] = float(r)
        mean = (n - 1) / 2.0
        x = [v - mean for v in rank]
        var = sum(v * v for v in x)
        return sum(a * b for a, b in itertools.pairwise(x)) / var if var > 0 else math.nan

    @property
    def seeds_dependent(self) -> bool:
        """seed_corr above SEED_CORR_SIGMAS / sqrt(n): independent runs pass 4 sigma about 3 times in
        100,000 cells."""
        c = self.seed_corr
        return math.isfinite(c) and c > SEED_CORR_SIGMAS / math.sqrt(len(self.maes))


QUANTILES = (5, 50, 95)  # the MAE quantiles of a cell, in percent
SEED_CORR_MIN = 20  # completed flights a cell needs before its seeds' correlation is judged
SEED_CORR_SIGMAS = 4.0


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
        ok = sorted((r for r in ok if r.get("exit_status") == "completed"), key=lambda r: r.get("seed") or 0)
        crashes = sum(bool(r.get("crashed")) for r in rs)
        errors = sum(r.get("status") == "error" for r in rs)
        maes = [float(r["mae_m"]) for r in ok if r.get("mae_m") is not None]
        rmses = [float(r["rmse_m"]) for r in ok if r.get("rmse_m") is not None]
        out.append(Cell(cond, col, ctrl, len(rs), crashes, errors, len(rs) - len(ok) - crashes - errors,
                        mean_std_ci(maes, floor=0.0), sum(rmses) / len(rmses) if rmses else float("nan"),
                        scenario=rs[0]["scenario"], trajectory=str(rs[0].get("trajectory") or ""),
                        maes=tuple(maes)))  # fmt: skip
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


def seed_ranges(seeds: list[int]) -> str:
    """Sorted seeds as runs of consecutive ones: [1, 2, 3, 7, 9, 10] -> '1-3, 7, 9-10'."""
    runs: list[list[int]] = []
    for s in sorted(set(seeds)):
        if runs and s == runs[-1][-1] + 1:
            runs[-1].append(s)
        else:
            runs.append([s])
    return ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


def percent_interval(low: float, high: float) -> str:
    """A proportion's interval in percent, rounded outward (the text contains the interval), to
    three significant digits of its width: (0, 0.0038268) -> '0-0.383 %'."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "-"
    lo, hi = 100 * low, 100 * high
    digits = max(1, 2 - math.floor(math.log10(hi - lo))) if hi > lo else 1
    scale = 10**digits
    lo_t = "0" if lo == 0 else f"{math.floor(lo * scale + 1e-9) / scale:.{digits}f}"
    hi_t = "100" if hi == 100 else f"{math.ceil(hi * scale - 1e-9) / scale:.{digits}f}"
    return f"{lo_t}-{hi_t} %"


MONTE_CARLO_HEADER = "| column | controller | crashed | 95 % CI | p5 | p50 | p95 | n |"


def monte_carlo_row(label: str, c: Cell) -> str:
    """One row of a condition's second table: crashes / flown, its Wilson interval, the MAE
    quantiles over the completed flights and their count."""
    q = c.mae_quantiles
    qs = [_f(math.nan if v is None else v) for v in (q["p5"], q["median"], q["p95"])]
    crashed = f"{c.crashes} / {c.flown}" if c.flown else "-"
    return " | ".join(["", label, c.controller, crashed, percent_interval(*c.crash_ci), *qs, str(c.mae.n), ""]).strip()


def markdown(records: list[dict[str, Any]]) -> str:
    cs = cells(records)
    lines = [
        "# Suite results",
        "",
        f"{len(records)} runs; seeds {seed_ranges([r['seed'] for r in records])}. Cells: MAE (m) mean ± std over "
        "the seeds that flew the whole scenario, [95 % confidence interval of the mean, Student's t; its lower end "
        "clipped at 0, as an MAE is never negative], mean RMSE (m), crashes. **Bold**: the best mean MAE of the column "
        "(cells with no crash or error). Columns: the trajectory (the scenario's name where two share one).",
        "",
        "Then, per condition, the crash rate and MAE quantiles of each cell: crashed = crashes / runs flown (a run "
        "that raised did not fly), 95 % CI = its Wilson score interval (rounded outward); p5, p50, p95 = MAE (m) "
        "quantiles over the n flights that completed the scenario (crashed and stopped ones are not in them; "
        "linear between order statistics, so with few seeds p5 and p95 lie near the extremes).",
    ]
    laid = layout(cs)
    for cond, (cols, rows, grid) in laid.items():
        lines += ["", f"## {cond or 'all'}", "", "| controller | " + " | ".join(column_labels(cols, grid)) + " |",
                  "|---|" + "---|" * len(cols)]  # fmt: skip
        for ctrl in rows:
            texts = [cell_text(grid[(ctrl, c)]) if (ctrl, c) in grid else "" for c in cols]
            lines.append(f"| {ctrl} | " + " | ".join(texts) + " |")
    for cond, (cols, rows, grid) in laid.items():
        lines += ["", f"## {cond or 'all'}: crash rate and MAE quantiles", "", MONTE_CARLO_HEADER,
                  "|---" * MONTE_CARLO_HEADER.count(" | ") + "|---|"]  # fmt: skip
        labels = dict(zip(cols, column_labels(cols, grid), strict=True))
        for col in cols:
            lines += [monte_carlo_row(labels[col], grid[(ctrl, col)]) for ctrl in rows if (ctrl, col) in grid]
        dependent = [f"{labels[col]} {ctrl}: {grid[(ctrl, col)].seed_corr:+.2f} over {len(grid[(ctrl, col)].maes)}"
                     for col in cols for ctrl in rows if (ctrl, col) in grid and grid[(ctrl, col)].seeds_dependent]
        if dependent:
            lines += ["", "**Seeds not independent**: the MAEs of neighbouring seeds correlate (" + ", ".join(dependent)
                      + "; independent runs: 0 ± 1/sqrt(n)). These cells' intervals and crash bound assume "
                      "independent runs: they are narrower than the data support."]  # fmt: skip
    return "\n".join(lines) + "\n"


CSV_HEADER = ("condition", "column", "controller", "runs", "ok_runs", "crashes", "errors", "other_stops", "mae_mean_m",
              "mae_std_m", "mae_ci95_low_m", "mae_ci95_high_m", "rmse_mean_m", "best", "flown", "crash_rate",
              "crash_rate_ci95_low", "crash_rate_ci95_high", "mae_p5_m", "mae_p50_m", "mae_p95_m",
              "mae_seed_corr")  # fmt: skip


def write_tables(out_dir: Path, records: list[dict[str, Any]]) -> None:
    (out_dir / "table.md").write_text(markdown(records))
    with (out_dir / "table.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        for c in cells(records):
            q = c.mae_quantiles
            rate = c.crashes / c.flown if c.flown else math.nan
            w.writerow([c.condition, c.column, c.controller, c.runs, c.mae.n, c.crashes, c.errors, c.incomplete,
                        *map(_g, (c.mae.mean, c.mae.std, c.mae.ci_low, c.mae.ci_high, c.rmse_mean)), int(c.best),
                        c.flown, *map(_g, (rate, *c.crash_ci, q["p5"], q["median"], q["p95"])),
                        _g(c.seed_corr)])  # fmt: skip


def _g(x: float | None) -> str:
    """A number for table.csv: 6 significant digits, empty where undefined."""
    return f"{x:.6g}" if x is not None and math.isfinite(x) else ""
