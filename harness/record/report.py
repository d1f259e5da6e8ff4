"""report.md and report.html: the verdict first, then the gates, the metrics, the controller and
plant configuration, the disturbance windows, a run over MAVLink's flight (approach, start error,
events, landing, STATUSTEXTs), and the plots. Both are rendered from the same blocks, in words a
reader of the page reads: no Python dicts, no Markdown code marks in the text."""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

METRICS = ("mae_m", "rmse_m", "error_std_m", "max_error_m", "thrust_smoothness_n", "motor_smoothness_n")
CAPTIONS = {
    "xy": "XY path", "altitude": "altitude", "error": "position error and its running mean (the MAE so far)",
    "attitude": "attitude", "rates": "rate tracking: commanded and flown body rates",
    "torques": "commanded body torques", "motors": "motor thrusts",
    "step_time": "controller step time and its deadline",
}  # fmt: skip


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4f}"
    return "-" if v is None else str(v)


def text(v: Any) -> str:
    """A value of the summary in words: numbers to 4 significant digits, a mapping as `key value`
    pairs (nested ones in parentheses), a list comma-separated; never a Python repr."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    if v is None:
        return "-"
    if isinstance(v, dict):
        return ", ".join(f"{k} ({text(x)})" if isinstance(x, dict) else f"{k} {text(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return ", ".join(text(x) for x in v)
    return str(v)


def _verdict(summary: dict[str, Any]) -> str:
    return str(summary.get("verdict") or ("PASS" if summary["passed"] else "FAIL"))


def _config_lines(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(what, text) rows for the controller, the plant and the overrides."""
    rows: list[tuple[str, str]] = []
    info = {k: v for k, v in summary.get("controller_info", {}).items() if k != "guidance"}
    flat = {k: v for k, v in info.items() if not isinstance(v, dict)}
    rows.append(("controller", f"{summary['controller']}: " + ", ".join(f"{k} = {text(v)}" for k, v in flat.items())))
    rows += [(f"controller {k}", text(v)) for k, v in info.items() if isinstance(v, dict)]
    plant = dict(summary.get("plant_info") or {})
    if plant.get("type") in ("ulog", "run") and plant.get("source"):  # a flight read from a log (harness.logs)
        vehicle = plant.get("vehicle")
        rows.append(("plant", f"{summary['plant']}, from {plant['source']}; thrust map of vehicle {vehicle}"))
        return rows
    diffs = plant.pop("model_differences", {}) or {}
    t = f"{summary['plant']}, vehicle {plant.get('vehicle', '?')}"
    t += f" (controllers' model: {plant.get('model_vehicle', '?')})"
    for key, label in (("params_file", "RotorPy params"), ("aircraft_file", "JSBSim aircraft"), ("aero", "aero")):
        if plant.get(key):
            t += f", {label} {Path(str(plant[key])).name if key.endswith('_file') else plant[key]}"
    turb = plant.get("turbulence")
    if isinstance(turb, dict):
        t += f", JSBSim {turb.get('model')} turbulence (W20 {_fmt(turb.get('w20_mps'))} m/s)"
    if diffs:
        t += "; differs from the model in " + ", ".join(
            f"{k} ({_fmt(d.get('model'))} -> {_fmt(d.get('plant'))})" for k, d in diffs.items()
        )
    elif summary.get("backend") != "mavlink":
        t += "; the same vehicle parameters as the controllers' model"
    rows.append(("plant", t))
    g = summary.get("guidance")
    if g:
        rows.append(
            ("guidance", f"{g['mode']}, {g['rate_hz']} Hz: {g['solves']} solves, solve median "
             f"{_fmt(g['solve_ms']['median'])} ms / p99 {_fmt(g['solve_ms']['p99'])} ms, age median "
             f"{_fmt(g['age_ms']['median'])} ms, {g['failures']} failures, {g['restarts']} restarts")
        )  # fmt: skip
    prov = summary.get("provenance") or {}
    for o in prov.get("overrides", []):
        rows.append(("override", f"{o['flag']}: {o['field']} {text(o['was'])} -> {text(o['now'])}"))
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


