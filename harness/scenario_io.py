"""Scenario and vehicle files: YAML -> validated models, with every error located.

Every error names the file, the line and the field path, for example::

    scenarios/star_wind.yaml:14: disturbances[1].outlet_speed_mps: Input should be greater than
    or equal to 0 (got -4.1)

and `load_scenario` raises `ScenarioError` carrying all of them; nothing is run. Files must be
UTF-8 text; duplicate keys and non-finite numbers are refused.

`fixtures_dir()` is the one place that finds the shipped fixtures (vehicle files, baselines):
the `SAMPI_FIXTURES` environment variable, else the `sampi_fixtures` package data (a wheel or an
editable install both provide it).
"""

from __future__ import annotations

import math
import os
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from harness import feasibility
from harness.core import VehicleParams
from harness.rig import RigConfig
from harness.scenario import DEFAULT_GATES, Scenario


class ScenarioError(Exception):
    """Invalid scenario input; `messages` are file:line: field: reason lines."""

    def __init__(self, messages: list[str]) -> None:
        super().__init__("\n".join(messages))
        self.messages = messages


class LoadedScenario(BaseModel):
    """A validated scenario with its vehicles resolved (the controllers' and the plant's)."""

    model_config = ConfigDict(frozen=True)

    path: Path
    scenario: Scenario
    vehicle: VehicleParams
    plant_vehicle: VehicleParams | None = None  # None: the plant flies `vehicle`
    warnings: tuple[str, ...] = ()  # file:line: field: message lines (harness.feasibility): flown anyway


def fixtures_dir() -> Path:
    """SAMPI_FIXTURES, else the installed `sampi_fixtures` package (a wheel or an editable
    install), else the checkout's fixtures/ beside harness/ (code run from a source tree on
    PYTHONPATH, uninstalled, as on the GPU machine)."""
    env = os.environ.get("SAMPI_FIXTURES")
    if env:
        return Path(env)
    try:
        return Path(str(resources.files("sampi_fixtures")))
    except ModuleNotFoundError:
        checkout = Path(__file__).resolve().parent.parent / "fixtures"
        if (checkout / "vehicles").is_dir():
            return checkout
        raise


def known_vehicles() -> list[str]:
    return sorted(p.stem for p in (fixtures_dir() / "vehicles").glob("*.yaml"))


def vehicle_path(name: str, relative_to: Path | None = None) -> Path:
    """The file of a vehicle: a YAML path (relative to `relative_to`'s folder, if given) or a
    name in fixtures/vehicles/."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_absolute() and relative_to is not None:
            p = relative_to.parent / p
        return p
    return fixtures_dir() / "vehicles" / f"{name}.yaml"


def known_rigs() -> list[str]:
    return sorted(p.stem for p in (fixtures_dir() / "rigs").glob("*.yaml"))


def rig_path(name: str, relative_to: Path | None = None) -> Path:
    """The file of a rig: a YAML path (relative to `relative_to`'s folder, if given) or a name in
    fixtures/rigs/."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or len(p.parts) > 1:
        return p if p.is_absolute() or relative_to is None else relative_to.parent / p
    return fixtures_dir() / "rigs" / f"{name}.yaml"


def load_rig(name_or_path: str, relative_to: Path | None = None, loc: str = "rig") -> RigConfig:
    """A rig by name or path, validated; every error names the file, the line and the field
    (raises ScenarioError)."""
    rpath = rig_path(name_or_path, relative_to)
    if not rpath.is_file():
        raise ScenarioError([f"{loc}: no rig file {rpath} (known names: {', '.join(known_rigs())})"])
    data, rroot = read_yaml(rpath)
    if not isinstance(data, dict):
        raise ScenarioError([f"{rpath}:1: a rig file must hold a mapping of rig parts"])
    try:
        rig = RigConfig.model_validate(data)
    except ValidationError as e:
        raise ScenarioError([f"{where(rpath, rroot, err['loc'])}: {message(err)}" for err in e.errors()]) from None
    conn = rig.connection
    if conn is not None and conn.preflight_limits and not Path(conn.preflight_limits).is_absolute():
        limits = str((rpath.parent / conn.preflight_limits).resolve())  # relative to the rig file
        rig = rig.model_copy(update={"connection": conn.model_copy(update={"preflight_limits": limits})})
    return rig


def load_vehicle(name_or_path: str) -> VehicleParams:
    """A vehicle by name or path, validated (raises ScenarioError)."""
    return _load_vehicle_file(vehicle_path(name_or_path), None, None, ("vehicle",))


# --- YAML with duplicate-key detection --------------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    pass


def _mapping_no_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
        line = key_node.start_mark.line + 1
        if key in seen:
            raise _DuplicateKey(key, seen[key], line)
        seen[key] = line
    loader.flatten_mapping(node)  # type: ignore[no-untyped-call]
    return dict(loader.construct_pairs(node, deep=deep))  # type: ignore[no-untyped-call]


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_no_duplicates)


class _DuplicateKey(Exception):
    def __init__(self, key: Any, first: int, second: int) -> None:
        super().__init__(key)
        self.key, self.first, self.second = key, first, second


