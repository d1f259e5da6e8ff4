"""PNG plots of a flight."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from harness.flightlog import FlightLog
from harness.metrics import position_error_m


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
