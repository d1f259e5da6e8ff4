"""The preflight, run: standalone (`sampi preflight`, `preflight_command`) or as the gate of
`sampi run --backend mavlink` (`RunGate`, through harness.mavlink.backend's preflight_gate hook).

Exit codes: 0 every check passed (warnings allowed), 1 a check failed (in a run: nothing armed,
nothing flown, preflight.md / preflight.json written in --out), 2 invalid input (a malformed URL,
no heartbeat within heartbeat_timeout_s, an unreadable scenario, vehicle or limits file: one line,
nothing written).
"""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import harness.preflight.checks as ck
from harness.core import VehicleParams
from harness.junit import check_junit_path, preflight_cases, write_junit
from harness.mavlink.backend import BackendError, BackendOptions, MocapInput, VehicleLink, mocap_url, quiet_mavsdk
from harness.preflight.limits import PreflightLimits, load_limits
from harness.preflight.measure import measure_link, measure_local, twin_flight, wait_heartbeat
from harness.preflight.report import COLUMNS, rows, write_json, write_markdown
from harness.scenario_io import LoadedScenario, ScenarioError, load_scenario, load_vehicle

DEFAULT_CONNECT = "udpin://127.0.0.1:14540"


class PreflightInputError(Exception):
    """Invalid input: nothing measured (exit 2)."""


@dataclass
class PreflightResult:
    checks: list[ck.Check]
    link: ck.LinkData
    local: ck.LocalData
    limits: PreflightLimits
    started_utc: str
    duration_s: float
    forced: bool = False

    @property
    def passed(self) -> bool:
        return not self.failed

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if c.status == "fail"]

    @property
    def warned(self) -> list[str]:
        return [c.name for c in self.checks if c.status == "warn"]

    @property
    def verdict(self) -> str:
        return "PASS" if self.passed else ("FORCED" if self.forced else "FAIL")

    def record(self) -> dict[str, Any]:
        """preflight.json: the checks, the measured numbers, the vehicle and parameter snapshot."""
        d = self.link
        return {
            "verdict": self.verdict, "passed": self.passed, "forced": self.forced, "failed": self.failed,
            "warned": self.warned, "started_utc": self.started_utc, "duration_s": self.duration_s,
            "connect": d.connect, "scenario": self.local.scenario, "device": self.local.device,
            "checks": [c.as_dict() for c in self.checks],
            "autopilot": {"autopilot": d.autopilot, "type": d.vehicle_type, "system_id": d.system_id,
                          "version": d.version, "mode": d.mode, "armed": d.armed,
                          "params_bytewise": d.params_bytewise},
            "params": dict(sorted(d.params.items())), "vehicle": self.local.vehicle,
            "limits": self.limits.model_dump(),
        }  # fmt: skip

    def summary_block(self) -> dict[str, Any]:
        """What summary.json says about the run's preflight."""
        return {"verdict": self.verdict, "passed": self.passed, "forced": self.forced, "failed": self.failed,
                "warned": self.warned, "report": "preflight.md", "json": "preflight.json"}  # fmt: skip

    def write(self, json_path: Path | None, md_path: Path | None) -> None:
        rec = self.record()
        if json_path is not None:
            write_json(json_path, rec)
        if md_path is not None:
            write_markdown(md_path, rec)


def run_preflight(
    vl: VehicleLink,
    loaded: LoadedScenario | None,
    scenario_file: str | None,
    vehicle: VehicleParams,
    device: str,
    lim: PreflightLimits,
    disk_path: Path,
) -> PreflightResult:
    """Every check on an open link that has seen the autopilot's heartbeat."""
    t0 = time.monotonic()
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    rate = lim.state_rate_hz or (float(loaded.scenario.rates.control_hz) if loaded is not None else 100.0)
    link = measure_link(vl, lim, rate, str(vl.url))
    local = measure_local(loaded, scenario_file, vehicle, device, lim, disk_path, vl.mocap is not None)
    if loaded is not None and local.scenario_error is None:
        twin_flight(loaded, link, local)
    return PreflightResult(ck.judge(link, local, lim), link, local, lim, started, time.monotonic() - t0)


def _inputs(
    scenario: Path | None, vehicle: str | None, limits_file: Path | None, window_s: float | None
) -> tuple[LoadedScenario | None, VehicleParams, PreflightLimits]:
    """Raises PreflightInputError with located messages."""
    try:
        lim = load_limits(limits_file, window_s=window_s)
        loaded = load_scenario(scenario) if scenario is not None else None
        if vehicle is not None:
            vp = load_vehicle(vehicle)
        elif loaded is not None:
            vp = loaded.plant_vehicle or loaded.vehicle
        else:
            vp = load_vehicle("table1")
    except ScenarioError as e:
        raise PreflightInputError("\n".join(e.messages)) from None
    return loaded, vp, lim


