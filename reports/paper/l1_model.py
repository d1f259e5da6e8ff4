"""The control rows of the paper table (issue 25, item 5): l1_mpc and l1_mppi with `l1: model`
(the L1 estimate in the predictions) beside the cited variants (`l1: input`, the augmentation after
the optimizer, reports/paper/table.csv) and sa_mppi (whose estimate is in its model), over the same
10 seeds a cell.

Usage: python reports/paper/l1_model.py SUITE_DIR   (a suite of scenarios/paper with
--controllers l1_mpc,l1_mppi --sweep controller.l1=model --seeds 10)

Prints markdown: per cell the MAE mean ± std (crashes) of each row, and Welch's t-test of
`l1: model` against `l1: input` for each controller (the input rows' runs are not kept, only their
mean and std: the test is on those, not paired)."""

from __future__ import annotations

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats

HERE = Path(__file__).resolve().parent
CELLS = ("circle_nominal", "lemniscate_nominal", "star_nominal", "circle_wind", "lemniscate_wind", "star_wind",
         "circle_composite", "lemniscate_composite", "star_composite")  # fmt: skip


def main(suite: Path) -> None:
    model: dict[tuple[str, str], list[float]] = defaultdict(list)
    crashes: dict[tuple[str, str], int] = defaultdict(int)
    for line in (suite / "results.jsonl").read_text().splitlines():
        r = json.loads(line)
        key = (r["scenario"], r["controller"])
        if r["exit_status"] == "completed" and not r["crashed"]:
            model[key].append(float(r["mae_m"]))
        else:
            crashes[key] += 1
    table: dict[tuple[str, str], tuple[float, float, int, int]] = {}
    with (HERE / "table.csv").open() as fh:
        for row in csv.DictReader(fh):
            table[(row["column"], row["controller"])] = (float(row["mae_mean_m"]), float(row["mae_std_m"]),
                                                         int(row["ok_runs"]), int(row["crashes"]))  # fmt: skip
    print("| cell | l1_mpc input | l1_mpc model | l1_mppi input | l1_mppi model | sa_mppi (model, guided) |")
    print("|---|---|---|---|---|---|")
    tests: list[str] = []
    for cell in CELLS:
        cols = []
        for ctl in ("l1_mpc", "l1_mppi"):
            m, s, n, c = table[(cell, ctl)]
            cols.append(f"{m:.4f} ± {s:.4f}" + (f" ({c} crashed)" if c else ""))
            x = np.array(model.get((cell, ctl), []))
            if len(x) > 1:
                cols.append(f"{x.mean():.4f} ± {x.std(ddof=1):.4f}" + (f" ({crashes[(cell, ctl)]} crashed)"
                                                                     if crashes[(cell, ctl)] else ""))  # fmt: skip
                t = stats.ttest_ind_from_stats(x.mean(), x.std(ddof=1), len(x), m, s, n, equal_var=False)
                tests.append(f"- {cell}, {ctl}: model - input {1e3 * (x.mean() - m):+.1f} mm "
                             f"({100 * (x.mean() - m) / m:+.0f} %), Welch p = {t.pvalue:.2g}")  # fmt: skip
            else:
                cols.append("-")
        m, s, _, c = table[(cell, "sa_mppi")]
        cols.append(f"{m:.4f} ± {s:.4f}")
        print(f"| {cell} | " + " | ".join(cols) + " |")
    print()
    print("\n".join(tests))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
