"""report.md and report.html."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def write_report(out_dir: Path, summary: dict[str, Any], plots: list[str]) -> None:
    """report.md and report.html beside the plots."""
    verdict = summary.get("verdict") or ("PASS" if summary["passed"] else "FAIL")

    def fmt(v: Any) -> str:
        return f"{v:.4f}" if isinstance(v, float) else str(v)

    lines = [
        f"# {summary['scenario']}: {verdict}",
        "",
        f"controller `{summary['controller']}`, plant `{summary['plant']}`, seed {summary['seed']}, "
        f"{summary['flown_s']:.2f} of {summary['duration_s']:.2f} s flown: {summary['exit_message']}.",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    for key in ("mae_m", "rmse_m", "error_std_m", "max_error_m", "thrust_smoothness_n", "motor_smoothness_n"):
        lines.append(f"| {key} | {fmt(summary[key])} |")
    sm = summary["step_ms"]
    lines.append(f"| step_ms median / p99 / max | {fmt(sm['median'])} / {fmt(sm['p99'])} / {fmt(sm['max'])} |")
    info = {k: v for k, v in summary.get("controller_info", {}).items() if k != "guidance"}
    if info:
        lines += ["", "controller: " + ", ".join(f"{k} = {v}" for k, v in info.items())]
    g = summary.get("guidance")
    if g:
        lines += [
            "",
            f"guidance ({g['mode']}, {g['rate_hz']} Hz): {g['solves']} solves, solve median "
            f"{fmt(g['solve_ms']['median'])} ms / p99 {fmt(g['solve_ms']['p99'])} ms, age median "
            f"{fmt(g['age_ms']['median'])} ms, {g['failures']} failures, {g['restarts']} restarts",
        ]
        lines += [f"- t = {e['t_s']} s: {e['event']} {e['detail']}" for e in g["events"]]
    lines += ["", "| gate | value | limit | result |", "|---|---|---|---|"]
    for g in summary["gates"]:
        lines.append(f"| {g['name']} | {fmt(g['value'])} | {g['limit']} | {'pass' if g['passed'] else 'FAIL'} |")
    lines.append("")
    for name in plots:
        lines += [f"![{name[:-4]}]({name})", ""]
    (out_dir / "report.md").write_text("\n".join(lines))

    html_rows = "".join(
        "<tr>"
        + "".join(f"<td>{c}</td>" for c in (g["name"], fmt(g["value"]), g["limit"], _pass(g["passed"])))
        + "</tr>"
        for g in summary["gates"]
    )
    imgs = "".join(f'<p><img src="{n}" alt="{n[:-4]}"></p>' for n in plots)
    (out_dir / "report.html").write_text(
        f"<!doctype html><html><head><meta charset='utf-8'><title>{summary['scenario']}</title></head><body>"
        f"<h1>{summary['scenario']}: {verdict}</h1><p>{summary['exit_message']}; MAE {fmt(summary['mae_m'])} m, "
        f"RMSE {fmt(summary['rmse_m'])} m</p><table border='1'><tr><th>gate</th><th>value</th><th>limit</th>"
        f"<th>result</th></tr>{html_rows}</table>{imgs}</body></html>\n"
    )


def _pass(ok: bool) -> str:
    return "pass" if ok else "FAIL"
