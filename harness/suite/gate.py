"""The CI regression gate: a fixed, fast subset of flights (simtime guidance, fixed seeds, CPU)
whose metrics are compared with a baseline under one-sided tolerances.

The baseline file (fixtures/baselines/ci.json) holds the subset and the numbers:

    {"tolerances": {"mae_m": {"abs": 0.002, "rel": 0.05}, ...},      per metric
     "runs": [{"id": "hover_pid", "scenario": "../../scenarios/hover.yaml", "controller": "px4_pid",
               "seed": 1, "duration_s": 3.0, "metrics": {"mae_m": 0.0012, ...},
               "tolerances": {...}}],                                  optional, per run and metric
     "updated": {...}}                                                 provenance of the numbers

Scenario paths are relative to the baseline file. A lower-is-better metric regresses when
now > baseline + margin, margin = max(rel * |baseline|, min(abs, ABS_AT_MOST * |baseline|)): the
absolute floor absorbs floating-point differences between machines, and is at most half the
baseline, so that no regression past 1.5x passes, however small the metric (a 0.5 mm hover MAE
must not pass at 4 mm under a 2 mm floor). An improvement never fails. `crashed` regresses when
a run crashes that did not, `whole_flight` when a run that flew its whole duration no longer does;
a run that raises regresses every metric. Wall-clock times are never gated (they are shown).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.scenario_io import ScenarioError, apply_overrides, load_scenario
from harness.suite.matrix import RunSpec, SuiteInputError

LOWER_BETTER = ("mae_m", "rmse_m", "max_error_m", "motor_smoothness_n")
FLAGS = ("crashed", "whole_flight")  # booleans: True is worse for crashed, False for whole_flight
ABS_AT_MOST = 0.5  # the absolute floor of a tolerance is at most this fraction of the baseline
DEFAULT_TOLERANCES: dict[str, dict[str, float]] = {
    "mae_m": {"abs": 0.002, "rel": 0.05},
    "rmse_m": {"abs": 0.002, "rel": 0.05},
    "max_error_m": {"abs": 0.01, "rel": 0.10},
    "motor_smoothness_n": {"abs": 0.002, "rel": 0.10},
}


def default_baseline() -> Path:
    """fixtures/baselines/ci.json of this checkout, else the installed package's."""
    here = Path("fixtures/baselines/ci.json")
    if here.is_file():
        return here
    from harness.scenario_io import fixtures_dir

    return fixtures_dir() / "baselines" / "ci.json"


def load_baseline(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise SuiteInputError([f"--baseline {path}: cannot read: {e.strerror or e}"]) from None
    except json.JSONDecodeError as e:
        raise SuiteInputError([f"--baseline {path}:{e.lineno}: not JSON: {e.msg}"]) from None
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list) or not runs:
        raise SuiteInputError([f"--baseline {path}: needs a non-empty list `runs`"])
    for i, r in enumerate(runs):
        missing = [k for k in ("id", "scenario", "controller", "seed") if k not in r]
        if missing:
            raise SuiteInputError([f"--baseline {path}: runs[{i}]: missing {', '.join(missing)}"])
    return data


def gate_specs(baseline: dict[str, Any], path: Path) -> list[RunSpec]:
    """The baseline's runs as suite runs (run_id = the baseline's id)."""
    specs = []
    for r in baseline["runs"]:
        scn_path = (path.parent / r["scenario"]).resolve()
        try:
            loaded, overrides = apply_overrides(
                load_scenario(scn_path), controller=r["controller"], seed=int(r["seed"]), duration_s=r.get("duration_s")
            )
        except ScenarioError as e:
            raise SuiteInputError([f"--baseline {path}: run {r['id']}: {m}" for m in e.messages]) from None
        plant = loaded.scenario.plant.type
        spec = RunSpec(r["id"], str(scn_path), loaded, r["controller"], plant, int(r["seed"]), overrides=overrides)
        specs.append(spec)
    return specs


