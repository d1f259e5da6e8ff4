"""report.md and report.html of a suite, with its figures in DIR/figures/:

- xy_paths.png: the XY paths of every controller, one panel per scenario column (first seed);
- altitude_composite.png: altitude under the composite disturbance (wind + body force);
- motors_mppi_vs_sa_mppi.png: the motor thrusts of MPPI and SA-MPPI in the same scenario;
- step_time.png: the controller step time (wall clock) per controller, every step of every run;
- mae_distribution.png: the MAE of every flight that completed, one panel per cell (condition and
  column), one box per controller (median, quartiles, whiskers at p5 and p95 as in the table);
- mae_vs_<key>.png: MAE (mean +- std over the seeds of one cell) against each swept value, one
  line per scenario, controller (plant) and value of the other swept keys;
- guidance_on_off.png: MAE of the MPPI family with the NMPC guidance on and off, paired by
  trajectory, condition and controller (a --sweep controller.guidance=on,off, or an ablation file).

A figure whose runs the suite does not have is not drawn; the report says which and why.
Everything is read back from the run folders (trajectory.csv, step_ms.npy) and results.jsonl.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from harness.record import CSV_COLUMNS
from harness.suite import table
from harness.suite.results import failed_gates

COL = {name: i for i, name in enumerate(CSV_COLUMNS)}


def load_trajectory(run_dir: Path) -> np.ndarray | None:
    """(T, len(CSV_COLUMNS)) from trajectory.csv, or None."""
    path = run_dir / "trajectory.csv"
    if not path.is_file():
        return None
    data = np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)
    return data if data.size else None


def _ok(r: dict[str, Any]) -> bool:
    return r.get("status") == "ok" and bool(r.get("run_dir"))


def _first_seed(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per (column, controller): the lowest seed."""
    many = len({r["plant"] for r in records}) > 1
    best: dict[tuple[str, str], dict[str, Any]] = {}
    for r in records:
        if not _ok(r):
            continue
        key = (table.column_of(r, many), r["controller"])
        if key not in best or r["seed"] < best[key]["seed"]:
            best[key] = r
    return list(best.values())


