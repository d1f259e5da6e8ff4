"""Aggregate what the importance weights did in a suite's runs (from each run's summary.json):
median ESS as a fraction of K, where the winning sample came from, and how often the variance
term changed the choice, per controller. Usage: python reports/paper/summarize.py SUITE_DIR"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def main(suite: Path) -> None:
    rows: dict[str, list[dict[str, object]]] = defaultdict(list)
    for f in sorted((suite / "runs").glob("*/summary.json")):
        s = json.loads(f.read_text())
        samples = (s.get("controller_info") or {}).get("samples")
        if samples:
            rows[str(s["controller"])].append(samples)
    print("| controller | runs | median ESS / K (median over runs) | p10-p90 of the runs' medians | winner: plan k=0 | "
          "previous k=1 | noisy around plan | noisy around nominal | variance term changed the choice |")
    print("|---|---|---|---|---|---|---|---|---|")
    for ctrl, rs in sorted(rows.items()):
        frac = np.array([float(r["ess_frac_median"]) for r in rs])  # type: ignore[arg-type]
        origin = {k: np.mean([float(r["winner_origin"][k]) for r in rs]) for k in rs[0]["winner_origin"]}  # type: ignore[index]
        changed = np.mean([float(r["variance_changed_frac"]) for r in rs])  # type: ignore[arg-type]
        spread = f"{np.percentile(frac, 10):.3f}-{np.percentile(frac, 90):.3f}"
        print(f"| {ctrl} | {len(rs)} | {np.median(frac):.3f} | {spread} | "
              f"{origin['guided_plan']:.2f} | {origin['nominal']:.2f} | {origin['noisy_guided']:.2f} | "
              f"{origin['noisy_nominal']:.2f} | {changed:.3f} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
