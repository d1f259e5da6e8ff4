"""The batch executor against the local executor with the noise disturbances (issue 27, item 4):
the MAE and RMSE over many seeds, each executor's mean with its 95 % t interval, whether each mean
lies inside the other's interval, Welch's t p-value, the crash counts; and the same cell without
the noise (per seed, batch against single, within 1 % or 0.2 mm).

Parts (each writes its results into the JSON file, so that parts can be flown one at a time):

    px4      scenarios/circle_wind.yaml (px4_pid on px4_like: wind, actuator and process noise)
    paper    scenarios/paper/circle_wind.yaml (sa_mppi on rotorpy: Dryden, actuator and process
             noise), controller.nmpc_guidance.nmpc.solver = warp for both executors
    clean    the paper cell without the noise: dryden replaced by a steady wind of its mean,
             actuator_noise and process_noise removed (solver warp for both)
    clean_casadi  clean, the single flights on the file's own guidance solver (CasADi)
    wrench   clean, plus a constant body force and torque (the noise's path into the plant,
             deterministic: per seed, batch against single)
    quicklook  the noisy paper cell, 2 seeds, 3 s, the single flights on CasADi: the batch, the
             local executor, and the local executor drawing the batch's streams
    replay   the noisy paper cell, per seed: the batch against single flights whose disturbances
             draw the batch's own device streams (the same noise in both)
    streams  the noise itself, no flight: each batched noise slot against its single-vehicle
             object over many seeds at a fixed state (std, lag-1 autocorrelation), and the
             correlation between vehicles' streams

The local executor is what a `sampi suite --executor local` worker does for a run (harness.flight
build, harness.runner fly); the batch executor is what `--executor batch` does for a group (one
harness.batch.Batch of every seed, flown once). The runs are the suite's own (harness.suite.matrix
expand: the scenario's seed and the N - 1 after it). Metrics: harness.metrics.compute_metrics.

Usage (from the repository root, PYTHONPATH and SAMPI_FIXTURES set):

    python reports/batch/agreement.py run --parts px4,paper,clean --px4-seeds 100 --paper-seeds 50
    python reports/batch/agreement.py render     # reports/batch/agreement.md from the JSON
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
JSON_PATH = HERE / "agreement.json"
MD_PATH = HERE / "agreement.md"
FINDINGS = "<!-- findings: written by hand below this line; `render` keeps it -->"
PX4 = ROOT / "scenarios" / "circle_wind.yaml"
PAPER = ROOT / "scenarios" / "paper" / "circle_wind.yaml"
WARP_SOLVER = ("controller.nmpc_guidance.nmpc.solver", ["warp"])
NOISE = ("actuator_noise", "process_noise", "dryden")
PARTS = ("px4", "paper", "clean", "clean_casadi", "wrench", "replay", "quicklook", "streams")


def machine() -> dict[str, Any]:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import warp as wp

    return {"cpu": cpu, "cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "warp": wp.config.version}  # fmt: skip


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# ---- the runs -------------------------------------------------------------------------------


def steady(disturbances: list[dict[str, Any]], keep: tuple[str, ...]) -> list[dict[str, Any]]:
    """The disturbances with the noise types not in `keep` removed, and dryden (unless kept)
    replaced by a steady wind of its mean."""
    out: list[dict[str, Any]] = []
    for d in disturbances:
        if d["type"] == "dryden" and "dryden" not in keep:
            out.append({"type": "wind", "vel_w_mps": list(d["mean_wind_w_mps"]), "start_s": d.get("start_s", 0.0)})
        elif d["type"] in NOISE and d["type"] not in keep:
            continue
        else:
            out.append(d)
    return out


# the `wrench` part's constant body wrench: a few times the noise's per-step std (process_noise
# 0.02 N / 2e-4 N m; actuator_noise's torque about 6e-3 N m), on the force / torque path the noise takes
WRENCH = {"type": "body_force", "force_b_n": [0.3, -0.2, -0.5], "torque_b_nm": [0.002, -0.001, 0.0005]}


def runs(path: Path, seeds: int, duration_s: float | None, keep: tuple[str, ...] | None = None,
         add: list[dict[str, Any]] | None = None, warp_solver: bool = True) -> list[Any]:  # fmt: skip
    """The suite's runs of `path` (its seed and the seeds - 1 after it); solver warp where the
    controller has a guidance; keep: which noise disturbances to keep (None: the file's own);
    add: disturbances appended; warp_solver False: the file's own solver (the batch always solves
    with the Warp NMPC)."""
    from harness.scenario_io import load_scenario
    from harness.suite.matrix import expand

    sweeps: list[tuple[str, list[Any]]] = []
    if warp_solver and getattr(load_scenario(path).scenario.controller, "nmpc_guidance", None) is not None:
        sweeps.append(WARP_SOLVER)
    if keep is not None:
        base = [d.model_dump(mode="json") for d in load_scenario(path).scenario.disturbances]
        sweeps.append(("disturbances", [steady(base, keep) + (add or [])]))
    return expand([path], seeds=seeds, sweeps=sweeps, duration_s=duration_s)


def row(seed: int, log: Any, wall_s: float) -> dict[str, Any]:
    from harness.metrics import compute_metrics

    m = compute_metrics(log)
    return {"seed": seed, "mae_m": m.mae_m, "rmse_m": m.rmse_m, "exit": log.exit_status.value,
            "crashed": bool(m.crashed), "flown_s": m.flown_s, "wall_s": wall_s}  # fmt: skip


def fly_local(specs: list[Any]) -> list[dict[str, Any]]:
    """Each run as a local executor's worker flies it (harness.suite.worker._run)."""
    from harness.flight import build
    from harness.runner import fly

    out = []
    for s in specs:
        t0 = time.perf_counter()
        log = fly(build(s.loaded, device="cpu"))
        out.append(row(s.seed, log, time.perf_counter() - t0))
        print(f"  local seed {s.seed}: MAE {out[-1]['mae_m']:.5f} ({out[-1]['wall_s']:.1f} s)", file=sys.stderr)
    return out