def measured(rec: dict[str, Any] | None) -> dict[str, Any]:
    """The gated metrics of a record (None where the run did not give one)."""
    if rec is None or rec.get("status") != "ok":
        return {m: None for m in (*LOWER_BETTER, *FLAGS)}
    out: dict[str, Any] = {m: rec.get(m) for m in LOWER_BETTER}
    out["crashed"] = bool(rec.get("crashed"))
    out["whole_flight"] = rec.get("exit_status") == "completed"
    return out


@dataclass(frozen=True)
class Row:
    run: str
    metric: str
    baseline: Any
    now: Any
    tolerance: str
    verdict: str  # pass, improved, REGRESSION, new (no baseline value)

    @property
    def regressed(self) -> bool:
        return self.verdict == "REGRESSION"


def regression_margin(base: float, abs_tol: float, rel_tol: float) -> float:
    """How far above the baseline a lower-is-better metric may go: the relative tolerance, or the
    absolute floor where that is larger, the floor capped at ABS_AT_MOST of the baseline."""
    return max(rel_tol * abs(base), min(abs_tol, ABS_AT_MOST * abs(base)))


def judge_metric(metric: str, base: Any, now: Any, tol: dict[str, float]) -> tuple[str, str]:
    """(verdict, tolerance text) of one metric, one-sided."""
    if metric in FLAGS:
        text = "no new crash" if metric == "crashed" else "still flies the whole duration"
        if base is None:
            return ("new" if now is not None else "REGRESSION"), text
        if now is None:
            return "REGRESSION", text
        worse = (now and not base) if metric == "crashed" else (base and not now)
        better = (base and not now) if metric == "crashed" else (now and not base)
        return ("REGRESSION" if worse else "improved" if better else "pass"), text
    abs_tol, rel_tol = float(tol.get("abs", 0.0)), float(tol.get("rel", 0.0))
    if base is None:
        return ("new" if now is not None else "REGRESSION"), f"+max({abs_tol:g}, {rel_tol:g}x)"
    margin = regression_margin(float(base), abs_tol, rel_tol)
    text = f"<= {float(base) + margin:.6g} (+{margin:.3g})"
    if now is None or not math.isfinite(float(now)):
        return "REGRESSION", text
    if float(now) > float(base) + margin:
        return "REGRESSION", text
    return ("improved" if float(now) < float(base) - margin else "pass"), text


def compare(baseline: dict[str, Any], records: list[dict[str, Any]]) -> list[Row]:
    by_id = {r["run_id"]: r for r in records}
    tolerances = {**DEFAULT_TOLERANCES, **baseline.get("tolerances", {})}
    rows = []
    for run in baseline["runs"]:
        now = measured(by_id.get(run["id"]))
        base = run.get("metrics", {})
        tols = {**tolerances, **run.get("tolerances", {})}
        for m in (*LOWER_BETTER, *FLAGS):
            verdict, text = judge_metric(m, base.get(m), now[m], tols.get(m, {}))
            rows.append(Row(run["id"], m, base.get(m), now[m], text, verdict))
    return rows


def updated(baseline: dict[str, Any], records: list[dict[str, Any]], provenance: dict[str, Any]) -> tuple[
    dict[str, Any], list[str]
]:
    """The baseline with today's numbers, and the lines saying what changed."""
    by_id = {r["run_id"]: r for r in records}
    new = json.loads(json.dumps(baseline))
    changes = []
    for run in new["runs"]:
        now = measured(by_id.get(run["id"]))
        old = run.get("metrics", {})
        for m, v in now.items():
            if old.get(m) != v:
                changes.append(f"{run['id']}.{m}: {_fmt(old.get(m))} -> {_fmt(v)}")
        run["metrics"] = now
    new.setdefault("tolerances", dict(DEFAULT_TOLERANCES))
    new["updated"] = {k: provenance.get(k) for k in ("utc", "git_commit", "machine", "command")}
    return new, changes


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def table_rows(rows: list[Row]) -> list[list[str]]:
    return [[r.run, r.metric, _fmt(r.baseline), _fmt(r.now), r.tolerance, r.verdict] for r in rows]


COLUMNS = ("run", "metric", "baseline", "now", "tolerance", "verdict")


