"""The paper's nine cells under the paper rig beside the ideal rig and the paper's Tables II/III,
and each controller's delay margin, from two suites' results.jsonl:

    python reports/paper/rig_compare.py reports/suites/paper10_rig reports/suites/delay1

Prints markdown: the MAE table (mean +- std over the seeds, crashes), the ordering per cell under
each rig, and the delay margins (the smallest swept latency at which a controller's MAE exceeds
twice its zero-latency MAE, or it crashes; "> max" where none does)."""

from __future__ import annotations

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CONTROLLERS = ("mppi", "l1_mppi", "l1_mpc", "sa_mppi")
PAPER = {  # the paper's Tables II/III, MAE in m: MPPI / L1-MPPI / L1-MPC / SA-MPPI (None: crashed)
    "circle_nominal": (0.077, 0.079, 0.073, 0.066), "lemniscate_nominal": (0.079, 0.079, 0.076, 0.069),
    "star_nominal": (0.179, 0.173, 0.171, 0.167), "circle_wind": (0.187, 0.185, 0.221, 0.099),
    "lemniscate_wind": (0.170, 0.162, 0.201, 0.089), "star_wind": (0.237, 0.233, 0.260, 0.172),
    "circle_composite": (0.364, 0.197, 0.235, 0.137), "lemniscate_composite": (0.361, 0.174, 0.212, 0.116),
    "star_composite": (None, 0.219, 0.248, 0.185),
}  # fmt: skip
CELLS = tuple(PAPER)


def records(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines() if line.strip()]


def ideal_table() -> dict[tuple[str, str], tuple[float, float]]:
    """reports/paper/table.csv (the ideal rig's suite): (cell, controller) -> (mean, std)."""
    out = {}
    with (HERE / "table.csv").open() as f:
        for row in csv.DictReader(f):
            out[(row["column"], row["controller"])] = (float(row["mae_mean_m"]), float(row["mae_std_m"]))
    return out


def rig_table(recs: list[dict]) -> dict[tuple[str, str], tuple[float, float, int, int]]:
    """(cell, controller) -> (mean, std over the runs that completed, runs, crashes)."""
    by: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in recs:
        by[(r["scenario"], r["controller"])].append(r)
    out = {}
    for key, rs in by.items():
        ok = [r["mae_m"] for r in rs if r.get("completed") and not r.get("crashed")]
        crashes = sum(bool(r.get("crashed")) or not r.get("completed") for r in rs)
        out[key] = (float(np.mean(ok)) if ok else float("nan"), float(np.std(ok)) if ok else float("nan"),
                    len(rs), crashes)  # fmt: skip
    return out


def order(values: dict[str, float]) -> str:
    return " < ".join(c for c, _ in sorted(values.items(), key=lambda kv: kv[1]))


def margins(recs: list[dict]) -> dict[tuple[str, str], str]:
    """(cell, controller) -> the delay margin, s."""
    by: dict[tuple[str, str], dict[float, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in recs:
        by[(r["scenario"], r["controller"])][float(r["sweep"]["rig.state.latency_s"])].append(r)
    out = {}
    for key, per in by.items():
        lats = sorted(per)
        zero = np.mean([r["mae_m"] for r in per[lats[0]]])
        found = "> " + f"{lats[-1]:g}"
        for lat in lats[1:]:
            rs = per[lat]
            bad = any(r.get("crashed") or not r.get("completed") for r in rs)
            if bad or np.mean([r["mae_m"] for r in rs]) > 2 * zero:
                found = f"{lat:g}" + (" (crash)" if bad else "")
                break
        out[key] = found
    return out


def main(rig_dir: Path, delay_dir: Path | None) -> None:
    ideal, rig = ideal_table(), rig_table(records(rig_dir))
    head = " | ".join(f"{c} ideal / paper rig" for c in CONTROLLERS)
    print(f"| cell | {head} | paper (MPPI / L1-MPPI / L1-MPC / SA-MPPI) |")
    print("|---|" + "---|" * (len(CONTROLLERS) + 1))
    for cell in CELLS:
        parts = []
        for c in CONTROLLERS:
            i = ideal.get((cell, c))
            m = rig.get((cell, c))
            ri = f"{i[0]:.3f}" if i else "-"
            rr = "-" if m is None else f"{m[0]:.3f} ± {m[1]:.3f}" + (f" ({m[3]} of {m[2]} crashed)" if m[3] else "")
            parts.append(f"{ri} / {rr}")
        paper = " / ".join("crash" if v is None else f"{v:.3f}" for v in PAPER[cell])
        print(f"| {cell} | " + " | ".join(parts) + f" | {paper} |")
    print()
    print("| cell | ordering, ideal rig | ordering, paper rig | the paper's |")
    print("|---|---|---|---|")
    for cell in CELLS:
        oi = order({c: ideal[(cell, c)][0] for c in CONTROLLERS if (cell, c) in ideal})
        orr = order({c: rig[(cell, c)][0] for c in CONTROLLERS if (cell, c) in rig})
        op = order({c: (v if v is not None else np.inf) for c, v in zip(CONTROLLERS, PAPER[cell], strict=True)})
        print(f"| {cell} | {oi} | {orr} | {op} |")
    if delay_dir is not None:
        mg = margins(records(delay_dir))
        print()
        print("| cell | " + " | ".join(CONTROLLERS) + " |")
        print("|---|" + "---|" * len(CONTROLLERS))
        for cell in CELLS:
            print(f"| {cell} | " + " | ".join(mg.get((cell, c), "-") for c in CONTROLLERS) + " |")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else None)
