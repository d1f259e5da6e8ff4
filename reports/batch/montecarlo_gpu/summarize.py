"""The paper cells' Monte Carlo at 1,000 seeds (runs.csv.gz, one row a run, from the three suites'
results.jsonl) as one table: per cell and controller the crash count with its Wilson 95 % interval,
the MAE's mean ± std, p5 / p50 / p95 over the completed flights, and the correlation of the MAEs of
consecutive seeds (s, s + 1): near 0 for independent runs.

    python reports/batch/montecarlo_gpu/summarize.py
"""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import numpy as np

from harness.core.stats import wilson_interval

HERE = Path(__file__).parent
CONTROLLERS = ("mppi", "l1_mppi", "sa_mppi")
CELLS = [f"{t}_{c}" for c in ("nominal", "wind", "composite") for t in ("circle", "lemniscate", "star")]


def main() -> None:
    with gzip.open(HERE / "runs.csv.gz", "rt") as f:
        rows = list(csv.DictReader(f))
    print("| cell | controller | crashed | 95 % CI | MAE mean ± std (m) | p5 / p50 / p95 (m) | corr(s, s + 1) |")
    print("|---|---|---|---|---|---|---|")
    for cell in CELLS:
        for ctrl in CONTROLLERS:
            runs = sorted((r for r in rows if r["scenario"] == cell and r["controller"] == ctrl),
                          key=lambda r: int(r["seed"]))  # fmt: skip
            crashed = sum(r["crashed"] == "True" for r in runs)
            lo, hi = wilson_interval(crashed, len(runs))
            mae = np.array([float(r["mae_m"]) for r in runs if r["completed"] == "True"])
            p5, p50, p95 = np.percentile(mae, [5, 50, 95])
            x = mae - mae.mean()  # (all completed here: every seed in order)
            lag1 = float(np.dot(x[:-1], x[1:]) / np.dot(x, x))
            print(f"| {cell.replace('_', ', ')} | {ctrl} | {crashed} / {len(runs)} | {100 * lo:.3g}-{100 * hi:.3g} % "
                  f"| {mae.mean():.4f} ± {mae.std(ddof=1):.4f} | {p5:.4f} / {p50:.4f} / {p95:.4f} | {lag1:+.2f} |")


if __name__ == "__main__":
    main()
