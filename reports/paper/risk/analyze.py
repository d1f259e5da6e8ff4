"""The risk sweep's tables and the pre-registered decision (reports/paper/risk/PREREGISTRATION.md),
from suite folders' runs (each run's summary.json and trajectory.csv).

Usage: python reports/paper/risk/analyze.py SUITE_DIR [SUITE_DIR ...]

Each run is put in an arm by what it swept: `controller.gamma` (the gamma arms, L = 20),
`controller.rollouts` = 1 (the L = 1 arm, gamma 0), `constraints.floor_m` / `constraints.tube_m`
(the fixed-margin arm, gamma 0). Every flight is judged against its scenario FILE's constraint
(scenarios/paper/risk/<name>.yaml), so the fixed-margin arm, flown with the constraint moved
inward, is judged on the original one (from its trajectory.csv, as harness.metrics.violations
counts: ticks past the line times the control period)."""

from __future__ import annotations

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy import stats

ROOT = Path(__file__).resolve().parents[3]
RISK = ROOT / "scenarios" / "paper" / "risk"
GAMMAS = (0.1, 0.5, 2.0)
ALPHA = 0.05
MAE_TOLERANCE = 0.20  # a gamma "better" by violations may cost at most 20 % of gamma 0's MAE


def constraint_of(scenario: str) -> dict[str, float]:
    """The scenario file's constraints block (the original line every arm is judged on)."""
    for f in RISK.glob("*.yaml"):
        doc = yaml.safe_load(f.read_text())
        if doc["name"] == scenario:
            return dict(doc["constraints"])
    raise SystemExit(f"error: no scenario named {scenario} in {RISK}")


