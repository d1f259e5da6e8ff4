"""The paper cells' Monte Carlo at 1,000 seeds (runs.csv.gz, one row a run, from the three suites'
results.jsonl) as one table, with the suite's own cell statistics (harness.suite.table.cells): per
cell and controller the crash count with its Wilson 95 % interval, the MAE's mean ± std and p5 /
p50 / p95 over the completed flights, and the correlation of neighbouring seeds' MAE ranks
(Cell.seed_corr; about 0 ± 1/sqrt(n) for independent runs).

    python reports/batch/montecarlo_gpu/summarize.py
"""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

from harness.suite.table import cells, percent_interval

HERE = Path(__file__).parent
CELLS = [f"{t}_{c}" for c in ("nominal", "wind", "composite") for t in ("circle", "lemniscate", "star")]


def records() -> list[dict[str, object]]:
    """runs.csv.gz's rows as the suite's records (the fields cells() reads)."""
    with gzip.open(HERE / "runs.csv.gz", "rt") as f:
        return [{"scenario": r["scenario"], "condition": r["condition"], "controller": r["controller"],
                 "plant": r["plant"], "seed": int(r["seed"]), "status": "ok", "completed": r["completed"] == "True",
                 "crashed": r["crashed"] == "True", "exit_status": r["exit_status"], "mae_m": float(r["mae_m"]),
                 "rmse_m": float(r["rmse_m"])} for r in csv.DictReader(f)]  # fmt: skip


def main() -> None:
    by = {(c.scenario, c.controller): c for c in cells(records())}
    print("| cell | controller | crashed | 95 % CI | MAE mean ± std (m) | p5 / p50 / p95 (m) | corr(s, s + 1) |")
    print("|---|---|---|---|---|---|---|")
    for cell in CELLS:
        for ctrl in ("mppi", "l1_mppi", "sa_mppi"):
            c = by[(cell, ctrl)]
            q = c.mae_quantiles
            print(f"| {cell.replace('_', ', ')} | {ctrl} | {c.crashes} / {c.flown} | {percent_interval(*c.crash_ci)} "
                  f"| {c.mae.mean:.4f} ± {c.mae.std:.4f} | {q['p5']:.4f} / {q['median']:.4f} / {q['p95']:.4f} "
                  f"| {c.seed_corr:+.2f} |")


if __name__ == "__main__":
    main()
