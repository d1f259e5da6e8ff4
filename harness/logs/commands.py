"""What the CLI's log commands call: each parses its inputs, raises LogError (one line each, exit
2) before anything is written, and returns what the CLI prints."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.core import VehicleParams
from harness.logs import LogError
from harness.logs.judge import JudgeOptions, judge_series
from harness.logs.series import LogSeries, series_from_run, series_from_ulog

ULOG_SUFFIXES = (".ulg", ".ulog", ".xz")


def is_ulog_path(path: Path) -> bool:
    """A ULog by its name (.ulg, .ulg.xz) or by its first bytes."""
    if path.is_dir():
        return False
    if path.name.endswith(ULOG_SUFFIXES):
        return True
    try:
        with path.open("rb") as f:
            head = f.read(7)
    except OSError:
        return False
    return head in (b"ULog\x01\x12\x35",) or head[:6] == b"\xfd7zXZ\x00"


def load_vehicle_opt(vehicle: str | None) -> VehicleParams | None:
    if vehicle is None:
        return None
    from harness.scenario_io import ScenarioError, load_vehicle

    try:
        return load_vehicle(vehicle)
    except ScenarioError as e:
        raise LogError("; ".join(f"--vehicle {m}" for m in e.messages)) from None


def load_scenario_opt(path: Path | None) -> Any:
    if path is None:
        return None
    from harness.scenario_io import ScenarioError, load_scenario

    try:
        return load_scenario(path)
    except ScenarioError as e:
        raise LogError("; ".join(e.messages)) from None


def load_series(path: Path, state: str = "auto") -> LogSeries:
    """A ULog or a run folder as a LogSeries."""
    if state not in ("auto", "truth", "estimate"):
        raise LogError(f"--state {state}: must be auto, truth or estimate")
    if path.is_dir():
        return series_from_run(path)
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    return series_from_ulog(path, state)


@dataclass
class LogOutcome:
    summary: dict[str, Any]
    verdict: Any
    metrics: Any
    problems: list[str]


def judge_to_folder(series: LogSeries, opt: JudgeOptions, out_dir: Path, argv: list[str] | None = None) -> LogOutcome:
    """Judge the series and write what `sampi run` writes into out_dir (harness.record.write_all)."""
    from harness.gates import judge
    from harness.metrics import compute_metrics
    from harness.provenance import provenance
    from harness.record import summary_dict, write_all

    judged = judge_series(series, opt)
    metrics = compute_metrics(judged.log)
    verdict = judge(metrics, judged.gates)
    extra = {**judged.extra, "provenance": provenance(argv if argv is not None else sys.argv)}
    summary = summary_dict(judged.log, metrics, verdict, judged.log.planned_s, extra=extra)
    problems = write_all(out_dir, judged.log, summary)
    return LogOutcome(summary, verdict, metrics, problems)


def log_command(log_path: Path, out_dir: Path, scenario: Path | None, vehicle: str | None, segment: str, align: str,
                ref_offset_s: float, ref_speed: float, rate_hz: float | None, state: str) -> LogOutcome:  # fmt: skip
    """`sampi log`: the log judged and recorded. Raises LogError before anything is written."""
    loaded = load_scenario_opt(scenario)
    params = load_vehicle_opt(vehicle)
    if params is None and loaded is not None:
        params = loaded.vehicle
    series = load_series(log_path, state)
    opt = JudgeOptions(scenario=loaded, segment=segment, align=align, ref_offset_s=ref_offset_s, ref_speed=ref_speed,
                       rate_hz=rate_hz, vehicle=params)  # fmt: skip
    judge_series(series, opt)  # every input error before the folder is made
    return judge_to_folder(series, opt, out_dir)


def default_vehicle(series: LogSeries) -> tuple[VehicleParams, str]:
    """The vehicle a command takes when --vehicle is not given: a run's scenario vehicle (the
    controllers' model), else table1; and where it came from."""
    from harness.scenario_io import ScenarioError, load_scenario, load_vehicle

    if series.kind == "run":
        scn = series.run_summary.get("scenario_file")
        if isinstance(scn, str) and Path(scn).is_file():
            try:
                return load_scenario(scn).vehicle, f"the run's scenario {scn}"
            except ScenarioError:
                pass
        info = series.run_summary.get("plant_info")
        name = info.get("model_vehicle") if isinstance(info, dict) else None
        if isinstance(name, str):
            try:
                return load_vehicle(name), f"the run's model vehicle {name}"
            except ScenarioError:
                pass
    return load_vehicle("table1"), "table1 (no --vehicle given)"


@dataclass
class ReplayOutcome:
    results: list[Any]
    rows: list[list[str]]
    notes: list[str]
    files: list[str]
    segment: str


