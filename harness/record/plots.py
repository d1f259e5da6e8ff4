"""PNG plots of a flight: XY path, altitude, position error (with the gate limits), motor thrusts.

Disturbance windows are shaded, a crash is marked, and an axis never spans less than
MIN_SPAN_M, so that 1e-18 m of numerical noise is not blown up into a fake path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from harness.flightlog import FlightLog
from harness.metrics import position_error_m

MIN_SPAN_M = 0.2
MARGIN_IN = {"left": 0.75, "right": 0.15, "bottom": 0.5, "top": 0.32}


def _span(ax: Any, axis: str, values: Any, min_span: float = MIN_SPAN_M) -> None:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - min_span / 2, mid + min_span / 2
    pad = 0.05 * (hi - lo)
    (ax.set_xlim if axis == "x" else ax.set_ylim)(lo - pad, hi + pad)


def _shade(ax: Any, windows: list[dict[str, Any]]) -> None:
    labelled: set[str] = set()
    colors = {"wind": "tab:cyan", "fan_gust": "tab:green", "body_force": "tab:orange"}
    for w in windows:
        kind = str(w["type"])
        if kind not in colors:  # noise acts throughout: not shaded
            continue
        label = None if kind in labelled else kind
        labelled.add(kind)
        ax.axvspan(w["start_s"], w["end_s"], color=colors[kind], alpha=0.12, label=label)


def write_plots(out_dir: Path, log: FlightLog, summary: dict[str, Any] | None = None) -> list[str]:
    """PNG plots; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary = summary or {}
    windows = list(summary.get("disturbance_windows", []))
    limits = {g["name"]: g["limit"] for g in summary.get("gates", []) if isinstance(g.get("limit"), float | int)}
    crashed = bool(summary.get("crashed")) or not log.exit_status.completed
    names: list[str] = []
    p, r, t = log.pos_w_m, log.ref_pos_w_m, log.t_s

    def save(fig: Any, name: str) -> None:
        # fixed margins in inches (the tick labels, the axis labels, the title): tight_layout
        # measured them with a draw of its own before savefig's
        w, h = fig.get_size_inches()
        fig.subplots_adjust(left=MARGIN_IN["left"] / w, right=1 - MARGIN_IN["right"] / w,
                            bottom=MARGIN_IN["bottom"] / h, top=1 - MARGIN_IN["top"] / h)  # fmt: skip
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        names.append(name)

    def mark_end(ax: Any, x: float, y: float) -> None:
        if crashed and len(t):
            ax.plot([x], [y], "kx", markersize=10, mew=2, label=f"ended: {log.exit_status.name.lower()}")

    fig, ax = plt.subplots(figsize=(5.5, 5))
    if len(r) and np.ptp(r[:, :2], axis=0).max() < 1e-9:  # a hover: the reference is a point
        ax.plot(r[:1, 0], r[:1, 1], "o", color="tab:blue", markersize=8, label="reference (hover point)")
    else:
        ax.plot(r[:, 0], r[:, 1], "--", color="tab:blue", label="reference")
    ax.plot(p[:, 0], p[:, 1], color="tab:red", label="flown")
    if len(p):
        mark_end(ax, p[-1, 0], p[-1, 1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    both = np.vstack([p, r]) if len(p) else r
    if len(both):
        _span(ax, "x", both[:, 0])
        _span(ax, "y", both[:, 1])
    ax.set_aspect("equal", adjustable="box")
    ax.legend(fontsize=8)
    ax.set_title(f"{log.scenario}: XY path ({log.controller})")
    save(fig, "xy.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    _shade(ax, windows)
    ax.plot(t, r[:, 2], "--", color="tab:blue", label="reference")
    ax.plot(t, p[:, 2], color="tab:red", label="flown")
    if len(p):
        mark_end(ax, t[-1], p[-1, 2])
        _span(ax, "y", np.concatenate([p[:, 2], r[:, 2]]))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("z (m)")
    ax.legend(fontsize=8)
    ax.set_title("altitude")
    save(fig, "altitude.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    _shade(ax, windows)
    e = position_error_m(log)
    ax.plot(t, e, color="tab:purple", label="|p - p_ref|")
    styles = {"mae_m": ("tab:green", "MAE gate"), "max_error_m": ("tab:red", "max error gate")}
    for key, (color, label) in styles.items():
        if key in limits:
            ax.axhline(float(limits[key]), color=color, ls=":", label=f"{label} {limits[key]} m")
    if len(e):
        mark_end(ax, t[-1], e[-1])
    ax.set_ylim(0.0, max(float(np.nanmax(e)) if len(e) else 0.0, *[float(v) for v in limits.values()], 0.01) * 1.1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error (m)")
    ax.legend(fontsize=8)
    ax.set_title("position error")
    save(fig, "error.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    _shade(ax, windows)
    for i in range(4):
        ax.plot(t, log.motor_thrusts_n[:, i], label=f"m{i + 1}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("thrust (N)")
    ax.legend(ncol=4, fontsize=8)
    ax.set_title("motor thrusts")
    save(fig, "motors.png")
    return names