@dataclass
class Block:
    """One part of the report: a heading, paragraphs, a table (header, rows), a list."""

    heading: str = ""
    paragraphs: list[str] = field(default_factory=list)
    header: tuple[str, ...] = ()
    rows: list[list[str]] = field(default_factory=list)
    lead: str = ""  # the paragraph before the list
    items: list[str] = field(default_factory=list)


def mavlink_blocks(summary: dict[str, Any]) -> list[Block]:
    """A run over MAVLink: where it flew, the approach, the start error, what happened (events in
    the vehicle's time and the flight's, whose zero is the scenario's start), the landing; then the
    vehicle's STATUSTEXTs (and MAVSDK's warnings)."""
    m = summary.get("mavlink")
    if summary.get("backend") != "mavlink" or not isinstance(m, dict):
        return []
    t0 = m.get("vehicle_t0_s")
    start = m.get("start_error_m")
    rows = [
        ["vehicle", f"{m.get('connect', '-')}" + (f", mocap {m['mocap']}" if m.get("mocap") else ", no mocap")],
        ["approach", f"{text(m.get('approach_s'))} s: from where the vehicle was to the scenario's start point, "
         "and settled there"],
        ["start error", (f"{start:.3f}" if isinstance(start, int | float) else "-")
         + " m from the start point when the scenario started"],
        ["judged on", text(m.get("judged_on"))],
        ["motors", text(m.get("motors"))],
        ["setpoints sent", text(m.get("setpoints_sent"))],
        ["abort", text(m.get("abort")) if m.get("abort") else "none"],
        ["landing", text(m.get("landing"))],
    ]  # fmt: skip
    flight = Block("MAVLink flight", header=("flight over MAVLink", ""), rows=rows)
    events = m.get("events") or []
    if events:
        flight.lead = "Events (t: the flight's time, 0 at the scenario's start; vehicle: the vehicle's clock):"
        for e in events:
            tv = e.get("vehicle_t_s")
            if tv is None:
                when = "before the vehicle's first state"
            elif isinstance(t0, int | float):
                when = f"t = {tv - t0:+.2f} s (vehicle {tv:.2f} s)"
            else:
                when = f"vehicle {tv:.2f} s"
            flight.items.append(f"{when}: {e.get('what')}")
    texts = [str(t) for t in m.get("statustexts") or []]
    said = Block("STATUSTEXTs from the vehicle", items=texts, paragraphs=[] if texts else ["None received."])
    mavsdk = [str(line) for line in m.get("mavsdk_log") or []]
    said.items += [f"MAVSDK {line}" for line in mavsdk]
    return [flight, said]


def blocks(summary: dict[str, Any], plots: list[str]) -> tuple[str, list[Block]]:
    """(the head line, the blocks) of a run's report."""
    head = (
        f"Controller {summary['controller']}, plant {summary['plant']}, seed {summary['seed']}, "
        f"{summary['flown_s']:.2f} of {summary['duration_s']:.2f} s flown: {summary['exit_message']}."
    )
    out = []
    pre = _preflight_line(summary)
    if pre:
        out.append(Block(paragraphs=[f"{pre} (preflight.md)"]))
    notes = [str(n) for n in summary.get("notes") or []]  # e.g. how a log was read and judged
    if notes:
        out.append(Block(items=notes))
    gates = [[g["name"], _fmt(g["value"]), str(g["limit"]), ("pass" if g["passed"] else "FAIL")
              + (f" ({g['note']})" if g.get("note") else "")] for g in summary["gates"]]  # fmt: skip
    out.append(Block("Gates", header=("gate", "value", "limit", "result"), rows=gates))
    metrics = [[k, _fmt(summary.get(k))] for k in METRICS]
    sm = summary["step_ms"]
    metrics.append(["step_ms median / p99 / max", f"{_fmt(sm['median'])} / {_fmt(sm['p99'])} / {_fmt(sm['max'])}"])
    d = summary.get("deadlines") or {}
    if d.get("ticks"):
        over = f"steps over the deadline ({text(d.get('period_ms'))} ms)"
        metrics.append([over, f"{d.get('missed')} of {d['ticks']}"])
    out.append(Block("Metrics", header=("metric", "value"), rows=metrics))
    out.append(Block("Configuration", header=("configuration", ""), rows=[list(r) for r in _config_lines(summary)]))
    windows = summary.get("disturbance_windows") or []
    if windows:
        rows = [[str(w["type"]), f"{w['start_s']:.2f}", f"{w['end_s']:.2f}"] for w in windows]
        out.append(Block("Disturbance windows", header=("disturbance", "from (s)", "to (s)"), rows=rows))
    g = summary.get("guidance")
    if g and g.get("events"):
        out.append(Block("Guidance events", items=[f"t = {e['t_s']} s: {e['event']} {text(e['detail'])}"
                                                   for e in g["events"]]))  # fmt: skip
    out += mavlink_blocks(summary)
    return head, out


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|")