class _Figures:
    def __init__(self, out_dir: Path, records: list[dict[str, Any]]) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt = plt
        self.out_dir = out_dir
        self.fig_dir = out_dir / "figures"
        self.fig_dir.mkdir(exist_ok=True)
        self.records = records
        self.made: list[tuple[str, str]] = []  # (file, caption)
        self.skipped: list[str] = []
        self.controllers = list(dict.fromkeys(r["controller"] for r in records))
        cmap = plt.get_cmap("tab10")
        self.color = {c: cmap(i % 10) for i, c in enumerate(self.controllers)}
        self._traj: dict[str, np.ndarray | None] = {}

    def traj(self, r: dict[str, Any]) -> np.ndarray | None:
        if r["run_id"] not in self._traj:
            self._traj[r["run_id"]] = load_trajectory(self.out_dir / r["run_dir"])
        return self._traj[r["run_id"]]

    def save(self, fig: Any, name: str, caption: str) -> None:
        fig.tight_layout()
        fig.savefig(self.fig_dir / name, dpi=100)
        self.plt.close(fig)
        self.made.append((f"figures/{name}", caption))

    def xy_paths(self) -> None:
        firsts = _first_seed(self.records)
        many = len({r["plant"] for r in self.records}) > 1
        cols = list(dict.fromkeys(table.column_of(r, many) for r in firsts))
        if not cols:
            self.skipped.append("XY paths: no run finished")
            return
        n = len(cols)
        ncol = min(3, n)
        nrow = math.ceil(n / ncol)
        fig, axes = self.plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 4.0 * nrow), squeeze=False)
        for ax, col in zip(axes.flat, cols, strict=False):
            ref_drawn = False
            for r in firsts:
                if table.column_of(r, many) != col:
                    continue
                d = self.traj(r)
                if d is None:
                    continue
                if not ref_drawn:
                    ax.plot(d[:, COL["x_ref_m"]], d[:, COL["y_ref_m"]], "k--", lw=1, label="reference")
                    ref_drawn = True
                ax.plot(d[:, COL["x_m"]], d[:, COL["y_m"]], color=self.color[r["controller"]], lw=1.2,
                        label=r["controller"] + (" (crash)" if r.get("crashed") else ""))  # fmt: skip
            ax.set_title(col, fontsize=9)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.legend(fontsize=7)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        self.save(fig, "xy_paths.png", "XY paths of every controller per scenario (lowest seed)")

    def altitude_composite(self) -> None:
        firsts = [r for r in _first_seed(self.records) if r.get("condition") == "composite"]
        if not firsts:
            self.skipped.append("altitude under the composite disturbance: no composite scenario in the suite")
            return
        many = len({r["plant"] for r in self.records}) > 1
        cols = list(dict.fromkeys(table.column_of(r, many) for r in firsts))
        fig, axes = self.plt.subplots(len(cols), 1, figsize=(8, 2.8 * len(cols)), squeeze=False)
        for ax, col in zip(axes[:, 0], cols, strict=True):
            ref_drawn = False
            for r in firsts:
                d = self.traj(r)
                if table.column_of(r, many) != col or d is None:
                    continue
                if not ref_drawn:
                    ax.plot(d[:, COL["t_s"]], d[:, COL["z_ref_m"]], "k--", lw=1, label="reference")
                    ref_drawn = True
                ax.plot(d[:, COL["t_s"]], d[:, COL["z_m"]], color=self.color[r["controller"]], label=r["controller"])
            ax.set_title(f"{col}: altitude", fontsize=9)
            ax.set_xlabel("t (s)")
            ax.set_ylabel("z (m)")
            ax.legend(fontsize=7, ncol=3)
        self.save(fig, "altitude_composite.png", "Altitude under the composite disturbance (wind + body force)")

    def motors(self) -> None:
        firsts = _first_seed(self.records)
        many = len({r["plant"] for r in self.records}) > 1
        by_col: dict[str, dict[str, dict[str, Any]]] = {}
        for r in firsts:
            by_col.setdefault(table.column_of(r, many), {})[r["controller"]] = r
        pairs = [(col, d) for col, d in by_col.items() if {"mppi", "sa_mppi"} <= set(d)]
        if not pairs:
            self.skipped.append("motor thrusts of MPPI against SA-MPPI: no scenario flown by both mppi and sa_mppi")
            return
        pairs.sort(key=lambda p: p[1]["sa_mppi"].get("condition") != "composite")
        col, d = pairs[0]
        fig, axes = self.plt.subplots(1, 2, figsize=(11, 3.2), sharey=True)
        for ax, name in zip(axes, ("mppi", "sa_mppi"), strict=True):
            t = self.traj(d[name])
            if t is not None:
                for i in range(4):
                    ax.plot(t[:, COL["t_s"]], t[:, COL[f"m{i + 1}_n"]], lw=0.8, label=f"m{i + 1}")
            ax.set_title(f"{name}: {col}", fontsize=9)
            ax.set_xlabel("t (s)")
            ax.legend(fontsize=7, ncol=4)
        axes[0].set_ylabel("motor thrust (N)")
        self.save(fig, "motors_mppi_vs_sa_mppi.png", f"Motor thrusts of MPPI and SA-MPPI ({col})")

    def step_time(self) -> None:
        data, labels = [], []
        for c in self.controllers:
            arrs = []
            for r in self.records:
                p = self.out_dir / r.get("run_dir", "") / "step_ms.npy"
                if r["controller"] == c and _ok(r) and p.is_file():
                    arrs.append(np.load(p))
            if arrs:
                data.append(np.concatenate(arrs))
                labels.append(c)
        if not data:
            self.skipped.append("step time: no step times recorded")
            return
        fig, ax = self.plt.subplots(figsize=(1.6 * len(data) + 2.5, 3.5))
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels)
        ax.set_yscale("log")
        ax.set_ylabel("controller step (ms, wall clock)")
        ax.set_title("step time per controller (box: quartiles, whiskers 1.5 IQR)", fontsize=9)
        self.save(fig, "step_time.png", "Controller step time per controller, every step of every run")

    def mae_distribution(self) -> None:
        """A panel per cell (condition and column), a box per controller: the MAE over the flights
        that completed (whiskers at the table's p5 and p95, the flights beyond them as dots)."""
        panels = []
        for cond, (cols, rows, grid) in table.layout(table.cells(self.records)).items():
            for col, label in zip(cols, table.column_labels(cols, grid), strict=True):
                cs = [grid[(ctrl, col)] for ctrl in rows if (ctrl, col) in grid]
                if any(c.maes for c in cs):
                    panels.append((f"{cond}: {label}" if cond else label, cs))
        if not panels:
            self.skipped.append("MAE distribution: no run flew the whole scenario")
            return
        ncol = min(3, len(panels))
        nrow = math.ceil(len(panels) / ncol)
        fig, axes = self.plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 3.6 * nrow), squeeze=False)
        for ax, (title, cs) in zip(axes.flat, panels, strict=False):
            drawn = [c for c in cs if c.maes]
            pos = [i + 1 for i, c in enumerate(cs) if c.maes]
            box = ax.boxplot([list(c.maes) for c in drawn], positions=pos, whis=(5, 95), patch_artist=True,
                             widths=0.6, flierprops={"markersize": 2, "alpha": 0.5})  # fmt: skip
            for patch, c in zip(box["boxes"], drawn, strict=True):
                patch.set_facecolor(self.color[c.controller])
                patch.set_alpha(0.6)
            for i, c in enumerate(cs):
                if not c.maes:
                    ax.text(i + 1, 0.5, "none\ncompleted", transform=ax.get_xaxis_transform(), ha="center",
                            va="center", fontsize=7, color="gray")  # fmt: skip
            values = [v for c in drawn for v in c.maes if v > 0]
            log = bool(values) and max(values) > 10 * min(values)  # a spread of 10x or more: ratios read best
            if log:
                ax.set_yscale("log")
            labels = [f"{c.controller}\nn={c.mae.n}" + (f", {c.crashes} crashed" if c.crashes else "")
                      + (f", {c.runs - c.mae.n - c.crashes} other" if c.runs - c.mae.n - c.crashes else "")
                      for c in cs]  # fmt: skip
            ax.set_xticks(range(1, len(cs) + 1), labels, fontsize=7)
            ax.set_xlim(0.4, len(cs) + 0.6)
            ax.set_title(title, fontsize=9)
            ax.set_ylabel("MAE (m, log scale)" if log else "MAE (m)", fontsize=8)
            ax.tick_params(axis="y", which="both", labelsize=7)
        for ax in list(axes.flat)[len(panels) :]:
            ax.set_visible(False)
        what = "box: quartiles and median; whiskers: p5 and p95; dots beyond"
        fig.suptitle(f"MAE over the flights that completed\n{what}", fontsize=9)
        self.save(fig, "mae_distribution.png", "MAE distribution per controller, a panel per cell: box quartiles and "
                  "median, whiskers at p5 and p95 (the table's), dots beyond; over the flights that completed the "
                  "scenario (n under each box; crashed and stopped runs are not in it)")  # fmt: skip

    def sweeps(self) -> None:
        keys = list(dict.fromkeys(k for r in self.records for k in r.get("sweep", {})))
        if not keys:
            self.skipped.append("MAE against a swept value: the suite has no --sweep")
            return
        many_plants = len({r["plant"] for r in self.records}) > 1
        for key in keys:
            # one panel per scenario, in it one line per controller (plant) and value of the other
            # swept keys: a point pools only the seeds of one cell
            panels: dict[str, dict[str, dict[str, list[float]]]] = {}
            for r in self.records:
                if key not in r.get("sweep", {}) or not _ok(r) or r.get("exit_status") != "completed":
                    continue
                x = json.dumps(r["sweep"][key])
                others = {k: v for k, v in r["sweep"].items() if k != key}
                label = " / ".join([r["controller"], *([r["plant"]] if many_plants else []),
                                    *([table.sweep_label(others)] if others else [])])  # fmt: skip
                panels.setdefault(r["scenario"], {}).setdefault(label, {}).setdefault(x, []).append(r["mae_m"])
            if not panels:
                self.skipped.append(f"MAE against {key}: no run flew the whole scenario")
                continue
            xs = list(dict.fromkeys(json.dumps(r["sweep"][key]) for r in self.records if key in r.get("sweep", {})))
            numeric = all(isinstance(json.loads(x), int | float) and not isinstance(json.loads(x), bool) for x in xs)
            counts = sorted({len(v) for series in panels.values() for pts in series.values() for v in pts.values()})
            seeds = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
            ncols = min(3, len(panels))
            nrows = -(-len(panels) // ncols)
            fig, axes = self.plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows + 0.6), squeeze=False)
            for ax, (scenario, series) in zip(axes.flat, panels.items(), strict=False):
                for label, pts in series.items():
                    order = sorted(pts, key=lambda x: json.loads(x)) if numeric else [x for x in xs if x in pts]
                    pos = [json.loads(x) for x in order] if numeric else [xs.index(x) for x in order]
                    st = [table.mean_std_ci(pts[x], floor=0.0) for x in order]
                    ax.errorbar(pos, [s.mean for s in st], yerr=[0 if math.isnan(s.std) else s.std for s in st],
                                marker="o", capsize=3, label=label)  # fmt: skip
                if not numeric:
                    ax.set_xticks(range(len(xs)), xs)
                ax.set_title(scenario, fontsize=8)
                ax.set_xlabel(key, fontsize=7)
                ax.set_ylabel("MAE (m)", fontsize=7)
                ax.tick_params(labelsize=6)
                ax.legend(fontsize=6)
            for ax in list(axes.flat)[len(panels) :]:
                ax.set_visible(False)
            pooled = f"each point: mean ± std over {seeds} seeds (runs that flew the whole scenario)"
            what = "controller" + (" / plant" if many_plants else "") + (" and value of the other swept keys"
                                                                          if len(keys) > 1 else "")  # fmt: skip
            fig.suptitle(f"MAE against {key}, a panel per scenario, a line per {what}\n{pooled}", fontsize=9)
            name = f"mae_vs_{key.replace('[', '_').replace(']', '').replace('.', '_')}.png"
            self.save(fig, name, f"MAE against {key}: {pooled}; a panel per scenario, a line per {what}")

    def guidance(self) -> None:
        rows: dict[str, dict[str, list[float]]] = {}
        for r in self.records:
            g = r.get("guidance")
            if g in ("on", "off") and _ok(r) and r.get("exit_status") == "completed":
                label = f"{r['trajectory']} {r.get('condition', '')} / {r['controller']}"
                rows.setdefault(label, {}).setdefault(g, []).append(r["mae_m"])
        both = {k: v for k, v in rows.items() if {"on", "off"} <= set(v)}
        if not both:
            self.skipped.append("guidance on against off: no scenario flown with the guidance both on and off")
            return
        fig, ax = self.plt.subplots(figsize=(1.8 * len(both) + 3, 3.5))
        x = np.arange(len(both))
        for j, g in enumerate(("on", "off")):
            st = [table.mean_std_ci(v[g]) for v in both.values()]
            ax.bar(x + (j - 0.5) * 0.38, [s.mean for s in st], 0.38,
                   yerr=[0 if math.isnan(s.std) else s.std for s in st], capsize=3, label=f"guidance {g}")  # fmt: skip
        ax.set_xticks(x, list(both), rotation=15, fontsize=8)
        ax.set_ylabel("MAE (m)")
        ax.legend()
        self.save(fig, "guidance_on_off.png", "MAE with the NMPC guidance on and off (mean ± std over seeds)")


