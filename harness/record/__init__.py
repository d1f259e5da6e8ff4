"""Recorders: everything a run leaves behind, written from the FlightLog, the metrics and the
verdict. Nothing here re-runs the flight."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from harness.gates import Verdict
from harness.metrics import Metrics, position_error_m
from harness.model import POS, QUAT, VEL
from harness.runner import FlightLog

CSV_COLUMNS = (
    "t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", "vx_mps", "vy_mps", "vz_mps",
    "qw", "qx", "qy", "qz", "thrust_n", "m1_n", "m2_n", "m3_n", "m4_n",
)  # fmt: skip


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    return x


def summary_dict(
    log: FlightLog, metrics: Metrics, verdict: Verdict, duration_s: float, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "scenario": log.scenario,
        "controller": log.controller,
        "controller_info": log.controller_info,
        "plant": log.plant,
        "seed": log.seed,
        "duration_s": duration_s,
        "flown_s": metrics.flown_s,
        "mae_m": metrics.mae_m,
        "rmse_m": metrics.rmse_m,
        "error_std_m": metrics.error_std_m,
        "max_error_m": metrics.max_error_m,
        "crashed": metrics.crashed,
        "exit_status": metrics.exit_status,
        "exit_message": _exit_message(log),
        "step_ms": metrics.step_ms,
        "thrust_smoothness_n": metrics.thrust_smoothness_n,
        "motor_smoothness_n": metrics.motor_smoothness_n,
        "gates": verdict.as_list(),
        "passed": verdict.passed,
    }
    guidance = log.controller_info.get("guidance")
    if isinstance(guidance, dict) and guidance.get("active"):
        out["guidance"] = guidance  # rate_hz, solve_ms, age_ms, failures, restarts, events
    if extra:
        out.update(extra)
    return _finite_or_none(out)


def _exit_message(log: FlightLog) -> str:
    msg = log.exit_status.value
    if log.exit_status.name != "COMPLETE":
        msg += f" at t = {log.exit_t_s:.2f} s"
    if log.error:
        msg += f" ({log.error})"
    return msg


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    path.write_text(json.dumps(summary, indent=2) + "\n")


def write_csv(path: Path, log: FlightLog) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for i in range(len(log.t_s)):
            s = log.state[i]
            row = [
                log.t_s[i],
                *s[POS],
                *log.ref_pos_w_m[i],
                *s[VEL],
                *s[QUAT],
                log.thrust_cmd_n[i],
                *log.motor_thrusts_n[i],
            ]
            w.writerow([f"{v:.6g}" for v in row])


def write_rrd(path: Path, log: FlightLog) -> None:
    """A rerun recording on the `sim_time` timeline: reference and flown paths, the pose,
    the position error, the collective thrust and the motor thrusts."""
    import numpy as np
    import rerun as rr

    rec = rr.RecordingStream("sampi", recording_id=f"{log.scenario}-{log.controller}-{log.seed}")
    rec.save(str(path))
    try:
        times = [rr.TimeColumn("sim_time", duration=log.t_s)]
        rec.log("world/reference", rr.LineStrips3D([log.ref_pos_w_m], colors=[[80, 160, 255]]), static=True)
        if len(log.t_s):
            rec.log("world/flown", rr.LineStrips3D([log.pos_w_m], colors=[[255, 90, 60]]), static=True)
            q = log.state[:, QUAT]
            rec.send_columns(
                "world/vehicle",
                indexes=times,
                columns=rr.Transform3D.columns(
                    translation=log.pos_w_m, quaternion=np.column_stack([q[:, 1:], q[:, :1]])
                ),
            )
            rec.send_columns(
                "world/vehicle/position",
                indexes=times,
                columns=rr.Points3D.columns(positions=np.zeros((len(log.t_s), 3))),
            )
            rec.send_columns("world/ref_point", indexes=times, columns=rr.Points3D.columns(positions=log.ref_pos_w_m))
            rec.send_columns("plots/error_m", indexes=times, columns=rr.Scalars.columns(scalars=position_error_m(log)))
            rec.send_columns("plots/thrust_n", indexes=times, columns=rr.Scalars.columns(scalars=log.thrust_cmd_n))
            for i in range(4):
                rec.send_columns(
                    f"plots/motors/m{i + 1}_n",
                    indexes=times,
                    columns=rr.Scalars.columns(scalars=log.motor_thrusts_n[:, i]),
                )
            for name, values in log.telemetry.items():
                rec.send_columns(f"plots/telemetry/{name}", indexes=times, columns=rr.Scalars.columns(scalars=values))
        rec.flush()
    finally:
        rec.disconnect()


def write_plots(out_dir: Path, log: FlightLog) -> list[str]:
    """PNG plots; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names: list[str] = []
    p, r, t = log.pos_w_m, log.ref_pos_w_m, log.t_s

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        names.append(name)

    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.plot(r[:, 0], r[:, 1], "--", color="tab:blue", label="reference")
    ax.plot(p[:, 0], p[:, 1], color="tab:red", label="flown")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title(f"{log.scenario}: XY path ({log.controller})")
    save(fig, "xy.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, r[:, 2], "--", color="tab:blue", label="reference")
    ax.plot(t, p[:, 2], color="tab:red", label="flown")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("z (m)")
    ax.legend()
    ax.set_title("altitude")
    save(fig, "altitude.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(t, position_error_m(log), color="tab:purple")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|p - p_ref| (m)")
    ax.set_title("position error")
    save(fig, "error.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    for i in range(4):
        ax.plot(t, log.motor_thrusts_n[:, i], label=f"m{i + 1}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("thrust (N)")
    ax.legend(ncol=4)
    ax.set_title("motor thrusts")
    save(fig, "motors.png")
    return names


def write_report(out_dir: Path, summary: dict[str, Any], plots: list[str]) -> None:
    """report.md and report.html beside the plots."""
    verdict = "PASS" if summary["passed"] else "FAIL"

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


def write_all(out_dir: Path, log: FlightLog, summary: dict[str, Any]) -> None:
    """Write every artefact. The summary and CSV go first, so an error in plotting or in the
    rerun writer never loses them."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(out_dir / "summary.json", summary)
    write_csv(out_dir / "trajectory.csv", log)
    write_rrd(out_dir / "run.rrd", log)
    plots = write_plots(out_dir, log)
    write_report(out_dir, summary, plots)
