"""The evaluation matrix: scenario files x controllers x plants x seeds x sweep values -> runs.

Everything here is checked before anything runs: an unknown controller or plant, a sweep key
that is not a field of the scenario, a value the schema refuses, a seed that is not an integer
or an empty matrix raise `SuiteInputError`, whose messages name the argument.

A sweep key is a dotted field path of the scenario as the YAML writes it, with list indices in
brackets: `controller.gamma`, `disturbances[0].vel_w_mps`, `duration_s`. Its values are YAML
scalars or flow lists, separated by commas outside brackets: `controller.gamma=0,0.01,0.02`,
`disturbances[0].vel_w_mps=[3,0,0],[5,0,0]`.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from harness.scenario import Scenario
from harness.scenario_io import LoadedScenario, ScenarioError, apply_overrides, load_scenario, message, resolve


class SuiteInputError(Exception):
    """Invalid suite input; `messages` are one-line errors naming the argument."""

    def __init__(self, messages: list[str]) -> None:
        super().__init__("\n".join(messages))
        self.messages = messages


@dataclass(frozen=True)
class RunSpec:
    """One run of the matrix: the scenario as it will fly and what it is in the matrix."""

    run_id: str
    scenario_file: str
    loaded: LoadedScenario
    controller: str
    plant: str
    seed: int
    sweep: dict[str, Any] = field(default_factory=dict)
    overrides: list[dict[str, Any]] = field(default_factory=list)

    @property
    def scenario(self) -> str:
        return self.loaded.scenario.name

    def meta(self) -> dict[str, Any]:
        """What the run is, for results.jsonl (no results)."""
        scn = self.loaded.scenario
        return {
            "run_id": self.run_id,
            "scenario_file": self.scenario_file,
            "scenario": scn.name,
            "trajectory": scn.trajectory.type,
            "condition": condition_of(scn),
            "disturbances": [d.type for d in scn.disturbances],
            "controller": self.controller,
            "plant": self.plant,
            "seed": self.seed,
            "sweep": dict(self.sweep),
            "guidance": getattr(scn.controller, "guidance", None),
            "gamma": getattr(scn.controller, "gamma", None),
            "duration_s": scn.duration_s,
        }


def condition_of(scn: Scenario) -> str:
    """The paper's condition of a scenario, from its disturbances: composite (wind and an
    unmodeled body force), wind, force, or nominal (noise only)."""
    types = {d.type for d in scn.disturbances}
    windy = bool(types & {"wind", "fan_gust", "dryden"})
    if windy and "body_force" in types:
        return "composite"
    if windy:
        return "wind"
    if "body_force" in types:
        return "force"
    return "nominal"


# --- parsing the command line's lists ---------------------------------------------------------------


def split_top(text: str) -> list[str]:
    """Split on commas outside brackets: "a,[1,2],b" -> ["a", "[1,2]", "b"]."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    parts.append(cur.strip())
    return [p for p in parts if p != ""]


def parse_names(flag: str, text: str | None, known: tuple[str, ...]) -> list[str] | None:
    """A comma list of registry names (None when the flag was not given)."""
    if text is None:
        return None
    names = split_top(text)
    if not names:
        raise SuiteInputError([f"{flag}: empty list"])
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SuiteInputError([f"{flag}: unknown {', '.join(unknown)} (known: {', '.join(known)})"])
    return list(dict.fromkeys(names))


def parse_seed_list(text: str) -> list[int]:
    seeds = []
    parts = split_top(text)
    if not parts:
        raise SuiteInputError(["--seed-list: empty list"])
    for p in parts:
        try:
            s = int(p)
        except ValueError:
            raise SuiteInputError([f"--seed-list: {p!r} is not an integer"]) from None
        if s < 0:
            raise SuiteInputError([f"--seed-list: seeds must be >= 0 (got {s})"])
        seeds.append(s)
    return list(dict.fromkeys(seeds))


_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*$")


def key_path(key: str) -> list[str | int]:
    """"disturbances[0].vel_w_mps" -> ["disturbances", 0, "vel_w_mps"]."""
    if not _KEY.match(key):
        raise SuiteInputError([f"--sweep {key}: not a field path (write it as controller.gamma or disturbances[0].x)"])
    out: list[str | int] = []
    for part in key.split("."):
        name, *idx = part.replace("]", "").split("[")
        out.append(name)
        out += [int(i) for i in idx]
    return out


def parse_sweeps(specs: list[str] | None) -> list[tuple[str, list[Any]]]:
    """["controller.gamma=0,0.02"] -> [("controller.gamma", [0, 0.02])]."""
    out: list[tuple[str, list[Any]]] = []
    for spec in specs or []:
        key, eq, values = spec.partition("=")
        key = key.strip()
        if not eq or not key:
            raise SuiteInputError([f"--sweep {spec!r}: write it as key=v1,v2"])
        key_path(key)
        vals = []
        for v in split_top(values):
            try:
                vals.append(yaml.safe_load(v))
            except yaml.YAMLError:
                raise SuiteInputError([f"--sweep {key}: cannot read the value {v!r}"]) from None
        if not vals:
            raise SuiteInputError([f"--sweep {key}: no values"])
        if any(k == key for k, _ in out):
            raise SuiteInputError([f"--sweep {key}: given twice"])
        out.append((key, vals))
    return out


