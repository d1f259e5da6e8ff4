"""How well a plant predicts the logged vehicle: the logged body-rate and thrust setpoints driven
through the plant's own rate loop, open loop, from the logged state at the start of each window.

Windows of WINDOW_LENGTHS_S start every WINDOW_STEP_S inside the segment; each window's plant
starts at the logged (interpolated) state with its motors at hover and its rate-loop integrator
empty, steps at plant_hz with the setpoints held as logged (the thrust in newtons through the
vehicle's thrust map), and is compared with the log at the window's end: the position error and
the attitude error (the angle between the attitudes). Beside it, a constant-velocity
extrapolation (position along the initial velocity, attitude turning at the initial body rate):
a plant that does not beat it predicts nothing. Windows that come within NEAR_GROUND_M of the
ground (LogSeries.ground_z_m) are left out (the plants have no ground contact).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.core import CTBR, POS, QUAT, RATE, VEL, Array, Effect, VehicleParams, quat_mul_rows
from harness.logs import LogError
from harness.logs.judge import Segment, state_on_grid, thrust_n
from harness.logs.series import LogSeries, Signal
from harness.plants import PLANTS, PlantBuildError, make_plant

WINDOW_LENGTHS_S = (0.5, 1.0)
WINDOW_STEP_S = 0.25
NEAR_GROUND_M = 0.1
PLANT_HZ = 1000


@dataclass(frozen=True)
class Window:
    t0_s: float  # log time of the start
    length_s: float
    pos_err_m: float
    att_err_rad: float
    cv_pos_err_m: float  # constant-velocity extrapolation
    cv_att_err_rad: float


@dataclass
class PlantReplay:
    plant: str
    vehicle: str
    windows: list[Window] = field(default_factory=list)

    def stats(self, length_s: float) -> dict[str, Any]:
        ws = [w for w in self.windows if abs(w.length_s - length_s) < 1e-9]
        if not ws:
            return {"windows": 0}

        def q(key: str, p: float, deg: bool = False) -> float:
            v = np.array([getattr(w, key) for w in ws])
            return float(np.percentile(v, p) * (180 / math.pi if deg else 1.0))

        out: dict[str, Any] = {"windows": len(ws)}
        for key, deg in (("pos_err_m", False), ("att_err_rad", True), ("cv_pos_err_m", False),
                         ("cv_att_err_rad", True)):  # fmt: skip
            name = key.replace("_rad", "_deg") if deg else key
            out[f"{name}_median"] = q(key, 50, deg)
            out[f"{name}_p90"] = q(key, 90, deg)
        out["beats_constant_velocity"] = bool(out["pos_err_m_median"] < out["cv_pos_err_m_median"])
        return out


def window_starts(series: LogSeries, seg: Segment, length_s: float, step_s: float = WINDOW_STEP_S) -> Array:
    """Start times (m,) of the windows of length_s inside the segment, clear of the ground and with
    setpoints throughout."""
    rates = rate_command(series)
    t_lo = max(seg.t0_s, float(rates.t_s[0]), float(series.pos_w_m.t_s[0]))
    t_hi = min(seg.t1_s, float(rates.t_s[-1]), float(series.pos_w_m.t_s[-1])) - length_s
    if t_hi < t_lo:
        return np.zeros(0)
    starts = t_lo + step_s * np.arange(math.floor((t_hi - t_lo) / step_s + 1e-9) + 1)
    ground = series.ground_z_m
    keep = []
    for t0 in starts:
        z = series.pos_w_m.interp(np.linspace(t0, t0 + length_s, 11))[:, 2]
        keep.append(bool(np.all(z > ground + NEAR_GROUND_M)))
    return starts[np.array(keep, dtype=bool)] if len(starts) else starts


def plant_config(name: str) -> Any:
    """The plant's default config, its model files (a RotorPy params file, a JSBSim aircraft)
    resolved in the shipped fixtures as a scenario's are."""
    from harness.scenario_io import fixtures_dir

    cfg = PLANTS[name].config.model_validate({"type": name})
    updates = {}
    for key, (folder, suffix) in getattr(type(cfg), "model_files", {}).items():
        value = str(getattr(cfg, key))
        p = Path(value)
        if not (p.suffix == suffix or len(p.parts) > 1):
            p = fixtures_dir() / folder / f"{value}{suffix}"
        updates[key] = str(p)
    return cfg.model_copy(update=updates) if updates else cfg