def markdown(title: str, head: str, bs: list[Block], plots: list[str]) -> str:
    lines = [f"# {title}", "", head, ""]
    for b in bs:
        if b.heading:
            lines += [f"## {b.heading}", ""]
        for p in b.paragraphs:
            lines += [p, ""]
        if b.rows:
            lines += ["| " + " | ".join(b.header) + " |", "|" + "---|" * len(b.header)]
            lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b.rows]
            lines.append("")
        if b.lead:
            lines += [b.lead, ""]
        if b.items:
            lines += [f"- {i}" for i in b.items] + [""]
    if plots:
        lines += ["## Plots", ""]
    for name in plots:
        stem = name[:-4]
        lines += [f"![{stem}]({name})", "", f"*{CAPTIONS.get(stem, stem)}*", ""]
    return "\n".join(lines)


def _html(title: str, verdict: str, head: str, bs: list[Block], plots: list[str]) -> str:
    e = html.escape
    color = {"PASS": "#1a7f37"}.get(verdict, "#cf222e")
    body = [f"<h1>{e(title.rsplit(':', 1)[0])}</h1><p class='v' style='color:{color}'>{e(verdict)}</p><p>{e(head)}</p>"]
    for b in bs:
        if b.heading:
            body.append(f"<h2>{e(b.heading)}</h2>")
        body += [f"<p>{e(p)}</p>".replace("(preflight.md)", "(<a href='preflight.md'>preflight.md</a>)")
                 for p in b.paragraphs]  # fmt: skip
        if b.rows:
            kv = len(b.header) == 2 and not b.header[1]  # a key / value table: the keys as row headers
            tr = [] if kv else ["<tr>" + "".join(f"<th>{e(h)}</th>" for h in b.header) + "</tr>"]
            for r in b.rows:
                cells = []
                for i, c in enumerate(r):
                    style = ""
                    if b.heading == "Gates" and i == 3:
                        style = f" style='color:{'#1a7f37' if c.startswith('pass') else '#cf222e'}'"
                    tag = "th" if i == 0 and kv else "td"
                    cells.append(f"<{tag}{style}>{e(c)}</{tag}>")
                tr.append("<tr>" + "".join(cells) + "</tr>")
            body.append("<table>" + "".join(tr) + "</table>")
        if b.lead:
            body.append(f"<p>{e(b.lead)}</p>")
        if b.items:
            body.append("<ul>" + "".join(f"<li>{e(i)}</li>" for i in b.items) + "</ul>")
    if plots:
        body.append("<h2>Plots</h2>")
    body += [f'<figure><img src="{e(n)}" alt="{e(CAPTIONS.get(n[:-4], n[:-4]))}">'
             f"<figcaption>{e(CAPTIONS.get(n[:-4], n[:-4]))}</figcaption></figure>" for n in plots]  # fmt: skip
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:1em auto}table{border-collapse:collapse;margin:.5em 0}"
        "td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left}.v{font-size:2em;font-weight:bold}"
        "img{max-width:100%}"
    )
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>{e(title)}</title><style>{style}</style>"
            f"</head><body>{''.join(body)}</body></html>\n")  # fmt: skip


def write_report(out_dir: Path, summary: dict[str, Any], plots: list[str]) -> None:
    """report.md and report.html beside the plots."""
    verdict = _verdict(summary)
    title = f"{summary['scenario']}: {verdict}"
    head, bs = blocks(summary, plots)
    md = markdown(title, head, bs, plots)
    (out_dir / "report.md").write_text(md.replace("(preflight.md)", "([preflight.md](preflight.md))"))
    (out_dir / "report.html").write_text(_html(title, verdict, head, bs, plots))