def preflight_command(
    connect: str,
    scenario: Path | None,
    vehicle: str | None,
    json_path: Path | None,
    md_path: Path | None,
    limits_file: Path | None = None,
    device: str = "cpu",
    mocap: str | None = None,
    window_s: float | None = None,
    log_dir: Path = Path("reports"),
    junit_path: Path | None = None,
) -> tuple[int, str, tuple[str, ...], list[list[str]], list[str]]:
    """`sampi preflight`: (exit code, table title, columns, rows, lines after the table). On
    invalid input the rows are empty and the lines are the errors. Without --json / --md the record
    goes to reports/preflight/<time>.json and .md; `junit_path`: JUnit XML too, one case a check."""
    if not (device == "cpu" or device.startswith("cuda")):
        return 2, "", COLUMNS, [], [f"error: --device: must be cpu or cuda[:N] (got {device!r})"]
    if check_junit_path(junit_path):
        return 2, "", COLUMNS, [], [f"error: {check_junit_path(junit_path)}"]
    try:
        loaded, vp, lim = _inputs(scenario, vehicle, limits_file, window_s)
        if mocap is not None:
            mocap_url(mocap)  # before the link is opened
    except PreflightInputError as e:
        return 2, "", COLUMNS, [], [f"error: {m}" for m in str(e).splitlines()]
    except BackendError as e:
        return 2, "", COLUMNS, [], [f"error: {e}"]
    mavsdk_log: list[str] = []
    quiet_mavsdk(mavsdk_log)
    try:
        vl = VehicleLink(BackendOptions(connect=connect, heartbeat_timeout_s=lim.heartbeat_timeout_s))
    except BackendError as e:
        return 2, "", COLUMNS, [], [f"error: {e}"]
    try:
        if not wait_heartbeat(vl, lim.heartbeat_timeout_s):
            return 2, "", COLUMNS, [], [f"error: no heartbeat at {vl.url} within {lim.heartbeat_timeout_s:g} s"]
        if mocap is not None:
            try:
                vl.mocap = MocapInput(mocap, vl.link, vl.target, BackendOptions().mocap_forward_hz)
            except BackendError as e:
                return 2, "", COLUMNS, [], [f"error: {e}"]
        result = run_preflight(vl, loaded, str(scenario) if scenario else None, vp, device, lim, log_dir)
    finally:
        vl.close()
    if json_path is None and md_path is None:
        stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        json_path = log_dir / "preflight" / f"{stamp}.json"
        md_path = log_dir / "preflight" / f"{stamp}.md"
    result.write(json_path, md_path)
    lines = [f"verdict: {result.verdict}" + (f" (failed: {', '.join(result.failed)})" if result.failed else "")]
    written = [p for p in (json_path, md_path) if p is not None]
    if junit_path is not None:
        cases = preflight_cases([c.as_dict() for c in result.checks])
        problem = write_junit(junit_path, f"sampi preflight {vl.url}", cases, result.duration_s)
        lines += [f"warning: could not write {problem}"] if problem else []
        written += [] if problem else [junit_path]
    lines.append("wrote " + ", ".join(str(p) for p in written))
    title = f"preflight {vl.url}: {result.verdict} ({result.duration_s:.1f} s)"
    return (0 if result.passed else 1), title, COLUMNS, rows(result.checks), lines


class RunGate:
    """The preflight of `sampi run --backend mavlink`: the backend calls it on its open link after
    connecting (before arming). On a failed check it refuses (BackendError, exit 1) unless `force`;
    then `write(out_dir)` leaves preflight.md / preflight.json in the run folder and returns the
    summary.json block."""

    def __init__(
        self,
        loaded: LoadedScenario,
        scenario_file: str,
        device: str,
        out_dir: Path,
        force: bool = False,
        limits_file: Path | None = None,
        echo: Callable[[str], None] = print,
    ) -> None:
        self.loaded, self.scenario_file, self.device, self.out_dir = loaded, scenario_file, device, out_dir
        self.force, self.echo = force, echo
        try:
            self.limits = load_limits(limits_file)
        except ScenarioError as e:
            raise PreflightInputError("\n".join(e.messages)) from None
        self.result: PreflightResult | None = None

    def __call__(self, vl: VehicleLink) -> None:
        vp = self.loaded.plant_vehicle or self.loaded.vehicle
        r = run_preflight(vl, self.loaded, self.scenario_file, vp, self.device, self.limits, self.out_dir)
        r.forced = self.force and not r.passed
        self.result = r
        for row in rows(r.checks):
            if row[1] in ("WARN", "FAIL"):
                self.echo(f"preflight {row[1]}: {row[0]}: {row[2]} (limit {row[3]}); {row[4]}")
        if r.passed:
            self.echo(f"preflight: PASS ({len(r.checks)} checks, {len(r.warned)} warnings, {r.duration_s:.1f} s)")
            return
        if self.force:
            self.echo(f"preflight: FAILED {', '.join(r.failed)}; --force-preflight: flying anyway")
            return
        raise BackendError(
            f"preflight failed: {', '.join(r.failed)}; the vehicle was not armed (see preflight.md; "
            "--force-preflight flies anyway)",
            exit_code=1,
        )

    def measured_rig(self) -> dict[str, Any] | None:
        """The twin flight's rig: this vehicle's loop as measured (None: no twin flown)."""
        twin = self.result.local.twin if self.result is not None else None
        return None if twin is None else twin.get("rig")

    def write(self, out_dir: Path) -> dict[str, Any]:
        if self.result is None:
            return {"verdict": "NOT RUN"}
        self.result.write(out_dir / "preflight.json", out_dir / "preflight.md")
        return self.result.summary_block()
