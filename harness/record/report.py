"""report.md and report.html: the verdict first, then the gates, the metrics, the controller and
plant configuration, the disturbance windows, and the plots."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

METRICS = ("mae_m", "rmse_m", "error_std_m", "max_error_m", "thrust_smoothness_n", "motor_smoothness_n")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4f}"
    return "-" if v is None else str(v)


def _verdict(summary: dict[str, Any]) -> str:
    return str(summary.get("verdict") or ("PASS" if summary["passed"] else "FAIL"))


def _config_lines(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(what, text) rows for the controller, the plant and the overrides."""
    rows: list[tuple[str, str]] = []
    info = {k: v for k, v in summary.get("controller_info", {}).items() if k != "guidance"}
    rows.append(("controller", f"{summary['controller']}: " + ", ".join(f"{k} = {v}" for k, v in info.items())))
    plant = dict(summary.get("plant_info") or {})
    if plant.get("type") in ("ulog", "run") and plant.get("source"):  # a flight read from a log (harness.logs)
        text = f"{summary['plant']}, from {plant['source']}; thrust map of vehicle {plant.get('vehicle')}"
        rows.append(("plant", text))
        return rows
    diffs = plant.pop("model_differences", {}) or {}
    text = f"{summary['plant']}, vehicle {plant.get('vehicle', '?')}"
    text += f" (controllers' model: {plant.get('model_vehicle', '?')})"
    for key, label in (("params_file", "RotorPy params"), ("aircraft_file", "JSBSim aircraft"), ("aero", "aero")):
        if plant.get(key):
            text += f", {label} {Path(str(plant[key])).name if key.endswith('_file') else plant[key]}"
    turb = plant.get("turbulence")
    if isinstance(turb, dict):
        text += f", JSBSim {turb.get('model')} turbulence (W20 {_fmt(turb.get('w20_mps'))} m/s)"
    if diffs:
        text += "; differs from the model in " + ", ".join(
            f"{k} ({_fmt(d.get('model'))} -> {_fmt(d.get('plant'))})" for k, d in diffs.items()
        )
    else:
        text += "; the same vehicle parameters as the controllers' model"
    rows.append(("plant", text))
    g = summary.get("guidance")
    if g:
        rows.append(
            ("guidance", f"{g['mode']}, {g['rate_hz']} Hz: {g['solves']} solves, solve median "
             f"{_fmt(g['solve_ms']['median'])} ms / p99 {_fmt(g['solve_ms']['p99'])} ms, age median "
             f"{_fmt(g['age_ms']['median'])} ms, {g['failures']} failures, {g['restarts']} restarts")
        )  # fmt: skip
    prov = summary.get("provenance") or {}
    for o in prov.get("overrides", []):
        rows.append(("override", f"{o['flag']}: {o['field']} {o['was']} -> {o['now']}"))
    return rows


def _preflight_line(summary: dict[str, Any]) -> str | None:
    """A run with a preflight (`--backend mavlink`): passed, or forced past which checks."""
    pre = summary.get("preflight")
    if not isinstance(pre, dict) or "passed" not in pre:
        return None
    if pre["passed"]:
        warned = pre.get("warned") or []
        return "Preflight passed" + (f" (warnings: {', '.join(warned)})" if warned else "") + "."
    return f"Preflight FORCED (--force-preflight) past failed checks: {', '.join(pre.get('failed') or [])}."


