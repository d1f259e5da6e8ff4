"""The gamma sweep's table (Fig. 7) from a suite's runs (each run's summary.json): per gamma the
MAE mean ± std [95 % CI of the mean, Student's t], mean RMSE, crashes, and how often the variance
term changed the chosen sample; then each gamma > 0 against gamma = 0 paired over the same seeds
(mean ± std of the MAE difference, a one-sample t-test, on how many seeds it was worse).
Usage: python reports/paper/gamma.py SUITE_DIR (a suite run with --sweep controller.gamma=...)"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats


def main(suite: Path) -> None:
    runs: dict[float, list[dict[str, object]]] = defaultdict(list)
    for f in sorted((suite / "runs").glob("*/summary.json")):
        s = json.loads(f.read_text())
        runs[float(s["sweep"]["controller.gamma"])].append(s)
    print("| gamma | MAE (m) | RMSE (m) | crashes | steps where the variance term changed the chosen sample |")
    print("|---|---|---|---|---|")
    for g in sorted(runs):
        rs = runs[g]
        mae = np.array([float(r["mae_m"]) for r in rs if not r["crashed"]])  # type: ignore[arg-type]
        rmse = np.mean([float(r["rmse_m"]) for r in rs if not r["crashed"]])  # type: ignore[arg-type]
        changed = np.mean([float(r["controller_info"]["samples"]["variance_changed_frac"]) for r in rs])  # type: ignore[index]
        half = stats.t.ppf(0.975, len(mae) - 1) * mae.std(ddof=1) / np.sqrt(len(mae))
        crashes = sum(bool(r["crashed"]) for r in rs)
        print(f"| {g:g} | {mae.mean():.4f} ± {mae.std(ddof=1):.4f} [{mae.mean() - half:.4f}, {mae.mean() + half:.4f}] "
              f"| {rmse:.4f} | {crashes} of {len(rs)} | {changed:.3f} |")
    if 0.0 not in runs:
        return
    base = {r["seed"]: float(r["mae_m"]) for r in runs[0.0]}  # type: ignore[arg-type]
    print()
    for g in sorted(runs):
        if g == 0.0:
            continue
        d = np.array([float(r["mae_m"]) - base[r["seed"]] for r in runs[g] if r["seed"] in base])  # type: ignore[arg-type]
        p = stats.ttest_1samp(d, 0.0).pvalue
        print(f"gamma {g:g} against 0, paired over {len(d)} seeds: MAE {d.mean() * 1e3:+.3f} ± "
              f"{d.std(ddof=1) * 1e3:.3f} mm, p = {p:.2g}, worse on {int((d > 0).sum())} of {len(d)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