def judge(run: Path, c: dict[str, float]) -> dict[str, float]:
    """Violation time (s), depth integral (m s), depth max (m) and the mean clearance (m, positive
    inside) against the constraint c, from the run's trajectory.csv."""
    with (run / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t_s"]) for r in rows])
    p = np.array([[float(r["x_m"]), float(r["y_m"]), float(r["z_m"])] for r in rows])
    ref = np.array([[float(r["x_ref_m"]), float(r["y_ref_m"]), float(r["z_ref_m"])] for r in rows])
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    floor = c.get("floor_m")
    past = floor - p[:, 2] if floor is not None else np.linalg.norm(p - ref, axis=1) - c["tube_m"]
    d = np.maximum(np.where(np.isfinite(past), past, 0.0), 0.0)
    return {"time_s": float(np.count_nonzero(d > 0) * dt), "depth_integral_m_s": float(d.sum() * dt),
            "depth_max_m": float(d.max()) if d.size else 0.0, "clearance_m": float(np.nanmean(-past))}  # fmt: skip


def arm_of(s: dict[str, Any]) -> str:
    sw = s.get("sweep") or {}
    if "controller.rollouts" in sw:
        return f"L={int(float(sw['controller.rollouts']))}"
    if "constraints.floor_m" in sw or "constraints.tube_m" in sw:
        return "margin"
    gamma = f"gamma={float(sw.get('controller.gamma', s['controller_info'].get('gamma', 0.0))):g}"
    return f"{sw['controller.cost_scale']}:{gamma}" if "controller.cost_scale" in sw else gamma


def load(suites: list[Path]) -> dict[str, dict[str, dict[int, dict[str, Any]]]]:
    """scenario -> arm -> seed -> the run's record (crashed, MAE, the judged violations)."""
    out: dict[str, dict[str, dict[int, dict[str, Any]]]] = defaultdict(lambda: defaultdict(dict))
    for suite in suites:
        for f in sorted((suite / "runs").glob("*/summary.json")):
            s = json.loads(f.read_text())
            c = constraint_of(s["scenario"])
            rec = {"crashed": bool(s["crashed"]), "mae_m": float(s["mae_m"]), **judge(f.parent, c)}
            out[s["scenario"]][arm_of(s)][int(s["seed"])] = rec
    return out


def wilcoxon_p(d: np.ndarray) -> float | None:
    """Two-sided Wilcoxon signed-rank p on paired differences; None with fewer than 6 nonzero."""
    nz = d[d != 0]
    if len(nz) < 6:
        return None
    return float(stats.wilcoxon(nz, zero_method="wilcox").pvalue)


def mcnemar_p(a: list[bool], b: list[bool]) -> float:
    """Exact two-sided McNemar p on paired crash outcomes (binomial on the discordant pairs)."""
    n01 = sum(1 for x, y in zip(a, b, strict=True) if not x and y)
    n10 = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    n = n01 + n10
    return 1.0 if n == 0 else float(stats.binomtest(n01, n, 0.5).pvalue)


def holm(ps: dict[Any, float | None]) -> dict[Any, float | None]:
    """Holm-Bonferroni adjusted p-values (None stays None, and does not count)."""
    items = sorted(((p, k) for k, p in ps.items() if p is not None), key=lambda x: x[0])
    m, out, running = len(items), {k: None for k in ps}, 0.0
    for i, (p, k) in enumerate(items):
        running = max(running, min(1.0, (m - i) * p))
        out[k] = running
    return out


def paired(base: dict[int, dict[str, Any]], arm: dict[int, dict[str, Any]], key: str) -> np.ndarray:
    seeds = sorted(set(base) & set(arm))
    return np.array([arm[s][key] - base[s][key] for s in seeds])


def pair_line(label: str, base: dict[int, dict[str, Any]], arm: dict[int, dict[str, Any]]) -> str:
    """One paired comparison outside the rule: violation time, crashes and MAE of arm against
    base over their common seeds, with unadjusted Wilcoxon p-values."""
    seeds = sorted(set(base) & set(arm))
    dv, dm = paired(base, arm, "time_s"), paired(base, arm, "mae_m")
    pv, pm = wilcoxon_p(dv), wilcoxon_p(dm)
    crash_diff = sum(arm[s]["crashed"] for s in seeds) - sum(base[s]["crashed"] for s in seeds)
    return (f"- {label}, {len(seeds)} seeds: violation time {dv.mean():+.3f} s (unadjusted p = "
            f"{'n/a' if pv is None else f'{pv:.2g}'}), crashes {crash_diff:+d}, MAE {dm.mean() * 1e3:+.2f} mm "
            f"(p = {'n/a' if pm is None else f'{pm:.2g}'})")  # fmt: skip


def cell(rs: dict[int, dict[str, Any]]) -> str:
    v = np.array([r["time_s"] for r in rs.values()])
    dep = np.array([r["depth_integral_m_s"] for r in rs.values()])
    dmax = np.array([r["depth_max_m"] for r in rs.values()])
    mae = np.array([r["mae_m"] for r in rs.values() if not r["crashed"]])
    crashes = sum(r["crashed"] for r in rs.values())
    clear = np.mean([r["clearance_m"] for r in rs.values()])
    mae_s = f"{mae.mean():.4f} ± {mae.std(ddof=1):.4f}" if len(mae) > 1 else "-"
    return (f"| {len(rs)} | {crashes} | {v.mean():.3f} ± {v.std(ddof=1) if len(v) > 1 else 0:.3f} | "
            f"{dep.mean() * 1e3:.3f} | {dmax.mean() * 1e3:.1f} | {clear * 1e3:.1f} | {mae_s} |")  # fmt: skip


def main(suites: list[Path]) -> None:
    data = load(suites)
    verdicts: dict[str, dict[float, str]] = {}
    raw_p: dict[tuple[str, float], float | None] = {}
    for sc in sorted(data):
        for g in GAMMAS:
            if "gamma=0" in data[sc] and f"gamma={g:g}" in data[sc]:
                key = "time_s"
                d = paired(data[sc]["gamma=0"], data[sc][f"gamma={g:g}"], "time_s")
                if not np.any(d):  # no violation time differs: the depth decides, then the MAE
                    key = "depth_integral_m_s"
                    d = paired(data[sc]["gamma=0"], data[sc][f"gamma={g:g}"], key)
                raw_p[(sc, g)] = wilcoxon_p(d)
    adj = holm(raw_p)
    for sc in sorted(data):
        arms = data[sc]
        print(f"\n## {sc}\n")
        print(
            "| arm | flights | crashes | violation time (s) mean ± std | depth integral (mm s) | depth max (mm) "
            "| mean clearance (mm) | MAE (m) mean ± std |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for arm in sorted(arms, key=lambda a: (a.split("=")[0], a)):
            print(f"| {arm} " + cell(arms[arm]))
        if "gamma=0" not in arms:
            continue
        base = arms["gamma=0"]
        verdicts[sc] = {}
        print()
        for g in GAMMAS:
            a = arms.get(f"gamma={g:g}")
            if not a:
                continue
            seeds = sorted(set(base) & set(a))
            dv = paired(base, a, "time_s")
            dd = paired(base, a, "depth_integral_m_s")
            dm = paired(base, a, "mae_m")
            p_mae = wilcoxon_p(dm)
            p_c = mcnemar_p([base[s]["crashed"] for s in seeds], [a[s]["crashed"] for s in seeds])
            crash_diff = sum(a[s]["crashed"] for s in seeds) - sum(base[s]["crashed"] for s in seeds)
            p = adj.get((sc, g))
            lead = dv if np.any(dv) else dd
            mae0 = np.mean([base[s]["mae_m"] for s in seeds])
            mae_worse = dm.mean() > MAE_TOLERANCE * mae0 and p_mae is not None and p_mae < ALPHA
            if (p is not None and p < ALPHA and lead.mean() > 0) or (crash_diff > 0 and p_c < ALPHA) or mae_worse:
                v = "worse"
            elif (p is not None and p < ALPHA and lead.mean() < 0 and crash_diff <= 0
                  and dm.mean() <= MAE_TOLERANCE * mae0):  # fmt: skip
                v = "better"
            elif not np.any(dv) and not np.any(dd) and p_mae is not None and p_mae < ALPHA:
                v = "better (MAE only)" if dm.mean() < 0 else "worse"
            else:
                v = "no evidence"
            verdicts[sc][g] = v
            ptxt = "n/a (fewer than 6 seeds differ)" if p is None else f"{p:.3g}"
            print(
                f"- gamma {g:g} vs 0 over {len(seeds)} seeds: violation time {dv.mean():+.3f} s, depth integral "
                f"{dd.mean() * 1e3:+.3f} mm s (Holm-adjusted Wilcoxon p = {ptxt}); crashes {crash_diff:+d} "
                f"(McNemar p = {p_c:.2g}); MAE {dm.mean() * 1e3:+.2f} mm (p = "
                f"{'n/a' if p_mae is None else f'{p_mae:.2g}'}): **{v}**"
            )
        extra = sorted(float(a.split("=")[1]) for a in arms if a.startswith("gamma=")
                       and float(a.split("=")[1]) not in (0.0, *GAMMAS))  # fmt: skip
        for prefix in sorted({a.split(":")[0] for a in arms if ":" in a}):  # another cost scale, flown after
            b0 = arms.get(f"{prefix}:gamma=0", {})
            for a_name in sorted(a for a in arms if a.startswith(f"{prefix}:") and a != f"{prefix}:gamma=0"):
                print(pair_line(f"exploratory, not pre-registered: {a_name} vs {prefix}:gamma=0", b0, arms[a_name]))
        for g in extra:  # flown after the sweep: reported apart, no part of the rule
            print(pair_line(f"exploratory, not pre-registered: gamma {g:g} vs 0", base, arms[f"gamma={g:g}"]))
        others = (
            ("L=1", "L = 1 against L = 20 at gamma 0"),
            ("margin", "gamma 0 with the constraint moved inward by the best gamma's mean extra clearance"),
        )
        for other, label in others:
            if arms.get(other):
                ref_arm = "gamma=0" if other == "L=1" else best_gamma(arms)
                print(pair_line(f"{label} (against {ref_arm})", arms.get(ref_arm, {}), arms[other]))
    print("\n## The decision rule (PREREGISTRATION.md)\n")
    for g in GAMMAS:
        vs = [verdicts[sc].get(g, "not flown") for sc in sorted(verdicts)]
        better = sum(v.startswith("better") and "MAE" not in v for v in vs)
        worse = sum(v == "worse" for v in vs)
        q = "qualifies" if better >= 2 and worse == 0 else "does not qualify"
        print(
            f"- gamma {g:g}: {', '.join(f'{sc} {v}' for sc, v in zip(sorted(verdicts), vs, strict=True))}; "
            f"better on {better}, worse on {worse}: {q}"
        )


def best_gamma(arms: dict[str, dict[int, dict[str, Any]]]) -> str:
    """The gamma arm (> 0) with the lowest mean violation time (ties: the lower gamma)."""
    cands = [(np.mean([r["time_s"] for r in arms[f"gamma={g:g}"].values()]), g)
             for g in GAMMAS if f"gamma={g:g}" in arms]  # fmt: skip
    return f"gamma={min(cands)[1]:g}" if cands else "gamma=0.5"


def margin_of(suites: list[Path], scenario: str) -> float:
    """The fixed-margin arm's shift: the best gamma's mean clearance minus gamma 0's (m)."""
    arms = load(suites)[scenario]
    g = best_gamma(arms)
    return float(np.mean([r["clearance_m"] for r in arms[g].values()]) -
                 np.mean([r["clearance_m"] for r in arms["gamma=0"].values()]))  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--margin":
        print(f"{margin_of([Path(p) for p in sys.argv[3:]], sys.argv[2]):.4f}")
    else:
        main([Path(p) for p in sys.argv[1:]])