def write_report(out_dir: Path, summary: dict[str, Any], plots: list[str]) -> None:
    """report.md and report.html beside the plots."""
    verdict = _verdict(summary)
    head = (
        f"controller `{summary['controller']}`, plant `{summary['plant']}`, seed {summary['seed']}, "
        f"{summary['flown_s']:.2f} of {summary['duration_s']:.2f} s flown: {summary['exit_message']}."
    )
    lines = [f"# {summary['scenario']}: {verdict}", "", head, ""]
    pre = _preflight_line(summary)
    if pre:
        lines += [f"{pre} ([preflight.md](preflight.md))", ""]
    notes = [str(n) for n in summary.get("notes") or []]  # e.g. how a log was read and judged
    if notes:
        lines += [f"- {n}" for n in notes] + [""]
    lines += ["| gate | value | limit | result |", "|---|---|---|---|"]
    for g in summary["gates"]:
        note = f" ({g['note']})" if g.get("note") else ""
        lines.append(f"| {g['name']} | {_fmt(g['value'])} | {g['limit']} | {'pass' if g['passed'] else 'FAIL'}{note} |")
    lines += ["", "| metric | value |", "|---|---|"]
    for key in METRICS:
        lines.append(f"| {key} | {_fmt(summary.get(key))} |")
    sm = summary["step_ms"]
    lines.append(f"| step_ms median / p99 / max | {_fmt(sm['median'])} / {_fmt(sm['p99'])} / {_fmt(sm['max'])} |")
    lines += ["", "| configuration | |", "|---|---|"]
    lines += [f"| {what} | {text} |" for what, text in _config_lines(summary)]
    windows = summary.get("disturbance_windows") or []
    if windows:
        lines += ["", "| disturbance | from (s) | to (s) |", "|---|---|---|"]
        lines += [f"| {w['type']} | {w['start_s']:.2f} | {w['end_s']:.2f} |" for w in windows]
    g = summary.get("guidance")
    if g and g.get("events"):
        lines += ["", "guidance events:"] + [f"- t = {e['t_s']} s: {e['event']} {e['detail']}" for e in g["events"]]
    lines.append("")
    for name in plots:
        lines += [f"![{name[:-4]}]({name})", ""]
    (out_dir / "report.md").write_text("\n".join(lines))

    e = html.escape
    color = {"PASS": "#1a7f37"}.get(verdict, "#cf222e")
    gate_rows = "".join(
        f"<tr><td>{e(g['name'])}</td><td>{e(_fmt(g['value']))}</td><td>{e(str(g['limit']))}</td>"
        f"<td style='color:{'#1a7f37' if g['passed'] else '#cf222e'}'>{'pass' if g['passed'] else 'FAIL'}"
        f"{e(' (' + g['note'] + ')') if g.get('note') else ''}</td></tr>"
        for g in summary["gates"]
    )
    metric_rows = "".join(f"<tr><td>{k}</td><td>{e(_fmt(summary.get(k)))}</td></tr>" for k in METRICS)
    metric_rows += (
        f"<tr><td>step_ms median / p99 / max</td><td>{_fmt(sm['median'])} / {_fmt(sm['p99'])} / "
        f"{_fmt(sm['max'])}</td></tr>"
    )
    conf_rows = "".join(f"<tr><th>{e(w)}</th><td>{e(t)}</td></tr>" for w, t in _config_lines(summary))
    win_rows = "".join(
        f"<tr><td>{e(str(w['type']))}</td><td>{w['start_s']:.2f}</td><td>{w['end_s']:.2f}</td></tr>" for w in windows
    )
    imgs = "".join(f'<figure><img src="{e(n)}" alt="{e(n[:-4])}"></figure>' for n in plots)
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:1em auto}table{border-collapse:collapse;margin:.5em 0}"
        "td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left}.v{font-size:2em;font-weight:bold}"
        "img{max-width:100%}"
    )
    (out_dir / "report.html").write_text(
        f"<!doctype html><html><head><meta charset='utf-8'><title>{e(summary['scenario'])}: {verdict}</title>"
        f"<style>{style}</style></head><body>"
        f"<h1>{e(summary['scenario'])}</h1><p class='v' style='color:{color}'>{e(verdict)}</p><p>{e(head)}</p>"
        + (f"<p>{e(pre)} (<a href='preflight.md'>preflight.md</a>)</p>" if pre else "")
        + ("<ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>" if notes else "")
        + f"<h2>Gates</h2><table><tr><th>gate</th><th>value</th><th>limit</th><th>result</th></tr>{gate_rows}</table>"
        f"<h2>Metrics</h2><table>{metric_rows}</table>"
        f"<h2>Configuration</h2><table>{conf_rows}</table>"
        + (f"<h2>Disturbance windows</h2><table><tr><th>disturbance</th><th>from (s)</th><th>to (s)</th></tr>"
           f"{win_rows}</table>" if windows else "")
        + f"<h2>Plots</h2>{imgs}</body></html>\n"
    )  # fmt: skip