def replay_command(log_path: Path, plants: list[str], vehicles: list[str], out_dir: Path, segment: str,
                   state: str) -> ReplayOutcome:  # fmt: skip
    """`sampi replay`: every plant x vehicle over the segment's windows. Raises LogError."""
    from harness.logs import replay as rp
    from harness.logs.judge import choose_segment
    from harness.plants import PLANTS

    bad = [p for p in plants if p not in PLANTS]
    if bad:
        raise LogError(f"--plant: unknown {', '.join(bad)} (known: {', '.join(PLANTS.names())})")
    params = [p for p in (load_vehicle_opt(v) for v in vehicles) if p is not None]
    series = load_series(log_path, state)
    notes: list[str] = []
    if not params:
        v, why = default_vehicle(series)
        params = [v]
        notes.append(f"vehicle: {why}")
    seg = choose_segment(series, segment)
    rp.rate_command(series)
    if series.rate_sp_b_radps is None:
        notes.append("the rate command is the measured body rate (the run has no commanded rates)")
    if series.kind == "ulog":
        notes.append(f"thrust: {series.thrust_sp_norm.source if series.thrust_sp_norm else '-'} through each "
                     "vehicle's thrust map")  # fmt: skip
    notes.append(f"each window starts at the logged state ({series.state_source}), motors at hover, the rate "
                 f"loop's integrator empty; plants step at {rp.PLANT_HZ} Hz with the setpoints held as logged; "
                 f"windows within {rp.NEAR_GROUND_M} m of the ground are left out")  # fmt: skip
    results = []
    for plant in plants:
        for v in params:
            results.append(rp.replay(series, plant, v, seg))
    if not any(r.windows for r in results):
        raise LogError(f"{log_path}: no replay window fits in {seg.label} (windows of "
                       f"{', '.join(f'{w:g}' for w in rp.WINDOW_LENGTHS_S)} s, clear of the ground)")  # fmt: skip
    files = rp.write(out_dir, series, seg, results, notes)
    return ReplayOutcome(results, rp.table_rows(results), notes, files, seg.label)


@dataclass
class FitOutcome:
    result: Any
    out: Path
    text: str
    rows: list[list[str]]


def fit_command(src: Path, out: Path, vehicle: str | None, assume: str, segment: str, state: str,
                name: str | None) -> FitOutcome:  # fmt: skip
    """`sampi fit-vehicle`: fit, write the vehicle file (checked by reading it back). Raises LogError."""
    import datetime as dt

    from harness.core import parse_vehicle_file
    from harness.logs import fit as ft

    given = load_vehicle_opt(vehicle)
    series = load_series(src, state)
    if given is not None:
        base, base_from = given, f"--vehicle {vehicle}"
    else:
        base, base_from = default_vehicle(series)
    if out.exists() and out.is_dir():
        raise LogError(f"--out {out}: is a folder; give the vehicle file's path")
    res = ft.fit_vehicle(series, base, base_from, given is not None, assume, segment, name)
    when = dt.datetime.now().isoformat(timespec="seconds")
    text = ft.vehicle_yaml(res, ft.hover_from_log(series, res), when)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        parse_vehicle_file(out)
    except OSError as e:
        raise LogError(f"--out {out}: cannot write it: {e.strerror or e}") from None
    rows = [[e.name, e.text()] for e in res.estimates.values()]
    return FitOutcome(res, out, text, rows)


def export_command(run_dir: Path, out: Path, vehicle: str | None) -> Any:
    """`sampi export`: a run folder as a ULog. Raises LogError."""
    from harness.logs.export import export_series

    if not run_dir.is_dir():
        raise LogError(f"{run_dir}: not a run folder")
    params = load_vehicle_opt(vehicle)
    series = series_from_run(run_dir)
    if params is None:
        params, _ = default_vehicle(series)
    return export_series(series, params, out, str(series.run_summary.get("scenario") or ""))


def judge_log_for(log_path: Path, other: Path, out_dir: Path) -> Path:
    """A ULog judged into out_dir for `sampi compare`: against the other side's scenario (a run
    folder's summary.json scenario_file), t = 0 at the OFFBOARD start, else against its own
    setpoints. Returns out_dir. Raises LogError."""
    import json

    scenario = None
    summary = other / "summary.json"
    if other.is_dir() and summary.is_file():
        try:
            name = json.loads(summary.read_text()).get("scenario_file")
        except (OSError, json.JSONDecodeError):
            name = None
        if isinstance(name, str) and Path(name).is_file():
            scenario = load_scenario_opt(Path(name))
    series = load_series(log_path)
    opt = JudgeOptions(scenario=scenario, vehicle=scenario.vehicle if scenario is not None else None)
    judge_series(series, opt)
    judge_to_folder(series, opt, out_dir)
    return out_dir
