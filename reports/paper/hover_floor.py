"""The hover over a floor (scenarios/paper/ablations/hover_floor.yaml): per run the controller,
what it swept, its height averaged over the flight's last second, and its MAE.

Usage: python reports/paper/hover_floor.py SUITE_DIR [SUITE_DIR ...]"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np


def main(suites: list[Path]) -> None:
    print("| controller | sweep | z over the last second (m) | MAE (m) |")
    print("|---|---|---|---|")
    for suite in suites:
        for f in sorted((suite / "runs").glob("*/summary.json")):
            s = json.loads(f.read_text())
            with (f.parent / "trajectory.csv").open() as fh:
                rows = [(float(r["t_s"]), float(r["z_m"])) for r in csv.DictReader(fh)]
            t, z = np.array(rows).T
            last = z[t >= t[-1] - 1.0].mean()
            sweep = ", ".join(f"{k}={v}" for k, v in (s.get("sweep") or {}).items()) or "-"
            print(f"| {s['controller']} | {sweep} | {last:.3f} | {s['mae_m']:.4f} |")


if __name__ == "__main__":
    main([Path(p) for p in sys.argv[1:]])
