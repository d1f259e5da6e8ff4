"""`sampi preflight` against `sim-vehicle` over loopback UDP: a healthy vehicle passes every
check; each injected fault fails exactly its check; `sampi run --backend mavlink` refuses to arm
on a failure and, with --force-preflight, flies and records what it flew past.

Every port is a fresh free one on 127.0.0.1; every wait is bounded (the preflight's own window,
1 s here). The controller's deadline is a timing: it is measured in every case and its verdict
must agree with its own numbers, but it is never required to pass (a loaded CI machine decides).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("mavsdk")
pytest.importorskip("pymavlink")

from harness.mavlink.backend import run_command
from harness.mavlink.sim_vehicle import SimOptions, SimVehicle
from harness.preflight import CHECK_NAMES, RunGate, preflight_command
from harness.scenario_io import apply_overrides, load_scenario

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
HOVER = ROOT / "scenarios" / "hover.yaml"
WINDOW_S = 1.0
TIMINGS = {"controller_deadline"}  # measured, never asserted (see the module docstring)
FAULT_CHECK: dict[str, str | set[str]] = {
    # (a 150 ms link: the twin flight's hover, compensated as the flight's, holds its gates behind it)
    "low_battery": "battery", "stale_position": "state_fresh", "slow_rate": "state_rate", "high_latency": "latency",
    "estimator_unhealthy": "health", "bad_param": "COM_OF_LOSS_T", "armed": "disarmed", "geofence_off": "geofence",
    "not_px4": "autopilot",
}  # fmt: skip


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


Start = Callable[..., tuple[SimVehicle, str]]


@pytest.fixture(scope="session")
def start_sim(serve_when_heard: Callable[..., SimVehicle]) -> Start:
    """start_sim(fault, lockstep, **options): (a sim-vehicle serving from the moment its client
    listens, its URL)."""

    def start(fault: str | None = None, lockstep: bool = False, **kw: Any) -> tuple[SimVehicle, str]:
        port = free_port()
        url = f"udpin://127.0.0.1:{port}"
        opt = SimOptions(connect=url, fault=fault, lockstep=lockstep, **kw)
        return serve_when_heard(SimVehicle(load_scenario(HOVER), opt), port), url

    return start


@pytest.fixture(scope="module")
def healthy(start_sim: Start) -> Iterator[tuple[SimVehicle, str]]:
    sim, url = start_sim()
    yield sim, url
    sim.stop()


def preflight(url: str, tmp: Path, scenario: Path | None = HOVER, **kw: Any) -> tuple[int, dict[str, Any]]:
    code, _, _, rows, lines = preflight_command(url, scenario, None, tmp / "pf.json", tmp / "pf.md", window_s=WINDOW_S,
                                                **kw)  # fmt: skip
    assert code in (0, 1), lines
    record = json.loads((tmp / "pf.json").read_text())
    assert [r[0] for r in rows] == list(CHECK_NAMES) == [c["name"] for c in record["checks"]]
    assert code == (1 if record["failed"] else 0)
    return code, record


def failed(record: dict[str, Any]) -> set[str]:
    """The failed checks but the timings, whose verdict must agree with what they measured."""
    checks = {c["name"]: c for c in record["checks"]}
    d = checks["controller_deadline"]
    if d["status"] != "skip":  # a second window judges when only the first's p99 was over
        data, budget = d["data"], d["data"]["budget_ms"]
        again = data.get("again", data)
        assert (d["status"] == "pass") == (data["median"] <= budget and min(data["p99"], again["p99"]) <= budget), d
    return set(record["failed"]) - TIMINGS


def status(record: dict[str, Any], name: str) -> str:
    return str(next(c["status"] for c in record["checks"] if c["name"] == name))


def test_a_healthy_sim_vehicle_passes_every_check(healthy: tuple[SimVehicle, str], tmp_path: Path) -> None:
    _, url = healthy
    t0 = time.monotonic()
    _, rec = preflight(url, tmp_path, junit_path=tmp_path / "pf.xml")
    assert time.monotonic() - t0 < 20.0  # bounded, not a timing: the window is 1 s
    assert failed(rec) == set() and rec["warned"] == [], [(c["name"], c["value"]) for c in rec["checks"]
                                                          if c["status"] in ("fail", "warn")]  # fmt: skip
    suite = ET.parse(tmp_path / "pf.xml").getroot().find("testsuite")  # one case a check
    assert suite is not None and [c.get("name") for c in suite.iter("testcase")] == list(CHECK_NAMES)
    assert suite.get("failures") == str(len(rec["failed"])) and suite.get("skipped") == "3"
    skipped = {c["name"] for c in rec["checks"] if c["status"] == "skip"}
    assert skipped == {"mocap", "EKF2_EV_CTRL", "guidance"}  # no --mocap; px4_pid has no guidance
    twin = next(c for c in rec["checks"] if c["name"] == "twin_flight")  # hover behind the loop just measured
    assert twin["status"] == "pass" and twin["data"]["rig"]["state"]["grid_s"] == 0.008, twin
    assert status(rec, "controller_deadline") in ("pass", "fail")  # measured
    # the snapshot: the parameters as PX4 encodes them, the vehicle file, the autopilot
    assert rec["params"]["COM_OF_LOSS_T"] == pytest.approx(0.5) and rec["params"]["COM_RCL_EXCEPT"] == 4
    assert rec["vehicle"]["name"] == "table1" and rec["autopilot"]["version"] == "v1.16.0"
    md = (tmp_path / "pf.md").read_text()
    assert "| state_rate | pass |" in md and "## Parameters read" in md and "| GF_ACTION | 2 |" in md


@pytest.mark.parametrize("fault", sorted(FAULT_CHECK))
def test_each_fault_fails_exactly_its_check(start_sim: Start, fault: str, tmp_path: Path) -> None:
    sim, url = start_sim(fault)
    try:
        _, rec = preflight(url, tmp_path)
    finally:
        sim.stop()
    not_passed = [(c["name"], c["value"]) for c in rec["checks"] if c["status"] != "pass"]
    want = FAULT_CHECK[fault]
    assert failed(rec) == (want if isinstance(want, set) else {want}), not_passed
    assert not sim.armed or fault == "armed"  # the preflight never arms


def test_mocap_input_is_checked_and_vision_fusion_then_required(start_sim: Start, tmp_path: Path) -> None:
    mp = free_port()
    sim, url = start_sim(mocap_out=f"udpout://127.0.0.1:{mp}", mocap_rate_hz=100.0)  # offered 100 Hz, 150 required
    try:
        _, rec = preflight(url, tmp_path, scenario=None, mocap=f"udpin://127.0.0.1:{mp}")
    finally:
        sim.stop()
    checks = {c["name"]: c for c in rec["checks"]}
    assert failed(rec) == {"mocap"}, checks["mocap"]
    assert 80.0 < checks["mocap"]["data"]["received_hz"] < 120.0
    assert 25.0 <= checks["mocap"]["data"]["forwarded_hz"] <= 55.0
    assert checks["EKF2_EV_CTRL"]["status"] == "pass"  # judged with --mocap (15: hpos + vpos)
    assert {n for n, c in checks.items() if c["status"] == "skip"} == {
        "scenario", "thrust_margin", "controller_deadline", "guidance", "twin_flight"}  # fmt: skip


def test_sa_mppi_is_timed_on_the_cpu_with_its_guidance_process(healthy: tuple[SimVehicle, str], tmp_path: Path) -> None:
    pytest.importorskip("warp")
    pytest.importorskip("casadi")
    _, url = healthy
    _, rec = preflight(url, tmp_path, scenario=ROOT / "scenarios" / "circle_wind_realtime.yaml")
    checks = {c["name"]: c for c in rec["checks"]}
    g = checks["guidance"]["data"]
    assert g["mode"] == "realtime" and g["solves_per_s"] > 0 and g["start_s"] >= 0, g
    assert checks["controller_deadline"]["data"]["controller"] == "sa_mppi"
    assert failed(rec) - {"guidance"} == set()  # the guidance's rate is a timing too: measured, not asserted


def test_the_run_refuses_to_arm_on_a_failure_and_forced_flies_and_records_it(start_sim: Start, tmp_path: Path) -> None:
    loaded, ov = apply_overrides(load_scenario(HOVER), duration_s=1.0)
    limits = tmp_path / "limits.yaml"  # the module's 1 s window (test_mavlink's CLI flight keeps the default 2 s)
    limits.write_text(f"window_s: {WINDOW_S}\n")
    sim, url = start_sim("bad_param", lockstep=True)
    lines: list[str] = []
    try:
        out = tmp_path / "refused"
        gate = RunGate(loaded, str(HOVER), "cpu", out, limits_file=limits, echo=lines.append)
        code, msgs = run_command(loaded, ov, str(HOVER), out, "cpu", url, None, ["test"], gate)
        assert code == 1 and "preflight failed: COM_OF_LOSS_T" in msgs[0], msgs
        assert sorted(p.name for p in out.iterdir()) == ["preflight.json", "preflight.md"]
        assert not any(e.what.startswith("armed") for e in sim.events)  # nothing armed, nothing flown
        assert any(line.startswith("preflight FAIL: COM_OF_LOSS_T") for line in lines)

        out = tmp_path / "forced"
        gate = RunGate(loaded, str(HOVER), "cpu", out, force=True, limits_file=limits, echo=lines.append)
        code, msgs = run_command(loaded, ov, str(HOVER), out, "cpu", url, None, ["test"], gate)
    finally:
        sim.stop()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == "completed", msgs
    pre = summary["preflight"]
    assert pre["forced"] and not pre["passed"] and "COM_OF_LOSS_T" in pre["failed"]
    assert failed(json.loads((out / "preflight.json").read_text())) == {"COM_OF_LOSS_T"}
    assert "Preflight FORCED (--force-preflight) past failed checks: COM_OF_LOSS_T" in (out / "report.md").read_text()
    assert "[preflight.md](preflight.md)" in (out / "report.md").read_text()
    assert (out / "preflight.md").read_text().startswith("# Preflight: FORCED")


def test_bad_input_is_exit_2_with_one_line_and_nothing_written(tmp_path: Path) -> None:
    bad_limits = tmp_path / "limits.yaml"
    bad_limits.write_text("battery_min_pct: 30\nbatery_warn_pct: 50\n")
    short = tmp_path / "short.yaml"
    short.write_text("heartbeat_timeout_s: 0.5\n")
    cases = [
        ("udpin:/127.0.0.1", HOVER, None, "not a connection URL"),
        (f"udpin://127.0.0.1:{free_port()}", HOVER, short, "no heartbeat"),
        (f"udpin://127.0.0.1:{free_port()}", tmp_path / "missing.yaml", None, "cannot read"),
        (f"udpin://127.0.0.1:{free_port()}", HOVER, bad_limits, "limits.yaml:2: batery_warn_pct: unknown field"),
    ]
    for url, scenario, limits, match in cases:
        t0 = time.monotonic()
        code, _, _, rows, lines = preflight_command(url, scenario, None, tmp_path / "x.json", None, limits)
        assert code == 2 and rows == [] and any(match in line for line in lines), (match, lines)
        assert time.monotonic() - t0 < 3.0
    code, _, _, rows, lines = preflight_command(f"udpin://127.0.0.1:{free_port()}", HOVER, None, tmp_path / "x.json",
                                                None, junit_path=tmp_path)  # fmt: skip
    assert code == 2 and rows == [] and lines == [f"error: --junit {tmp_path}: is a folder; give a file name "
                                                  f"(e.g. {tmp_path / 'junit.xml'})"]  # fmt: skip
    assert not (tmp_path / "x.json").exists()


def test_the_cli_prints_the_table_writes_the_record_and_exits_1_on_a_fault(tmp_path: Path) -> None:
    p = free_port()
    exe = [sys.executable, str(ROOT / "cli.py")]
    sim = subprocess.Popen([*exe, "sim-vehicle", "--connect", f"udpin://127.0.0.1:{p}", "--fault", "geofence_off",
                            "--duration", "30"], cwd=ROOT, stdout=subprocess.DEVNULL)  # fmt: skip
    try:
        r = subprocess.run([*exe, "preflight", "--connect", f"udpin://127.0.0.1:{p}", "--scenario", str(HOVER),
                            "--window", "1", "--json", str(tmp_path / "p.json"), "--md", str(tmp_path / "p.md")],
                           cwd=ROOT, capture_output=True, text=True, timeout=60,
                           env={**os.environ, "COLUMNS": "100"})  # fmt: skip
    finally:
        sim.terminate()
        sim.wait(timeout=10)
    assert r.returncode == 1, r.stderr
    row = next(line for line in r.stdout.splitlines() if line.startswith("geofence "))
    assert "FAIL" in row and "set GF_ACTION" in " ".join(r.stdout.split()) and "verdict: FAIL" in r.stdout
    table = r.stdout.split("verdict:")[0].splitlines()
    assert max(len(line) for line in table) <= 100, r.stdout  # COLUMNS: long cells wrap in their column
    assert failed(json.loads((tmp_path / "p.json").read_text())) == {"geofence"}
    assert (tmp_path / "p.md").is_file() and "Traceback" not in r.stderr
    bad = subprocess.run([*exe, "preflight", "--connect", "127.0.0.1:14540"], cwd=ROOT, capture_output=True,
                         text=True, timeout=30)  # fmt: skip
    assert bad.returncode == 2 and "not a connection URL" in bad.stderr and "Traceback" not in bad.stderr
