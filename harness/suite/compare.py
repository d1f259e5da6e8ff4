"""Compare two runs (folders with summary.json) or two suites (folders with results.jsonl); a run
may also be a PX4 ULog (load_sides: judged as `sampi log` judges it).

Two run folders are compared as one pair, whatever they flew. Two suites are matched by cell
(scenario, controller, plant, sweep values), over the seeds both flew: each metric is the mean
over those seeds. B is worse than A when a judged metric (MAE, RMSE) grows by more than
max(abs, rel * A), when B crashes more often or B has runs that raised; step times are shown,
never judged (wall clock). Plots overlay A and B: the XY path and the error over time.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.suite import results
from harness.suite.matrix import SuiteInputError
from harness.suite.report import COL, load_trajectory

JUDGED = ("mae_m", "rmse_m")
SHOWN = ("max_error_m", "step_median_ms")
MAX_PLOTS = 12


@dataclass(frozen=True)
class Side:
    path: Path
    kind: str  # "run" or "suite"
    records: list[dict[str, Any]]


def load_side(path: Path, flag: str) -> Side:
    if (path / "results.jsonl").is_file():
        return Side(path, "suite", results.read(path / "results.jsonl"))
    if (path / "summary.json").is_file():
        try:
            s = json.loads((path / "summary.json").read_text())
        except json.JSONDecodeError as e:
            raise SuiteInputError([f"{flag} {path}: summary.json is not JSON: {e.msg}"]) from None
        rec = {
            "run_id": path.name, "scenario": s.get("scenario"), "controller": s.get("controller"),
            "plant": s.get("plant"), "seed": s.get("seed"), "sweep": s.get("sweep", {}), "status": "ok",
            "run_dir": ".", **{k: s.get(k) for k in ("mae_m", "rmse_m", "max_error_m", "crashed", "exit_status",
                                                      "step_ms", "passed", "verdict")},
        }  # fmt: skip
        return Side(path, "run", [rec])
    raise SuiteInputError([f"{flag} {path}: neither a run folder (summary.json) nor a suite folder (results.jsonl)"])


def load_sides(path_a: Path, path_b: Path, work_dir: Path) -> tuple[Side, Side]:
    """RUN_A and RUN_B, either of them a PX4 ULog: a ULog is judged as `sampi log` judges it
    (harness.logs) into work_dir/log_a or log_b, against the other side's scenario aligned at the
    log's OFFBOARD start when the other side is a run folder that names one (its t = 0 is the
    run's), else against the log's own setpoints; then compared as a run folder."""
    from harness.logs import LogError
    from harness.logs.commands import is_ulog_path, judge_log_for

    paths = {"RUN_A": path_a, "RUN_B": path_b}
    folders = {}
    for flag, path in paths.items():
        if is_ulog_path(path):
            other = paths["RUN_B" if flag == "RUN_A" else "RUN_A"]
            if (other / "results.jsonl").is_file():
                raise SuiteInputError([f"{flag} {path}: a log compares with a run folder or a log, not a suite folder"])
            try:
                folders[flag] = judge_log_for(path, other, work_dir / f"log_{flag[-1].lower()}")
            except LogError as e:
                raise SuiteInputError([f"{flag} {e}"]) from None
        else:
            folders[flag] = path
    return load_side(folders["RUN_A"], "RUN_A"), load_side(folders["RUN_B"], "RUN_B")


def cell_key(r: dict[str, Any]) -> str:
    sweep = json.dumps(r.get("sweep") or {}, sort_keys=True)
    return f"{r['scenario']} | {r['controller']} | {r['plant']}" + ("" if sweep == "{}" else f" | {sweep}")


def _metric(rs: list[dict[str, Any]], m: str) -> float | None:
    vals = []
    for r in rs:
        v = (r.get("step_ms") or {}).get("median") if m == "step_median_ms" else r.get(m)
        if v is None:
            return None
        vals.append(float(v))
    return sum(vals) / len(vals) if vals else None


@dataclass(frozen=True)
class Row:
    cell: str
    metric: str
    a: float | None
    b: float | None
    verdict: str  # better, same, WORSE, or "-" for metrics that are only shown

    @property
    def diff(self) -> float | None:
        return None if self.a is None or self.b is None else self.b - self.a


@dataclass
class Comparison:
    rows: list[Row]
    pairs: list[tuple[str, dict[str, Any], dict[str, Any]]]  # (cell, record A, record B) to plot
    only_a: list[str]
    only_b: list[str]
    note: str = ""  # a warning to print (two runs of different scenarios)

    @property
    def worse(self) -> bool:
        return any(r.verdict == "WORSE" for r in self.rows)


def _judge(a: float | None, b: float | None, abs_tol: float, rel_tol: float) -> str:
    if a is None and b is None:
        return "same"
    if b is None or not math.isfinite(b):
        return "WORSE"
    if a is None:
        return "better"
    margin = max(abs_tol, rel_tol * abs(a))
    return "WORSE" if b > a + margin else "better" if b < a - margin else "same"


def compare(a: Side, b: Side, abs_tol: float = 0.002, rel_tol: float = 0.05) -> Comparison:
    note = ""
    if a.kind != b.kind:
        raise SuiteInputError([f"RUN_B {b.path}: a {b.kind} folder, but RUN_A {a.path} is a {a.kind} folder"])
    if a.kind == "run":
        ra, rb = a.records[0], b.records[0]
        key = cell_key(ra) if cell_key(ra) == cell_key(rb) else f"{cell_key(ra)} vs {cell_key(rb)}"
        cells = {key: ([ra], [rb])}
        only_a: list[str] = []
        only_b: list[str] = []
        if ra.get("scenario") != rb.get("scenario"):
            note = (f"A flew {ra.get('scenario')} and B flew {rb.get('scenario')}: different scenarios, so the "
                    "numbers are of different flights")  # fmt: skip
    else:
        ga: dict[str, list[dict[str, Any]]] = {}
        gb: dict[str, list[dict[str, Any]]] = {}
        for r in a.records:
            ga.setdefault(cell_key(r), []).append(r)
        for r in b.records:
            gb.setdefault(cell_key(r), []).append(r)
        cells = {}
        for k in ga:
            if k in gb:
                seeds = {r["seed"] for r in ga[k]} & {r["seed"] for r in gb[k]}
                if seeds:
                    cells[k] = ([r for r in ga[k] if r["seed"] in seeds], [r for r in gb[k] if r["seed"] in seeds])
        only_a = sorted(set(ga) - set(cells))
        only_b = sorted(set(gb) - set(cells))
        if not cells:
            raise SuiteInputError([f"RUN_B {b.path}: no cell (scenario, controller, plant, sweep, seed) in common "
                                   f"with RUN_A {a.path}"])  # fmt: skip
    rows: list[Row] = []
    pairs = []
    for key, (ras, rbs) in cells.items():
        for m in JUDGED:
            va, vb = _ok_metric(ras, m), _ok_metric(rbs, m)
            rows.append(Row(key, m, va, vb, _judge(va, vb, abs_tol, rel_tol)))
        ca, cb = sum(bool(r.get("crashed")) for r in ras), sum(bool(r.get("crashed")) for r in rbs)
        rows.append(Row(key, "crashes", ca, cb, "WORSE" if cb > ca else "better" if cb < ca else "same"))
        ea = sum(r.get("status") == "error" for r in ras)
        eb = sum(r.get("status") == "error" for r in rbs)
        rows.append(Row(key, "errors", ea, eb, "WORSE" if eb > ea else "better" if eb < ea else "same"))
        for m in SHOWN:
            rows.append(Row(key, m, _ok_metric(ras, m), _ok_metric(rbs, m), "-"))
        sa = min(ras, key=lambda r: r["seed"])
        sb = next((r for r in rbs if r["seed"] == sa["seed"]), rbs[0])
        pairs.append((key, sa, sb))
    return Comparison(rows, pairs, only_a, only_b, note)


def _ok_metric(rs: list[dict[str, Any]], m: str) -> float | None:
    return _metric([r for r in rs if r.get("status") == "ok"], m) if any(r.get("status") == "ok" for r in rs) else None


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def table_rows(c: Comparison) -> list[list[str]]:
    out = []
    for r in c.rows:
        d = r.diff
        pct = "" if d is None or not r.a else f" ({100 * d / r.a:+.1f} %)"
        out.append([r.cell, r.metric, _fmt(r.a), _fmt(r.b), ("-" if d is None else f"{d:+.4g}") + pct, r.verdict])
    return out


COLUMNS = ("cell", "metric", "A", "B", "B - A", "verdict")


def _md_cell(text: str) -> str:
    """A Markdown table cell: its `|` (the cell labels' separator) escaped."""
    return text.replace("|", "\\|")


def write(out_dir: Path, a: Side, b: Side, c: Comparison) -> list[str]:
    """compare.md, compare.json and the overlay plots; returns the plot files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    plots = []
    for i, (key, ra, rb) in enumerate(c.pairs[:MAX_PLOTS]):
        da = load_trajectory(a.path / ra["run_dir"]) if ra.get("run_dir") else None
        db = load_trajectory(b.path / rb["run_dir"]) if rb.get("run_dir") else None
        if da is None and db is None:
            continue
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1, 1.4]})
        for d, label, style in ((da, "A", "-"), (db, "B", "--")):
            if d is None:
                continue
            ax1.plot(d[:, COL["x_m"]], d[:, COL["y_m"]], style, lw=1.2, label=label)
            err = np.linalg.norm(d[:, [COL["x_m"], COL["y_m"], COL["z_m"]]]
                                 - d[:, [COL["x_ref_m"], COL["y_ref_m"], COL["z_ref_m"]]], axis=1)  # fmt: skip
            ax2.plot(d[:, COL["t_s"]], err, style, lw=1.0, label=label)
        ref = da if da is not None else db
        assert ref is not None
        ax1.plot(ref[:, COL["x_ref_m"]], ref[:, COL["y_ref_m"]], "k:", lw=1, label="reference")
        ax1.set_aspect("equal", adjustable="datalim")
        ax1.set_xlabel("x (m)")
        ax1.set_ylabel("y (m)")
        ax1.legend(fontsize=8)
        ax2.set_xlabel("t (s)")
        ax2.set_ylabel("|p - p_ref| (m)")
        ax2.legend(fontsize=8)
        fig.suptitle(f"{key} (seed {ra['seed']}): A solid, B dashed", fontsize=9)
        fig.tight_layout()
        name = f"overlay_{i:02d}.png"
        fig.savefig(out_dir / name, dpi=100)
        plt.close(fig)
        plots.append(name)
    lines = [f"# compare: {'B is WORSE' if c.worse else 'B is not worse'}", "", f"A: `{a.path}`  ", f"B: `{b.path}`",
             ""]  # fmt: skip
    if c.note:
        lines += [f"**Warning**: {c.note}.", ""]
    lines += ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_md_cell(x) for x in row) + " |" for row in table_rows(c)]
    if c.only_a or c.only_b:
        lines += ["", "Not compared (in one side only): " + ", ".join([*(f"A: {k}" for k in c.only_a),
                                                                         *(f"B: {k}" for k in c.only_b)])]  # fmt: skip
    lines.append("")
    lines += [f"![{p}]({p})\n" for p in plots]
    (out_dir / "compare.md").write_text("\n".join(lines) + "\n")
    (out_dir / "compare.json").write_text(json.dumps(
        {"a": str(a.path), "b": str(b.path), "worse": c.worse, "warning": c.note, "only_a": c.only_a,
         "only_b": c.only_b,
         "rows": [{"cell": r.cell, "metric": r.metric, "a": r.a, "b": r.b, "verdict": r.verdict} for r in c.rows]},
        indent=2) + "\n")  # fmt: skip
    return plots