def markdown(rows: list[Row], records: list[dict[str, Any]], baseline_path: Path) -> str:
    bad = [r for r in rows if r.regressed]
    lines = [
        f"# sampi gate: {'FAIL' if bad else 'PASS'}",
        "",
        f"Baseline `{baseline_path}`; {len({r.run for r in rows})} runs, {len(rows)} metrics, {len(bad)} regressions "
        "(one-sided: an improvement never fails).",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    lines += ["| " + " | ".join(c if c != "REGRESSION" else "**REGRESSION**" for c in row) + " |"
              for row in table_rows(rows)]  # fmt: skip
    lines += ["", "Step time (wall clock, not gated):", ""]
    for rec in records:
        sm = rec.get("step_ms") or {}
        lines.append(f"- {rec['run_id']}: median {_fmt(sm.get('median'))} ms, p99 {_fmt(sm.get('p99'))} ms")
    return "\n".join(lines) + "\n"


def junit(rows: list[Row], records: list[dict[str, Any]], wall_s: float) -> bytes:
    """One testcase a metric of a run (classname gate.<run>), a failure where it regressed."""
    from harness.junit import Case, junit_xml

    timing = {r["run_id"]: (r.get("timing") or {}).get("wall_s", 0.0) for r in records}
    per = len(LOWER_BETTER) + len(FLAGS)
    cases = [
        Case(f"gate.{r.run}", r.metric, timing.get(r.run, 0.0) / per,
             failure=f"{r.metric} {_fmt(r.now)} (baseline {_fmt(r.baseline)}, tolerance {r.tolerance})" if r.regressed
             else "", text=f"run {r.run}: {r.metric} regressed: baseline {_fmt(r.baseline)}, now {_fmt(r.now)}")
        for r in rows
    ]  # fmt: skip
    return junit_xml("sampi gate", cases, wall_s)


@dataclass
class GateOutcome:
    rows: list[Row]
    records: list[dict[str, Any]]
    markdown: str
    junit: bytes
    wall_s: float
    changes: list[str]
    stopped: str = ""
    update_refused: str = ""

    @property
    def regressed(self) -> bool:
        return any(r.regressed for r in self.rows)


def prepare_gate(baseline_path: Path | None, out_dir: Path | None, jobs: int) -> tuple[Path, dict[str, Any],
                                                                                         list[RunSpec], Path]:
    """(baseline path, baseline, runs, out dir), checked; raises SuiteInputError, runs nothing."""
    from harness.suite.commands import check_jobs, default_out
    from harness.suite.suite import check_out_dir

    check_jobs(jobs)
    path = baseline_path or default_baseline()
    baseline = load_baseline(path)
    specs = gate_specs(baseline, path)
    out = out_dir or default_out("reports/gate")
    check_out_dir(out, resume=False)
    return path, baseline, specs, out


def run_gate(path: Path, baseline: dict[str, Any], specs: list[RunSpec], out_dir: Path, jobs: int, update: bool,
             provenance: dict[str, Any]) -> GateOutcome:  # fmt: skip
    """Fly the subset (a local warm pool, CPU), compare, write gate.md and junit.xml into out_dir;
    with `update`, rewrite the baseline file with today's numbers."""
    from harness.suite.executors import LocalExecutor
    from harness.suite.suite import controller_types, run_suite

    oc = run_suite(specs, out_dir, LocalExecutor(jobs, controller_types(specs)), provenance=provenance, report=False)
    rows = compare(baseline, oc.records)
    md = markdown(rows, oc.records, path)
    xml = junit(rows, oc.records, oc.wall_s)
    (out_dir / "gate.md").write_text(md)
    (out_dir / "junit.xml").write_bytes(xml)
    changes: list[str] = []
    refused = ""
    if update and not oc.stopped:
        errors = [r["run_id"] for r in oc.records if r.get("status") != "ok"]
        if errors or len(oc.records) != len(specs):
            refused = f"runs raised or did not finish ({', '.join(errors) or 'missing records'}); the baseline is kept"
        else:
            new, changes = updated(baseline, oc.records, provenance)
            path.write_text(json.dumps(new, indent=2) + "\n")
    return GateOutcome(rows, oc.records, md, xml, oc.wall_s, changes, oc.stopped, refused)