def write_report(out_dir: Path, records: list[dict[str, Any]], stopped: str = "") -> None:
    figs = _Figures(out_dir, records)
    draws = (figs.xy_paths, figs.altitude_composite, figs.motors, figs.step_time, figs.mae_distribution, figs.sweeps,
             figs.guidance)  # fmt: skip
    for draw in draws:
        draw()
    bad = [r for r in records if not r.get("passed")]
    lines = [table.markdown(records).replace("# Suite results", "# Suite report", 1)]
    if stopped:
        lines += [f"**The suite was {stopped}**: these are the runs that finished; `--resume` flies the rest.", ""]
    if bad:
        lines += ["## Runs that did not pass", "", "| run | verdict | failed gate | value | limit | exit |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for r in bad:
            end = _cell(r.get("exit_message") or r.get("error"))
            for g in failed_gates(r) or [{"name": "-", "value": "-", "limit": "-", "note": ""}]:
                gate = g["name"] + (f" ({g['note']})" if g["note"] else "")
                lines.append(f"| {r['run_id']} | {r.get('verdict')} | {_cell(gate)} | {_cell(g['value'])} | "
                             f"{_cell(g['limit'])} | {end} |")  # fmt: skip
        lines.append("")
    lines += ["## Figures", ""]
    for path, caption in figs.made:
        lines += [f"![{caption}]({path})", "", f"*{caption}*", ""]
    if figs.skipped:
        lines += ["Not drawn:", ""] + [f"- {s}" for s in figs.skipped] + [""]
    md = "\n".join(lines)
    (out_dir / "report.md").write_text(md)
    (out_dir / "report.html").write_text(_html(md))


def _cell(text: object) -> str:
    """Text for one Markdown table cell (a | would end the cell)."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _html(md: str) -> str:
    """The report's Markdown (headings, pipe tables, images, paragraphs) as HTML."""
    out, in_table = [], False
    for line in md.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if all(set(c) <= {"-"} for c in cells):
                continue
            tag = "th" if not in_table else "td"
            if not in_table:
                out.append("<table border='1' cellpadding='3'>")
                in_table = True
            out.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in cells) + "</tr>")
            continue
        if in_table:
            out.append("</table>")
            in_table = False
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("!["):
            alt, _, rest = line[2:].partition("](")
            out.append(f'<p><img src="{html.escape(rest.rstrip(")"))}" alt="{html.escape(alt)}"></p>')
        elif line.startswith("- "):
            out.append(f"<li>{_inline(line[2:])}</li>")
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
    if in_table:
        out.append("</table>")
    body = "\n".join(out)
    head = "<!doctype html><html><head><meta charset='utf-8'><title>suite report</title></head><body>"
    return f"{head}\n{body}\n</body></html>\n"


def _inline(text: str) -> str:
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    t = re.sub(r"\*(.+?)\*", r"<i>\1</i>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)
