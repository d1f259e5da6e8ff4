"""Does the nested rollouts' variance S say anything that the mean cost J-bar does not? Flies one
scenario with the MPPI controller and, after every control step, reads the engine's per-sample
mean J-bar and variance S (Eq. 12, the L nested rollouts) and correlates them over the samples:
over all K, and over the n best by J-bar (the samples that carry the weight of Eq. 6). With the
additive disturbance alone S is nearly a quadratic form of the sample's own tracking error, and
the correlation is high: penalizing S then only re-weights Q (issue 25). Prints, for each
setting, the median over the flight's steps and the flight's MAE.

    python reports/paper/rollout_corr.py scenarios/paper/star_composite.yaml --seed 101 \\
        --set "" --set thrust_gain_std=0.1 --set rate_w_std_radps=0.08,0.08,0.08

Each --set is one setting: controller fields `name=value` separated by spaces (a value with
commas is a tuple); "" flies the scenario's controller as it is. Output: reports/paper/rollout_corr.md."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from harness.flight import build
from harness.metrics import mae_m
from harness.runner import fly
from harness.scenario import Scenario
from harness.scenario_io import load_scenario


def _value(text: str) -> Any:
    if "," in text:
        return tuple(float(v) for v in text.split(","))
    try:
        return float(text)
    except ValueError:
        return text


def fly_and_correlate(path: str, seed: int, fields: dict[str, Any], best: int) -> dict[str, float]:
    loaded = load_scenario(path)
    data = loaded.scenario.model_dump(by_alias=True)
    data["seed"] = seed
    data["controller"] = {**data["controller"], **fields}
    loaded = loaded.model_copy(update={"scenario": Scenario.model_validate(data)})
    flight = build(loaded, "cpu")
    ctrl = flight.controller
    ctrl = getattr(ctrl, "inner", ctrl)  # behind a rig's delay compensation
    engine = ctrl.engine  # type: ignore[attr-defined,union-attr]
    all_k: list[float] = []
    top: list[float] = []
    update = ctrl.update

    def recorded(*args: Any) -> Any:
        out = update(*args)
        mean = engine.mean.numpy().astype(float)
        var = engine.var.numpy().astype(float)
        ok = np.isfinite(mean) & np.isfinite(var)
        mean, var = mean[ok], var[ok]
        if mean.size > best and np.ptp(var) > 0:
            all_k.append(float(np.corrcoef(mean, var)[0, 1]))
            i = np.argsort(mean)[:best]
            top.append(float(np.corrcoef(mean[i], var[i])[0, 1]))
        return out

    ctrl.update = recorded  # type: ignore[method-assign]
    log = fly(flight)
    return {
        "corr_all": float(np.median(all_k)),
        "corr_best": float(np.median(top)),
        "corr_best_p25": float(np.percentile(top, 25)),
        "corr_best_p75": float(np.percentile(top, 75)),
        "steps": len(top),  # the steps with a spread of S (all, unless L = 1)
        "mae_m": mae_m(log),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--best", type=int, default=20)
    ap.add_argument("--set", action="append", default=[], dest="sets")
    args = ap.parse_args()
    print(f"| controller fields | corr(J-bar, S), all K | best {args.best} (median [p25, p75]) | steps | MAE (m) |")
    print("|---|---|---|---|---|")
    for s in args.sets or [""]:
        fields = {k: _value(v) for k, v in (kv.split("=", 1) for kv in s.split())}
        r = fly_and_correlate(args.scenario, args.seed, fields, args.best)
        best = f"{r['corr_best']:.2f} [{r['corr_best_p25']:.2f}, {r['corr_best_p75']:.2f}]"
        row = f"| {s or '(as the scenario)'} | {r['corr_all']:.2f} | {best} | {r['steps']} | {r['mae_m']:.4f} |"
        print(row, flush=True)


if __name__ == "__main__":
    main()