def _set_path(data: dict[str, Any], path: list[str | int], value: Any) -> bool:
    """Set data[path] = value; False when the path is not there."""
    node: Any = data
    for i, part in enumerate(path):
        last = i == len(path) - 1
        if isinstance(part, str):
            if not isinstance(node, dict) or part not in node:
                return False
        elif not isinstance(node, list) or part >= len(node):
            return False
        if last:
            node[part] = value
        else:
            node = node[part]
    return True


# --- the expansion -------------------------------------------------------------------------------------


def scenario_files(paths: list[Path]) -> list[Path]:
    """The YAML files named: a folder stands for its *.yaml files (sorted)."""
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.yaml")) + sorted(p.glob("*.yml"))
            if not found:
                raise SuiteInputError([f"PATH {p}: a folder with no .yaml scenario files"])
            files += found
        else:
            files.append(p)
    return files


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", text).strip("_")


def run_id(scenario: str, controller: str, plant: str, seed: int, sweep: dict[str, Any]) -> str:
    """A folder name that names the run: star_wind__sa_mppi__px4_like__seed3__controller.gamma=0.02."""
    parts = [scenario, controller, plant, f"seed{seed}"]
    parts += [_safe(f"{k}={v if not isinstance(v, list | tuple) else '_'.join(map(str, v))}") for k, v in sweep.items()]
    return "__".join(parts)


def _with_plant(loaded: LoadedScenario, plant: str) -> dict[str, Any]:
    data = loaded.scenario.model_dump(by_alias=True)
    if data["plant"]["type"] != plant:  # the plant-independent fields carry over
        data["plant"] = {"type": plant, "vehicle": data["plant"].get("vehicle"), "mismatch": data["plant"]["mismatch"]}
    return data


def _validate(path: Path, data: dict[str, Any], what: str) -> LoadedScenario:
    try:
        scn = Scenario.model_validate(data)
    except ValidationError as e:
        raise SuiteInputError(
            [f"{what}: {path}: {'.'.join(map(str, err['loc']))}: {message(err)}" for err in e.errors()]
        ) from None
    problems = scn.problems()
    if problems:
        raise SuiteInputError([f"{what}: {path}: {'.'.join(loc)}: {msg}" for loc, msg in problems])
    try:
        return resolve(path, None, scn)
    except ScenarioError as e:
        raise SuiteInputError([f"{what}: {m}" for m in e.messages]) from None


def expand(
    paths: list[Path],
    controllers: list[str] | None = None,
    plants: list[str] | None = None,
    seeds: int | None = None,
    seed_list: list[int] | None = None,
    sweeps: list[tuple[str, list[Any]]] | None = None,
    duration_s: float | None = None,
) -> list[RunSpec]:
    """Every run of the matrix, in order (file, controller, plant, sweep values, seed).

    controllers / plants None: each scenario's own. seeds N: the scenario's seed and the N-1
    after it; seed_list: exactly those. Raises SuiteInputError (nothing is run)."""
    if seeds is not None and seed_list is not None:
        raise SuiteInputError(["--seeds and --seed-list: give one of them"])
    if seeds is not None and seeds < 1:
        raise SuiteInputError([f"--seeds: must be >= 1 (got {seeds})"])
    if not paths:
        raise SuiteInputError(["PATH: no scenario files given (the matrix is empty)"])
    files = scenario_files(paths)
    sweeps = sweeps or []
    runs: list[RunSpec] = []
    errors: list[str] = []
    for f in files:
        try:
            base = load_scenario(f)
        except ScenarioError as e:
            errors += e.messages
            continue
        for ctrl in controllers or [base.scenario.controller.type]:
            try:
                loaded, overrides = apply_overrides(base, controller=ctrl, duration_s=duration_s)
            except ScenarioError as e:
                errors += [f"{f}: {m}" for m in e.messages]
                continue
            for plant in plants or [loaded.scenario.plant.type]:
                combos = itertools.product(*[[(k, v) for v in vals] for k, vals in sweeps])
                for combo in combos:
                    data = _with_plant(loaded, plant)
                    for key, value in combo:
                        if not _set_path(data, key_path(key), value):
                            raise SuiteInputError(
                                [f"--sweep {key}: not a field of scenario {base.scenario.name} ({f}) with controller "
                                 f"{ctrl} and plant {plant}"]
                            )  # fmt: skip
                    what = "--sweep " + ", ".join(f"{k}={v}" for k, v in combo) if combo else "--plants"
                    one = _validate(f, data, what) if (combo or plant != loaded.scenario.plant.type) else loaded
                    base_seed = one.scenario.seed
                    for seed in seed_list if seed_list is not None else range(base_seed, base_seed + (seeds or 1)):
                        data_s = one.scenario.model_copy(update={"seed": seed})
                        sweep = dict(combo)
                        runs.append(
                            RunSpec(
                                run_id=run_id(one.scenario.name, ctrl, plant, seed, sweep),
                                scenario_file=str(f),
                                loaded=one.model_copy(update={"scenario": data_s}),
                                controller=ctrl,
                                plant=plant,
                                seed=seed,
                                sweep=sweep,
                                overrides=overrides,
                            )
                        )
    if errors:
        raise SuiteInputError(errors)
    if not runs:
        raise SuiteInputError(["the matrix is empty: no runs"])
    seen: dict[str, str] = {}
    for r in runs:
        if r.run_id in seen:
            raise SuiteInputError(
                [f"PATH: the run {r.run_id} appears twice ({seen[r.run_id]} and {r.scenario_file}): "
                 "scenario names must differ"]
            )  # fmt: skip
        seen[r.run_id] = r.scenario_file
    return runs
