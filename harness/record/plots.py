"""PNG plots of a flight: XY path, altitude, position error (the running mean against the MAE
gate), attitude, rate tracking (commanded against flown body rates, as PX4 Flight Review draws
them), the commanded torques of a wrench output, motor thrusts, and the controller's step time
against its deadline (the control period).

Every disturbance has a legend entry: the ones acting in windows are shaded, noise that acts
throughout is named with its span. The start and the end of the flight are marked (a crash's end
with a cross), and an axis never spans less than MIN_SPAN_M, so that 1e-18 m of numerical noise
is not blown up into a fake path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from harness.core import QUAT, RATE, Array
from harness.flightlog import FlightLog
from harness.metrics import position_error_m

MIN_SPAN_M = 0.2
MARGIN_IN = {"left": 0.75, "right": 0.15, "bottom": 0.5, "top": 0.32}
SHADE = {"wind": "tab:cyan", "fan_gust": "tab:green", "body_force": "tab:orange", "dryden": "tab:olive"}
THROUGHOUT = ("actuator_noise", "process_noise")  # named in the legend, not shaded
AXES = ("x (roll)", "y (pitch)", "z (yaw)")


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


def disturbance_labels(windows: list[dict[str, Any]]) -> list[tuple[str, str | None, list[tuple[float, float]]]]:
    """(legend label, shade colour or None, spans) per disturbance type, in the scenario's order:
    every disturbance is named; noise (THROUGHOUT) is not shaded and its label says its span."""
    spans: dict[str, list[tuple[float, float]]] = {}
    for w in windows:
        spans.setdefault(str(w["type"]), []).append((float(w["start_s"]), float(w["end_s"])))
    extra = iter(("tab:pink", "tab:brown", "tab:gray", "tab:purple"))
    out: list[tuple[str, str | None, list[tuple[float, float]]]] = []
    for kind, sp in spans.items():
        if kind in THROUGHOUT:
            when = ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in sp)
            out.append((f"{kind} ({when}, not shaded)", None, sp))
        else:
            out.append((kind, SHADE.get(kind) or next(extra, "tab:gray"), sp))
    return out


def _shade(ax: Any, windows: list[dict[str, Any]]) -> None:
    for label, colour, spans in disturbance_labels(windows):
        if colour is None:
            ax.plot([], [], " ", label=label)  # a legend entry with no mark
            continue
        for i, (a, b) in enumerate(spans):
            ax.axvspan(a, b, color=colour, alpha=0.12, label=label if i == 0 else None)


def euler_rad(q: Array) -> Array:
    """(T, 4) unit quaternions q_WB (w, x, y, z) -> (T, 3) roll, pitch, yaw (Z-Y-X, FLU in ENU), rad."""
    w, x, y, z = (q[:, i] for i in range(4))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def running_mean(e: Array) -> Array:
    """The mean of e[:k+1] at each k: the MAE so far (its last value is the run's MAE)."""
    return np.cumsum(e) / np.arange(1, len(e) + 1) if len(e) else e


def error_axes(ax: Any, t: Array, e: Array, limits: dict[str, Any]) -> Array:
    """The position error on ax: each tick's (thin) against the max error gate, and its running
    mean, which ends at the MAE, against the MAE gate (the MAE gate judges the mean, not a tick).
    Returns the running mean."""
    mean = running_mean(e)
    ax.plot(t, e, color="tab:purple", lw=0.8, alpha=0.6, label="|p - p_ref|")
    ax.plot(t, mean, color="tab:green", lw=1.8, label="running mean (MAE so far)")
    if "mae_m" in limits:
        ax.axhline(float(limits["mae_m"]), color="tab:green", ls=":", label=f"MAE gate {limits['mae_m']} m")
    if "max_error_m" in limits:
        limit = limits["max_error_m"]
        ax.axhline(float(limit), color="tab:red", ls=":", label=f"max error gate {limit} m")
    top = max(float(np.nanmax(e)) if len(e) else 0.0, *[float(v) for v in limits.values()], 0.01)
    ax.set_ylim(0.0, top * 1.1)
    ax.set_ylabel("error (m)")
    mae = f"MAE {mean[-1]:.4f} m" if len(mean) else "nothing flown"
    ax.set_title(f"position error: the running mean ends at the MAE ({mae})")
    return mean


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
    end_label = f"end: {log.exit_status.name.lower()}" if crashed else "end"

    def save(fig: Any, name: str, inside: bool = False) -> None:
        """The figure with one legend below its axes (every curve and disturbance of every panel,
        once): the figure grows by the legend's rows, so that it covers no data (inside: the
        legend of its one axes where it covers least, for the XY path's square)."""
        # fixed margins in inches (the tick labels, the axis labels, the title): tight_layout
        # measured them with a draw of its own before savefig's
        handles: dict[str, Any] = {}
        for ax in [] if inside else fig.axes:
            for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(label, h)
        if inside:
            fig.axes[0].legend(fontsize=8)
        ncol = 3 if fig.get_size_inches()[0] >= 6.5 else 2
        rows = -(-len(handles) // ncol)
        extra = 0.19 * rows + (0.12 if rows else 0.0)  # inches under the x label
        w, h = fig.get_size_inches()
        fig.set_size_inches(w, h + extra)
        h += extra
        bottom = MARGIN_IN["bottom"] + extra
        fig.subplots_adjust(left=MARGIN_IN["left"] / w, right=1 - MARGIN_IN["right"] / w,
                            bottom=bottom / h, top=1 - MARGIN_IN["top"] / h)  # fmt: skip
        if handles:
            fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize=7,
                       frameon=False, bbox_to_anchor=(0.5, 0.02))  # fmt: skip
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        names.append(name)

    def marks(ax: Any, x: Array, y: Array) -> None:
        """The start (a circle) and the end (a square; a crash: a cross) of the flown curve."""
        if len(x):
            ax.plot([x[0]], [y[0]], "o", color="tab:green", markersize=7, label="start", zorder=5)
            ax.plot([x[-1]], [y[-1]], "kx" if crashed else "ks", markersize=8 if crashed else 6,
                    mew=2 if crashed else 1, label=end_label, zorder=5)  # fmt: skip

    def time_axes(rows: int = 1, height: float = 3.0) -> tuple[Any, Any]:
        fig, axes = plt.subplots(rows, 1, figsize=(7, height), sharex=True, squeeze=False)
        for ax in axes[:, 0]:
            _shade(ax, windows)
        axes[-1, 0].set_xlabel("t (s)")
        return fig, axes[:, 0]

    fig, ax = plt.subplots(figsize=(5.5, 5))
    if len(r) and np.ptp(r[:, :2], axis=0).max() < 1e-9:  # a hover: the reference is a point
        ax.plot(r[:1, 0], r[:1, 1], "+", color="tab:blue", markersize=14, mew=2, label="reference (hover point)")
    else:
        ax.plot(r[:, 0], r[:, 1], "--", color="tab:blue", label="reference")
    ax.plot(p[:, 0], p[:, 1], color="tab:red", label="flown")
    marks(ax, p[:, 0], p[:, 1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    both = np.vstack([p, r]) if len(p) else r
    if len(both):
        _span(ax, "x", both[:, 0])
        _span(ax, "y", both[:, 1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(f"{log.scenario}: XY path ({log.controller})")
    save(fig, "xy.png", inside=True)

    fig, (ax,) = time_axes()
    ax.plot(t, r[:, 2], "--", color="tab:blue", label="reference")
    ax.plot(t, p[:, 2], color="tab:red", label="flown")
    marks(ax, t, p[:, 2])
    if len(p):
        _span(ax, "y", np.concatenate([p[:, 2], r[:, 2]]))
    ax.set_ylabel("z (m)")
    ax.set_title("altitude")
    save(fig, "altitude.png")

    fig, (ax,) = time_axes(height=3.4)
    mean = error_axes(ax, t, position_error_m(log), limits)
    marks(ax, t, mean)
    save(fig, "error.png")

    fig, axes = time_axes(3, 5.6)
    att = np.degrees(euler_rad(log.state[:, QUAT])) if len(t) else np.zeros((0, 3))
    for i, ax in enumerate(axes):
        ax.plot(t, att[:, i], color="tab:red", lw=1.0, label="flown")
        ax.set_ylabel(f"{('roll', 'pitch', 'yaw')[i]} (deg)")
    axes[0].set_title("attitude, flown (no attitude setpoint is recorded)")
    save(fig, "attitude.png")

    ctbr = log.command_kind == "ctbr"
    fig, axes = time_axes(3, 5.6)
    rates = log.state[:, RATE]
    for i, ax in enumerate(axes):
        if ctbr:
            ax.plot(t, log.body_cmd[:, i], color="tab:blue", lw=1.0, label="commanded")
        ax.plot(t, rates[:, i], color="tab:red", lw=1.0, label="flown")
        ax.set_ylabel(f"w{'xyz'[i]} (rad/s)")
    axes[0].set_title("body rates (FLU): commanded and flown" if ctbr
                      else "body rates (FLU), flown: a wrench output commands torques (torques.png)")  # fmt: skip
    save(fig, "rates.png")

    if not ctbr:
        fig, axes = time_axes(3, 5.6)
        for i, ax in enumerate(axes):
            ax.plot(t, log.body_cmd[:, i] * 1e3, color="tab:blue", lw=1.0, label="commanded")
            ax.set_ylabel(f"t{'xyz'[i]} (mN m)")  # mN m: tick labels a small quad's torques leave room for
        axes[0].set_title("commanded body torques (FLU)")
        save(fig, "torques.png")

    fig, (ax,) = time_axes()
    for i in range(4):
        ax.plot(t, log.motor_thrusts_n[:, i], label=f"m{i + 1}")
    ax.set_ylabel("thrust (N)")
    ax.set_title("motor thrusts")
    save(fig, "motors.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    period_ms = log.control_dt_s * 1e3
    steps = log.step_ms
    missed = int(np.count_nonzero(steps > period_ms))
    ax.plot(t, steps, ".", color="tab:purple", markersize=2, label="controller step (wall clock)")
    if log.tick_late_ms is not None:
        ax.plot(t, log.tick_late_ms, ".", color="tab:orange", markersize=2, label="tick start, late by")
    ax.axhline(period_ms, color="tab:red", ls=":", label=f"deadline: the control period, {period_ms:g} ms")
    ax.set_ylim(0.0, max(float(steps.max()) if len(steps) else 0.0, period_ms) * 1.15)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("ms")
    ax.set_title(f"step time: {missed} of {len(steps)} steps over the deadline")
    save(fig, "step_time.png")
    return names