def rate_command(series: LogSeries) -> Signal:
    """The body-rate command to replay: the logged setpoint; a run folder without one, its measured
    rates (the replay then says so). Raises LogError."""
    if series.rate_sp_b_radps is not None:
        return series.rate_sp_b_radps
    if series.kind == "run" and series.rate_b_radps is not None:
        return series.rate_b_radps
    lacks = series.missing.get("rate setpoint")
    raise LogError(f"{series.source}: no body-rate setpoint to replay (the log lacks {lacks})")


def _angle(q_a: Array, q_b: Array) -> Array:
    """The rotation angle between attitude rows (m, 4), rad."""
    d = np.abs(np.sum(q_a * q_b, axis=1)) / (np.linalg.norm(q_a, axis=1) * np.linalg.norm(q_b, axis=1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def _rotate_by_rate(q0: Array, rate_b_radps: Array, dt_s: float) -> Array:
    """q0 turned at a constant body rate for dt_s: q0 (x) exp(omega dt / 2)."""
    w = np.asarray(rate_b_radps, dtype=float)
    angle = float(np.linalg.norm(w) * dt_s)
    axis = w / np.linalg.norm(w) if angle > 0 else np.array([1.0, 0.0, 0.0])
    dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    return quat_mul_rows(q0, dq)[0]


def replay(series: LogSeries, plant_name: str, vehicle: VehicleParams, seg: Segment,
           lengths_s: tuple[float, ...] = WINDOW_LENGTHS_S, step_s: float = WINDOW_STEP_S,
           plant_hz: int = PLANT_HZ) -> PlantReplay:  # fmt: skip
    """Every window of every length through one plant. Raises LogError."""
    if plant_name not in PLANTS:
        raise LogError(f"--plant {plant_name}: unknown (known: {', '.join(PLANTS.names())})")
    config = plant_config(plant_name)
    try:
        make_plant(config, vehicle)  # type: ignore[arg-type]
    except PlantBuildError as e:
        raise LogError(f"--plant {plant_name}: {e}") from None
    rates_sig = rate_command(series)
    out = PlantReplay(plant_name, vehicle.name)
    dt = 1.0 / plant_hz
    still = Effect()
    for length in lengths_s:
        starts = window_starts(series, seg, length, step_s)
        steps = round(length * plant_hz)
        for t0 in starts:
            t_steps = t0 + dt * np.arange(steps)
            rates = rates_sig.hold(t_steps)
            thrust = thrust_n(series, t_steps, vehicle)
            if not (np.isfinite(rates).all() and np.isfinite(thrust).all()):
                continue
            x0, x1 = state_on_grid(series, np.array([t0, t0 + length]))
            if not (np.isfinite(x0).all() and np.isfinite(x1).all()):
                continue
            plant = make_plant(config, vehicle)  # type: ignore[arg-type]
            plant.reset(x0)
            with np.errstate(over="ignore", invalid="ignore"):
                for k in range(steps):
                    plant.step(dt, CTBR(float(thrust[k]), rates[k]), still)
            xp = plant.state
            cv_q = _rotate_by_rate(x0[QUAT], x0[RATE], length)
            out.windows.append(Window(
                t0_s=float(t0), length_s=length,
                pos_err_m=float(np.linalg.norm(xp[POS] - x1[POS])),
                att_err_rad=float(_angle(xp[None, QUAT], x1[None, QUAT])[0]),
                cv_pos_err_m=float(np.linalg.norm(x0[POS] + length * x0[VEL] - x1[POS])),
                cv_att_err_rad=float(_angle(cv_q[None], x1[None, QUAT])[0]),
            ))  # fmt: skip
    return out


COLUMNS = ("plant", "vehicle", "window s", "windows", "pos err median m", "pos err p90 m", "att err median deg",
           "att err p90 deg", "const-vel pos median m", "const-vel att median deg", "beats const-vel")  # fmt: skip


def table_rows(results: list[PlantReplay], lengths_s: tuple[float, ...] = WINDOW_LENGTHS_S) -> list[list[str]]:
    rows = []
    for r in results:
        for length in lengths_s:
            s = r.stats(length)
            if not s["windows"]:
                rows.append([r.plant, r.vehicle, f"{length:g}", "0", *["-"] * 6, "-"])
                continue
            rows.append([r.plant, r.vehicle, f"{length:g}", str(s["windows"]), f"{s['pos_err_m_median']:.3f}",
                         f"{s['pos_err_m_p90']:.3f}", f"{s['att_err_deg_median']:.2f}", f"{s['att_err_deg_p90']:.2f}",
                         f"{s['cv_pos_err_m_median']:.3f}", f"{s['cv_att_err_deg_median']:.2f}",
                         "yes" if s["beats_constant_velocity"] else "NO"])  # fmt: skip
    return rows


def write(out_dir: Path, series: LogSeries, seg: Segment, results: list[PlantReplay], notes: list[str],
          lengths_s: tuple[float, ...] = WINDOW_LENGTHS_S) -> list[str]:  # fmt: skip
    """replay.md, replay.json and replay.png; returns the file names."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, len(lengths_s), figsize=(5.5 * len(lengths_s), 6), squeeze=False, sharex=True)
    for j, length in enumerate(lengths_s):
        cv_drawn = False
        for r in results:
            ws = [w for w in r.windows if abs(w.length_s - length) < 1e-9]
            if not ws:
                continue
            t = [w.t0_s for w in ws]
            axes[0, j].plot(t, [w.pos_err_m for w in ws], lw=1.2, label=f"{r.plant} / {r.vehicle}")
            axes[1, j].plot(t, [math.degrees(w.att_err_rad) for w in ws], lw=1.2, label=f"{r.plant} / {r.vehicle}")
            if not cv_drawn:
                axes[0, j].plot(t, [w.cv_pos_err_m for w in ws], "k--", lw=1, label="constant velocity")
                axes[1, j].plot(t, [math.degrees(w.cv_att_err_rad) for w in ws], "k--", lw=1, label="constant rate")
                cv_drawn = True
        axes[0, j].set_title(f"{length:g} s windows", fontsize=9)
        axes[0, j].set_ylabel("position error at the end (m)")
        axes[1, j].set_ylabel("attitude error at the end (deg)")
        axes[1, j].set_xlabel("window start, log time (s)")
        for ax in axes[:, j]:
            ax.set_yscale("log")
            ax.legend(fontsize=7)
    fig.suptitle(f"replay of {Path(series.source).name}: {seg.label}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_dir / "replay.png", dpi=100)
    plt.close(fig)
    rows = table_rows(results, lengths_s)
    lines = [f"# replay: {Path(series.source).name}", "", f"{seg.label}; state: {series.state_source}.", ""]
    lines += [f"- {n}" for n in notes] + [""]
    lines += ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", "![replay](replay.png)", ""]
    (out_dir / "replay.md").write_text("\n".join(lines))
    payload = {
        "source": series.source, "segment": asdict(seg), "state": series.state_source, "notes": notes,
        "results": [{"plant": r.plant, "vehicle": r.vehicle, **{f"{L:g}s": r.stats(L) for L in lengths_s},
                     "windows": [asdict(w) for w in r.windows]} for r in results],
    }  # fmt: skip
    (out_dir / "replay.json").write_text(json.dumps(payload, indent=2) + "\n")
    return ["replay.md", "replay.json", "replay.png"]