def read_yaml(path: Path) -> tuple[Any, yaml.Node | None]:
    """(data, node tree) of a YAML file; raises ScenarioError naming the file (and line)."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ScenarioError([f"{path}: cannot read: {e.strerror or e}"]) from None
    if b"\x00" in raw:
        raise ScenarioError([f"{path}: not a text file (binary data)"])
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        byte = f"0x{raw[e.start]:02x}"
        raise ScenarioError([f"{path}:{line}: not UTF-8 text (byte {byte}); save the file as UTF-8"]) from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except _DuplicateKey as e:
        raise ScenarioError(
            [f"{path}:{e.second}: duplicate key {e.key!r} (first at line {e.first}); each key may appear once"]
        ) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else f"{path}"
        problem = getattr(e, "problem", None) or str(e)
        raise ScenarioError([f"{where}: YAML syntax error: {problem}"]) from None
    return data, root


# --- scenarios ----------------------------------------------------------------------------------


def load_scenario(path: str | Path) -> LoadedScenario:
    path = Path(path)
    data, root = read_yaml(path)
    if not isinstance(data, dict):
        raise ScenarioError([f"{path}:1: the file must hold a mapping of scenario fields"])
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as e:
        raise ScenarioError([f"{where(path, root, err['loc'])}: {message(err)}" for err in e.errors()]) from None
    problems = scenario.problems()
    if problems:
        raise ScenarioError([f"{where(path, root, loc)}: {msg}" for loc, msg in problems])
    return resolve(path, root, scenario)


def resolve(path: Path, root: yaml.Node | None, scenario: Scenario) -> LoadedScenario:
    """Resolve the vehicles of a validated scenario (the controllers' and, when it names its own,
    the plant's)."""
    vehicle = _load_vehicle_file(vehicle_path(scenario.vehicle, path), path, root, ("vehicle",))
    plant_vehicle = None
    pv = getattr(scenario.plant, "vehicle", None)
    if pv:
        plant_vehicle = _load_vehicle_file(vehicle_path(pv, path), path, root, ("plant", "vehicle"))
    scenario = _resolve_plant_files(path, root, scenario)
    if isinstance(scenario.rig, str):  # its parts, so that a sweep reaches rig.state.latency_s
        scenario = scenario.model_copy(update={"rig": load_rig(scenario.rig, path, where(path, root, ("rig",)))})
        problems = scenario.problems()  # (the rig's against the scenario's rates)
        if problems:
            raise ScenarioError([f"{where(path, root, loc[:1])}: {'.'.join(loc)}: {msg}" for loc, msg in problems])
    found = feasibility.check(scenario, vehicle, plant_vehicle)
    if found.errors:
        raise ScenarioError([f"{where(path, root, loc)}: {msg}" for loc, msg in found.errors])
    warned = tuple(f"{where(path, root, loc)}: {msg}" for loc, msg in found.warnings)
    return LoadedScenario(path=path, scenario=scenario, vehicle=vehicle, plant_vehicle=plant_vehicle, warnings=warned)


def _resolve_plant_files(path: Path, root: yaml.Node | None, scenario: Scenario) -> Scenario:
    """The plant's model files (its config's `model_files`: a RotorPy params file, a JSBSim
    aircraft) as absolute paths: a name in fixtures/<folder>/ or a path relative to the scenario.
    A file that is not there is invalid input here; its content is checked when the plant is built."""
    plant = scenario.plant
    updates: dict[str, str] = {}
    for field, (folder, suffix) in getattr(type(plant), "model_files", {}).items():
        value = str(getattr(plant, field))
        p = Path(value)
        if p.suffix == suffix or len(p.parts) > 1:
            p = p if p.is_absolute() else path.parent / p
        else:
            p = fixtures_dir() / folder / f"{value}{suffix}"
        if not p.is_file():
            known = ", ".join(sorted(f.stem for f in (fixtures_dir() / folder).glob(f"*{suffix}")))
            raise ScenarioError([f"{where(path, root, ('plant', field))}: no {folder} file {p} (known names: {known})"])
        updates[field] = str(p.resolve())
    if not updates:
        return scenario
    return scenario.model_copy(update={"plant": plant.model_copy(update=updates)})


def _load_vehicle_file(
    vpath: Path, scenario_path: Path | None, root: yaml.Node | None, loc: tuple[str, ...]
) -> VehicleParams:
    if not vpath.is_file():
        known = ", ".join(known_vehicles())
        prefix = f"{where(scenario_path, root, loc)}: " if scenario_path is not None else f"{'.'.join(loc)}: "
        raise ScenarioError([f"{prefix}no vehicle file {vpath} (known names: {known})"])
    data, vroot = read_yaml(vpath)
    if not isinstance(data, dict):
        raise ScenarioError([f"{vpath}:1: a vehicle file must hold a mapping of vehicle fields"])
    try:
        return VehicleParams.model_validate(data)
    except ValidationError as e:
        raise ScenarioError([f"{where(vpath, vroot, err['loc'])}: {message(err)}" for err in e.errors()]) from None


def message(err: Any) -> str:
    """A pydantic error as a sentence a user can act on."""
    msg = str(err["msg"]).removeprefix("Value error, ")  # (pydantic's prefix to a validator's own sentence)
    inp = err.get("input")
    if err["type"] == "extra_forbidden":
        return "unknown field"
    if err["type"] == "union_tag_invalid":
        ctx = err.get("ctx", {})
        return f"type {ctx.get('tag')!r} is not known; expected one of {ctx.get('expected_tags')}"
    if err["type"] == "union_tag_not_found":
        return "missing field 'type'"
    if err["type"] == "finite_number" or (isinstance(inp, float) and not math.isfinite(inp)):
        return f"must be a finite number (got {inp!r})"
    if "input" in err and not isinstance(inp, dict | list):
        return f"{msg} (got {inp!r})"
    return msg


def where(path: Path | None, root: yaml.Node | None, loc: tuple[Any, ...]) -> str:
    """`file:line: field.path` for a pydantic error location, following the YAML node tree.

    Discriminated-union tags (the `circle` in trajectory.circle.radius_m) are dropped from the
    path: they are the value of `type`, not a key the user wrote."""
    node = root
    line = 1 if node is None else node.start_mark.line + 1
    dotted = ""
    for part in loc:
        if isinstance(node, yaml.MappingNode) and isinstance(part, str):
            keys = {k.value: (k, v) for k, v in node.value if isinstance(k, yaml.ScalarNode)}
            type_node = keys.get("type", (None, None))[1]
            if part not in keys and isinstance(type_node, yaml.ScalarNode) and type_node.value == part:
                continue  # a union tag
            if part not in keys and part == DEFAULT_GATES and dotted == "gates":
                continue  # the flat form of `gates` is the default set: the file names no `default:`
            if part in keys:
                key, node = keys[part]
                line = key.start_mark.line + 1
            else:
                node = None
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and part < len(node.value):
            node = node.value[part]
            line = node.start_mark.line + 1
        elif isinstance(part, str) and part in ("function-after", "function-before", "function-wrap"):
            continue
        dotted += f"[{part}]" if isinstance(part, int) else ("." if dotted else "") + str(part)
    return f"{path}:{line}: {dotted or '(root)'}"


# --- command-line overrides ----------------------------------------------------------------------

FLAGS = {"controller": "--controller", "seed": "--seed", "duration_s": "--duration", "rig": "--rig"}


def apply_overrides(
    loaded: LoadedScenario,
    controller: str | None = None,
    seed: int | None = None,
    duration_s: float | None = None,
    rig: str | None = None,
) -> tuple[LoadedScenario, list[dict[str, Any]]]:
    """The scenario with the command line's overrides, validated like the file, and the record
    of each override: {flag, field, was, now} (and `dropped`: the scenario's controller fields a
    --controller of another type replaced)."""
    scn = loaded.scenario
    data = scn.model_dump(by_alias=True)
    applied: list[dict[str, Any]] = []
    if controller is not None:
        was = data["controller"]
        if was.get("type") != controller:
            data["controller"] = {"type": controller}
            applied.append(
                {"flag": "--controller", "field": "controller", "was": was, "now": {"type": controller},
                 "dropped": sorted(k for k in scn.controller.model_fields_set if k != "type")}
            )  # fmt: skip
    if seed is not None and seed != scn.seed:
        applied.append({"flag": "--seed", "field": "seed", "was": scn.seed, "now": seed})
        data["seed"] = seed
    if rig is not None:
        was_rig = scn.rig.name if isinstance(scn.rig, RigConfig) else scn.rig
        new_rig = load_rig(rig, None, "command line: --rig")
        applied.append({"flag": "--rig", "field": "rig", "was": was_rig, "now": new_rig.name})
        data["rig"] = new_rig.model_dump()
    if duration_s is not None and duration_s != scn.duration_s:
        applied.append({"flag": "--duration", "field": "duration_s", "was": scn.duration_s, "now": duration_s})
        data["duration_s"] = duration_s
    if not applied:
        return loaded, []
    try:
        new = Scenario.model_validate(data)
    except ValidationError as e:
        msgs = []
        for err in e.errors():
            head = str(err["loc"][0]) if err["loc"] else ""
            flag = FLAGS.get(head, "the command line")
            msgs.append(f"command line: {flag}: {message(err)}")
        raise ScenarioError(msgs) from None
    problems = new.problems()
    if problems:
        raise ScenarioError([f"command line: {FLAGS.get(loc[0], loc[0])}: {msg}" for loc, msg in problems])
    warned = loaded.warnings
    if new.duration_s != scn.duration_s:  # another stretch of the reference: judged again
        flags = ", ".join(f"{o['flag']} {o['now']}" for o in applied if o["flag"] == "--duration")
        found = feasibility.check(new, loaded.vehicle, loaded.plant_vehicle)
        if found.errors:
            raise ScenarioError([f"command line: {flags}: {'.'.join(map(str, loc))}: {m}" for loc, m in found.errors])
        warned = tuple(f"command line: {flags}: {'.'.join(map(str, loc))}: {m}" for loc, m in found.warnings)
    return loaded.model_copy(update={"scenario": new, "warnings": warned}), applied