def fly_batched(specs: list[Any]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Every run in one batch, as the batch executor flies a group."""
    from harness.batch import Batch

    t0 = time.perf_counter()
    batch = Batch([s.loaded for s in specs], "cpu")
    build_s = time.perf_counter() - t0
    result = batch.fly()
    per = result.info["wall_s"] / len(specs)
    info = {**{k: result.info[k] for k in ("vehicles", "device", "fly_s", "wall_s")}, "build_s": build_s}
    return [row(s.seed, lg, per) for s, lg in zip(specs, result.logs, strict=True)], info


def part(name: str, specs: list[Any]) -> dict[str, Any]:
    scn = specs[0].loaded.scenario
    print(f"{name}: {len(specs)} seeds, {scn.controller.type} on {scn.plant.type}, {scn.duration_s} s", file=sys.stderr)
    load0, t0 = load(), time.perf_counter()
    batch, info = fly_batched(specs)
    t1 = time.perf_counter()
    print(f"  batch: {t1 - t0:.0f} s", file=sys.stderr)
    local = fly_local(specs)
    return {
        "scenario": str(Path(specs[0].scenario_file).resolve().relative_to(ROOT)), "controller": scn.controller.type,
        "plant": scn.plant.type, "duration_s": scn.duration_s, "seeds": [s.seed for s in specs],
        "disturbances": [d.model_dump(mode="json") for d in scn.disturbances],
        "sweep": {k: v for k, v in specs[0].sweep.items() if k != "disturbances"},
        "batch": batch, "local": local, "batch_info": info, "batch_cpu_s": t1 - t0,
        "local_cpu_s": time.perf_counter() - t1, "load_before": load0, "load_after": load(),
    }  # fmt: skip


class DeviceStreams:
    """A single flight's disturbances drawn from the batch's own device streams: vehicle `seed`'s
    batched slots (harness.disturbances.batch_disturbances, a batch of one), stepped at the single
    flight's times with its float64 state rounded to float32; summed as Combined sums its parts."""

    def __init__(self, cfgs: list[Any], params: Any, seed: int, plant_dt_s: float, duration_s: float) -> None:
        import warp as wp

        from harness.core.batch import EFFECT_COLS
        from harness.disturbances import batch_disturbances

        self.wp, self.dt = wp, plant_dt_s
        self.slots = batch_disturbances([cfgs], [params], [seed], "cpu", duration_s=duration_s)
        with wp.ScopedDevice("cpu"):
            self.clock = wp.zeros(1, dtype=wp.int32)
            self.state = wp.zeros((1, 13), dtype=float)
            self.alive = wp.array(np.ones(1, dtype=np.int32), dtype=wp.int32)
            self.out = wp.zeros((1, EFFECT_COLS), dtype=float)
        for d in self.slots:
            d.reset()

    def effect(self, t_s: float, state: Any) -> Any:
        from harness.core import Effect

        self.clock.assign(np.array([round(t_s / self.dt)], dtype=np.int32))
        self.state.assign(np.asarray(state[:13], dtype=np.float32)[None, :])
        self.out.zero_()
        for d in self.slots:
            d.add(self.clock, self.dt, self.state, self.alive, self.out)
        e = self.out.numpy()[0].astype(np.float64)
        return Effect(e[0:3].copy(), e[3:6].copy(), e[6:9].copy())


def replay(specs: list[Any]) -> dict[str, Any]:
    """The noisy paper cell, per seed: the batch against single flights (the local executor's
    build and fly) whose disturbances are the batch's own device streams (DeviceStreams) in place
    of numpy's: the same noise in both, so what is left is the implementation."""
    import dataclasses

    from harness.flight import build
    from harness.plants import plant_params
    from harness.runner import fly

    load0, t0 = load(), time.perf_counter()
    batch, info = fly_batched(specs)
    t1 = time.perf_counter()
    local = []
    for s in specs:
        scn = s.loaded.scenario
        flight = build(s.loaded, device="cpu")
        params = plant_params(s.loaded.plant_vehicle or s.loaded.vehicle, scn.plant.mismatch)
        streams = DeviceStreams(list(scn.disturbances), params, scn.seed, 1.0 / scn.rates.plant_hz, scn.duration_s)
        t = time.perf_counter()
        log = fly(dataclasses.replace(flight, disturbances=streams))  # type: ignore[arg-type]  # duck: effect()
        local.append(row(s.seed, log, time.perf_counter() - t))
        print(f"  replay seed {s.seed}: MAE {local[-1]['mae_m']:.5f}", file=sys.stderr)
    scn = specs[0].loaded.scenario
    return {
        "scenario": str(Path(specs[0].scenario_file).resolve().relative_to(ROOT)), "controller": scn.controller.type,
        "plant": scn.plant.type, "duration_s": scn.duration_s, "seeds": [s.seed for s in specs],
        "disturbances": [d.model_dump(mode="json") for d in scn.disturbances], "sweep": dict(specs[0].sweep),
        "batch": batch, "local": local, "batch_info": info, "batch_cpu_s": t1 - t0,
        "local_cpu_s": time.perf_counter() - t1, "load_before": load0, "load_after": load(),
    }  # fmt: skip


def quicklook(specs: list[Any]) -> dict[str, Any]:
    """The earlier quick look again (the noisy paper cell, a few seeds, short flights, the single
    flights on the file's own solver, CasADi's gn): per seed the batch, the local executor's single
    flight (numpy's streams) and the same single flight drawing the batch's device streams."""
    out = replay(specs)
    out["replay"] = out.pop("local")
    out["local"] = fly_local(specs)
    return out


def _quicklook_md(res: dict[str, Any]) -> list[str]:
    lines = [
        f"### quicklook: the earlier quick look again: {res['controller']} on {res['plant']}, `{res['scenario']}` "
        f"with the noise, {res['duration_s']} s, the single flights on the file's own solver (CasADi gn)",
        "",
        f"Load average {res['load_before']} before, {res['load_after']} after.",
        "",
        "| seed | batch MAE (mm) | single, numpy's streams (the local executor) | single, the batch's device streams |",
        "|---|---|---|---|",
    ]
    for b, lo, rp in zip(res["batch"], res["local"], res["replay"], strict=True):
        lines.append(f"| {b['seed']} | {b['mae_m'] * 1e3:.4f} | {lo['mae_m'] * 1e3:.4f} "
                     f"({(b['mae_m'] / lo['mae_m'] - 1) * 100:+.1f} %) | {rp['mae_m'] * 1e3:.4f} "
                     f"({(b['mae_m'] / rp['mae_m'] - 1) * 100:+.3f} %) |")  # fmt: skip
    return [*lines, ""]


# ---- the noise itself -----------------------------------------------------------------------


def streams(n_seeds: int = 200, steps: int = 4000) -> dict[str, Any]:
    """Each batched noise slot of the paper cell against its single-vehicle object over n_seeds
    seeds, at a fixed state (hovering at 1 m, at rest: the Dryden airspeed is its mean wind's),
    `steps` plant steps at 1 kHz: the std of each effect column over seeds and steps, the lag-1
    (and for dryden lag-100) autocorrelation, and the largest |correlation| between two
    vehicles' streams in the batch."""
    import warp as wp

    from harness.core import hover_state
    from harness.core.batch import EFFECT_COLS
    from harness.disturbances import batch_disturbances, make_disturbances
    from harness.plants import plant_params
    from harness.scenario_io import load_scenario

    loaded = load_scenario(PAPER)
    params = plant_params(loaded.plant_vehicle or loaded.vehicle, loaded.scenario.plant.mismatch)  # type: ignore[attr-defined]
    cfgs = list(loaded.scenario.disturbances)
    seeds = list(range(1000, 1000 + n_seeds))
    x = hover_state(np.array([0.0, 0.0, 1.0]), 0.0)
    dt_s = 1e-3
    # single: each disturbance alone, its own generator (make_disturbances' i-th child)
    single = np.zeros((len(cfgs), n_seeds, steps, EFFECT_COLS))
    for j, seed in enumerate(seeds):
        dist = make_disturbances(cfgs, params, seed)
        for k in range(steps):
            for i, p in enumerate(dist.parts):
                e = p.effect(k * dt_s, x)
                single[i, j, k] = np.concatenate([e.force_b_n, e.torque_b_nm, e.air_vel_w_mps])
    slots = batch_disturbances([cfgs] * n_seeds, [params] * n_seeds, seeds, "cpu")
    batched = np.zeros_like(single)
    with wp.ScopedDevice("cpu"):
        state = wp.array(np.tile(x, (n_seeds, 1)).astype(np.float32), dtype=float)
        alive = wp.array(np.ones(n_seeds, dtype=np.int32), dtype=wp.int32)
        effect = wp.zeros((n_seeds, EFFECT_COLS), dtype=float)
        clock = wp.zeros(1, dtype=wp.int32)
        for d in slots:
            d.reset()
        for k in range(steps):
            clock.assign(np.array([k], dtype=np.int32))
            for i, d in enumerate(slots):
                effect.zero_()
                d.add(clock, dt_s, state, alive, effect)
                batched[i, :, k] = effect.numpy()
    out: dict[str, Any] = {"seeds": n_seeds, "steps": steps, "plant_dt_s": dt_s, "slots": []}
    for i, cfg in enumerate(cfgs):
        cols = [c for c in range(EFFECT_COLS) if single[i, :, :, c].std() > 0 or batched[i, :, :, c].std() > 0]
        entry: dict[str, Any] = {"type": cfg.type, "columns": cols}  # type: ignore[attr-defined]
        for name, a in (("single", single[i]), ("batch", batched[i])):
            dev = a[:, :, cols] - a[:, :, cols].mean(axis=(0, 1))
            lags = (1, 100) if cfg.type == "dryden" else (1,)  # type: ignore[attr-defined]
            entry[name] = {
                "mean": a[:, :, cols].mean(axis=(0, 1)).tolist(),
                "std": a[:, :, cols].std(axis=(0, 1)).tolist(),
                "increment_std": np.diff(a[:, :, cols], axis=1).std(axis=(0, 1)).tolist(),
                **{f"autocorr_lag{lag}": [float((dev[:, lag:, c] * dev[:, :-lag, c]).mean() / dev[:, :, c].var())
                                          for c in range(len(cols))] for lag in lags},
            }  # fmt: skip
        # between vehicles: the first noisy column's step increments (dryden's are its fresh
        # noise; white noise's are the noise's own), vehicle against vehicle
        c0 = cols[0]
        z = np.diff(batched[i, :, :, c0], axis=1)
        z = (z - z.mean(axis=1, keepdims=True)) / np.maximum(z.std(axis=1, keepdims=True), 1e-30)
        corr = z @ z.T / z.shape[1]
        np.fill_diagonal(corr, 0.0)
        entry["batch_max_abs_corr_between_vehicles"] = float(np.abs(corr).max())
        entry["identical_streams"] = int(sum(np.array_equal(batched[i, a], batched[i, b])
                                             for a in range(n_seeds) for b in range(a + 1, n_seeds)))  # fmt: skip
        if cfg.type == "dryden":  # type: ignore[attr-defined]
            dry = make_disturbances(cfgs, params, seeds[0]).parts[i]
            for name, arr in (("single", single[i]), ("batch", batched[i])):
                entry[name].update(dryden_innovations(dry, arr[:, :, 6:9].astype(np.float64), dt_s))
        out["slots"].append(entry)
    return out


def dryden_innovations(dry: Any, air_w_mps: np.ndarray, dt_s: float) -> dict[str, list[float]]:
    """Dryden's fresh noise recovered from its air velocity at rest (seeds, steps, 3): xi = axes^T
    (air - mean), the airspeed |air| (the vehicle at rest), a = exp(-dt V / L), and
    (xi' - a xi) / (sigma sqrt(1 - a^2)), which is N(0, 1) for the single flight's Dryden: its std
    per axis (`innovation_std`, 1 expected; about 0.1 % from 1 by chance at 800,000 draws, while the
    airspeed's own spread keeps the raw increments' std a few % apart between two seed sets), and
    the first draw's std over the seeds in units of sigma (`stationary_std`, 1 expected)."""
    sigma, length = dry.scales(1.0)
    xi = (air_w_mps - dry.mean) @ dry.axes
    speed = np.linalg.norm(air_w_mps, axis=-1)[:, :-1, None]
    a = np.exp(-dt_s * speed / length)
    e = (xi[:, 1:] - a * xi[:, :-1]) / (sigma * np.sqrt(1.0 - a * a))
    return {"innovation_std": e.std(axis=(0, 1)).tolist(), "stationary_std": (xi[:, 0].std(axis=0) / sigma).tolist()}


# ---- statistics and the report --------------------------------------------------------------


def stats(x: list[float]) -> dict[str, float]:
    from scipy import stats as st

    a = np.asarray(x, dtype=float)
    n = a.size
    mean, sd = float(a.mean()), float(a.std(ddof=1)) if n > 1 else float("nan")
    half = float(st.t.ppf(0.975, n - 1) * sd / np.sqrt(n)) if n > 1 else float("nan")
    return {"n": n, "mean": mean, "sd": sd, "lo": mean - half, "hi": mean + half}


def compare(batch: list[float], local: list[float]) -> dict[str, Any]:
    from scipy import stats as st

    b, lo = stats(batch), stats(local)
    p = float(st.ttest_ind(batch, local, equal_var=False).pvalue)
    return {"batch": b, "local": lo, "batch_in_local": lo["lo"] <= b["mean"] <= lo["hi"],
            "local_in_batch": b["lo"] <= lo["mean"] <= b["hi"], "welch_p": p,
            "ratio": b["mean"] / lo["mean"]}  # fmt: skip


def judge_noisy(res: dict[str, Any]) -> dict[str, Any]:
    ok_b = [r for r in res["batch"] if not r["crashed"]]
    ok_l = [r for r in res["local"] if not r["crashed"]]
    out: dict[str, Any] = {m: compare([r[m] for r in ok_b], [r[m] for r in ok_l]) for m in ("mae_m", "rmse_m")}
    out["crashes"] = {"batch": len(res["batch"]) - len(ok_b), "local": len(res["local"]) - len(ok_l)}
    # the same seed in both: the disturbance streams differ (numpy's against the device's), the rest is the same
    both = {r["seed"]: r for r in ok_l}
    d = [r["mae_m"] - both[r["seed"]]["mae_m"] for r in ok_b if r["seed"] in both]
    out["paired_mae_diff"] = stats(d) if len(d) > 1 else None
    return out


def judge_clean(res: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for b, lo in zip(res["batch"], res["local"], strict=True):
        close = {m: abs(b[m] - lo[m]) <= max(0.01 * abs(lo[m]), 2e-4) for m in ("mae_m", "rmse_m")}
        out.append({"seed": b["seed"], "batch_mae_m": b["mae_m"], "local_mae_m": lo["mae_m"],
                    "rel_mae": b["mae_m"] / lo["mae_m"] - 1.0, "batch_rmse_m": b["rmse_m"],
                    "local_rmse_m": lo["rmse_m"], "rel_rmse": b["rmse_m"] / lo["rmse_m"] - 1.0,
                    "exit": (b["exit"], lo["exit"]), "within": all(close.values())})  # fmt: skip
    return out


def _ci(s: dict[str, float], scale: float = 1e3) -> str:
    return f"{s['mean'] * scale:.3f} [{s['lo'] * scale:.3f}, {s['hi'] * scale:.3f}]"


def _noisy_md(name: str, res: dict[str, Any]) -> list[str]:
    j = judge_noisy(res)
    lines = [
        f"### {name}: {res['controller']} on {res['plant']}, `{res['scenario']}`, {res['duration_s']} s, "
        f"seeds {res['seeds'][0]}-{res['seeds'][-1]} ({len(res['seeds'])})",
        "",
        f"Disturbances: {', '.join(d['type'] for d in res['disturbances'])}; sweep {res['sweep'] or 'none'}. "
        f"Batch: one batch of {res['batch_info']['vehicles']} vehicles, {res['batch_cpu_s']:.0f} s wall; "
        f"local: {res['local_cpu_s']:.0f} s wall ({res['local_cpu_s'] / len(res['seeds']):.1f} s a flight); "
        f"load average {res['load_before']} before, {res['load_after']} after.",
        "",
        "| metric (mm) | batch mean [95 % t] | local mean [95 % t] | batch / local | batch mean in local's | "
        "local mean in batch's | Welch p |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in ("mae_m", "rmse_m"):
        c = j[m]
        lines.append(f"| {m[:-2].upper()} | {_ci(c['batch'])} | {_ci(c['local'])} | {c['ratio']:.3f} | "
                     f"{'yes' if c['batch_in_local'] else 'NO'} | {'yes' if c['local_in_batch'] else 'NO'} | "
                     f"{c['welch_p']:.3g} |")  # fmt: skip
    cr = j["crashes"]
    lines += ["", f"Crashes: batch {cr['batch']}, local {cr['local']} (of {len(res['seeds'])}; the statistics "
              "are over the completed flights)."]  # fmt: skip
    if j["paired_mae_diff"] is not None:
        lines += [f"Paired by seed (batch - local MAE, the same seed; the disturbance streams differ): "
                  f"{_ci(j['paired_mae_diff'])} mm."]  # fmt: skip
    both = j["mae_m"]["batch_in_local"] and j["mae_m"]["local_in_batch"]
    both_r = j["rmse_m"]["batch_in_local"] and j["rmse_m"]["local_in_batch"]
    lines += [
        "",
        f"**Issue 27's criterion (each mean inside the other's 95 % interval): MAE "
        f"{'agrees' if both else 'DOES NOT agree'}, RMSE {'agrees' if both_r else 'DOES NOT agree'}.**",
        "",
    ]
    return lines


PER_SEED = {
    "clean": ("without the noise", "Without the noise"),
    "wrench": ("without the noise, plus a constant body wrench", "Without the noise, with a constant body wrench"),
    "clean_casadi": ("without the noise, the single flights on the file's own solver (CasADi), the batch on Warp's",
                     "Without the noise, CasADi single flights against the Warp batch"),
    "replay": ("with the noise, the single flights drawing the batch's device streams",
               "With the batch's own streams in the single flights"),
}  # fmt: skip


def _clean_md(name: str, res: dict[str, Any]) -> list[str]:
    rows = judge_clean(res)
    what, verdict_what = PER_SEED[name]
    lines = [
        f"### {name}: {res['controller']} on {res['plant']}, `{res['scenario']}` {what}, {res['duration_s']} s",
        "",
        f"Disturbances: {', '.join(d['type'] for d in res['disturbances'])} ({json.dumps(res['disturbances'])}); "
        f"sweep {res['sweep'] or 'none'}. One batch of {res['batch_info']['vehicles']}; load average "
        f"{res['load_before']} before, {res['load_after']} after.",
        "",
        "| seed | batch MAE (mm) | single MAE (mm) | MAE diff | batch RMSE (mm) | single RMSE (mm) | RMSE diff | "
        "exits | within 1 % / 0.2 mm |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['batch_mae_m'] * 1e3:.4f} | {r['local_mae_m'] * 1e3:.4f} | "
                     f"{r['rel_mae'] * 100:+.2f} % | {r['batch_rmse_m'] * 1e3:.4f} | {r['local_rmse_m'] * 1e3:.4f} | "
                     f"{r['rel_rmse'] * 100:+.2f} % | {r['exit'][0]} / {r['exit'][1]} | "
                     f"{'yes' if r['within'] else 'NO'} |")  # fmt: skip
    ok = all(r["within"] for r in rows)
    verdict = "every seed within" if ok else "NOT all within"
    lines += ["", f"**{verdict_what}, batch against single per seed: {verdict} 1 % (or 0.2 mm).**", ""]
    return lines


def _streams_md(res: dict[str, Any]) -> list[str]:
    lines = [
        f"### streams: the paper cell's noise slots alone, {res['seeds']} seeds x {res['steps']} plant steps "
        "(1 kHz), fixed state (hover at 1 m, at rest)",
        "",
        "| disturbance | effect columns | std single | std batch | increment std single | increment std batch | "
        "lag-1 autocorr single | lag-1 batch | lag-100 single | lag-100 batch | "
        "max abs corr of 2 vehicles' increments (batch) | identical vehicle pairs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def f(v: list[float]) -> str:
        return ", ".join(f"{x:.4g}" for x in v)

    for s in res["slots"]:
        si, ba = s["single"], s["batch"]
        l100 = (f(si["autocorr_lag100"]), f(ba["autocorr_lag100"])) if "autocorr_lag100" in si else ("-", "-")
        lines.append(f"| {s['type']} | {s['columns']} | {f(si['std'])} | {f(ba['std'])} | "
                     f"{f(si['increment_std'])} | {f(ba['increment_std'])} | "
                     f"{f(si['autocorr_lag1'])} | {f(ba['autocorr_lag1'])} | {l100[0]} | {l100[1]} | "
                     f"{s['batch_max_abs_corr_between_vehicles']:.3f} | {s['identical_streams']} |")  # fmt: skip
    for s in res["slots"]:
        if "innovation_std" in s["single"]:
            si, ba = s["single"], s["batch"]
            lines += [
                "",
                f"dryden's fresh noise recovered from its output (standardized innovations (xi' - a xi) / "
                f"(sigma sqrt(1 - a^2)), u, v, w; 1 expected): std single {f(si['innovation_std'])}, batch "
                f"{f(ba['innovation_std'])}; the first draw's std over the seeds / sigma: single "
                f"{f(si['stationary_std'])}, batch {f(ba['stationary_std'])}.",
            ]
    return [*lines, ""]


def render() -> None:
    data = json.loads(JSON_PATH.read_text())
    kept = ""
    if MD_PATH.exists() and FINDINGS in MD_PATH.read_text():
        kept = MD_PATH.read_text().split(FINDINGS, 1)[1]
    m = data["machine"]
    lines = [
        "# The batch executor against the local executor, with and without the noise disturbances",
        "",
        "Issue 27, item 4. Written by `reports/batch/agreement.py render` from `reports/batch/agreement.json`.",
        "",
        f"Machine: {m['cpu']}, {m['cpus']} CPUs (shared with other engineers), {m['platform']}, Python {m['python']}, "
        f"Warp {m['warp']}, Warp's CPU device for both executors.",
        "",
        "Runs (each part's date and load are its own):",
        "",
    ]
    for name, r in data["parts"].items():
        lines.append(f"- {name}: `{r['command']}` on {r['date']}")
    lines += [""]
    for name, r in data["parts"].items():
        res = r["result"]
        if name == "streams":
            lines += _streams_md(res)
        elif name == "quicklook":
            lines += _quicklook_md(res)
        elif name in PER_SEED:
            lines += _clean_md(name, res)
        else:
            lines += _noisy_md(name, res)
    MD_PATH.write_text("\n".join(lines) + "\n" + FINDINGS + (kept or "\n"))
    print(f"wrote {MD_PATH}", file=sys.stderr)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--parts", default="px4,paper,clean,streams")
    r.add_argument("--px4-seeds", type=int, default=100)
    r.add_argument("--px4-duration", type=float, default=None, help="override duration_s (default: the file's)")
    r.add_argument("--paper-seeds", type=int, default=50)
    r.add_argument("--paper-duration", type=float, default=None)
    r.add_argument("--clean-seeds", type=int, default=5)
    r.add_argument("--quick-seeds", type=int, default=2)
    r.add_argument("--quick-duration", type=float, default=3.0)
    r.add_argument("--stream-seeds", type=int, default=200)
    sub.add_parser("render")
    args = ap.parse_args(argv)
    if args.cmd == "render":
        render()
        return
    parts = args.parts.split(",")
    unknown = [p for p in parts if p not in PARTS]
    if unknown:  # before anything flies
        ap.error(f"--parts: unknown part {unknown[0]!r} (got {args.parts}; known: {', '.join(PARTS)})")
    data = json.loads(JSON_PATH.read_text()) if JSON_PATH.exists() else {"parts": {}}
    data["machine"] = machine()
    command = "python reports/batch/agreement.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    for name in parts:
        date = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        jobs: list[tuple[str, Any]]
        if name == "px4":
            jobs = [(name, lambda: part("px4", runs(PX4, args.px4_seeds, args.px4_duration)))]
        elif name == "paper":
            jobs = [(name, lambda: part("paper", runs(PAPER, args.paper_seeds, args.paper_duration)))]
        elif name == "clean":
            jobs = [(name, lambda: part("clean", runs(PAPER, args.clean_seeds, args.paper_duration, keep=())))]
        elif name == "clean_casadi":
            jobs = [(name, lambda: part("clean_casadi", runs(PAPER, args.clean_seeds, args.paper_duration, keep=(),
                                                              warp_solver=False)))]  # fmt: skip
        elif name == "wrench":
            jobs = [(name, lambda: part("wrench", runs(PAPER, args.clean_seeds, args.paper_duration, keep=(),
                                                        add=[WRENCH])))]  # fmt: skip
        elif name == "replay":
            jobs = [(name, lambda: replay(runs(PAPER, args.clean_seeds, args.paper_duration)))]
        elif name == "quicklook":
            jobs = [(name, lambda: quicklook(runs(PAPER, args.quick_seeds, args.quick_duration, warp_solver=False)))]
        elif name == "streams":
            jobs = [(name, lambda: streams(args.stream_seeds))]
        else:  # PARTS and this chain name the same parts
            raise AssertionError(name)
        for key, job in jobs:
            result = job()
            data["parts"][key] = {"command": command, "date": date, "result": result}
            JSON_PATH.write_text(json.dumps(data, indent=1) + "\n")
    render()


if __name__ == "__main__":
    main()
