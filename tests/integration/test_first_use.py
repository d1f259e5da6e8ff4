"""What a flight-test engineer hit on first use (issue: lost flights, runs that pass without
flying, reports that don't render), one test per bug, and the README's exit-code table."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import app

runner = CliRunner()
FIX = Path(__file__).resolve().parents[2] / "fixtures" / "scenarios"


def _run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def _hover(root: Path) -> str:
    return str(root / "scenarios" / "hover.yaml")


# --- 1. the output folder is checked before flying ---------------------------------------------


def test_an_existing_file_as_out_is_refused_before_flying(root: Path, tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("keep me")
    code, text = _run("run", _hover(root), "--out", str(f), "--duration", "0.2")
    assert code == 2 and "--out" in text and "not a folder" in text and "Traceback" not in text
    assert f.read_text() == "keep me"


def test_a_path_under_a_file_is_refused(root: Path, tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("")
    code, text = _run("run", _hover(root), "--out", str(f / "run"), "--duration", "0.2")
    assert code == 2 and "is a file" in text


def test_an_unwritable_place_is_refused(root: Path) -> None:
    """procfs refuses new entries even to root (permission bits would not stop root)."""
    code, text = _run("run", _hover(root), "--out", "/proc/self/sampi-run", "--duration", "0.2")
    assert code == 2 and "cannot write" in text and "Traceback" not in text


def test_a_non_empty_run_folder_needs_force(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("an earlier flight")
    code, text = _run("run", _hover(root), "--out", str(out), "--duration", "0.2", "-q")
    assert code == 2 and "--force" in text and (out / "old.txt").exists() and not (out / "summary.json").exists()
    code, text = _run("run", _hover(root), "--out", str(out), "--duration", "0.2", "-q", "--force")
    assert code == 0, text
    assert (out / "summary.json").is_file()


# --- 2. a flight that did not complete never passes --------------------------------------------


def test_nan_inside_a_vector_is_invalid_input(tmp_path: Path) -> None:
    f = tmp_path / "nan.yaml"
    f.write_text(
        "name: n\nduration_s: 1\ntrajectory: {type: hover}\n"
        "disturbances:\n  - {type: wind, vel_w_mps: [.nan, 0, 0]}\ngates: {crash: allowed}\n"
    )
    code, text = _run("validate", str(f))
    assert code == 2 and f"{f}:5: disturbances[0].vel_w_mps[0]: must be a finite number (got nan)" in text
    code, text = _run("run", str(f), "--out", str(tmp_path / "o"))
    assert code == 2 and not (tmp_path / "o").exists()


def test_a_non_finite_vehicle_file_is_invalid(tmp_path: Path) -> None:
    v = tmp_path / "v.yaml"
    v.write_text("name: v\nmass_kg: .inf\n")
    f = tmp_path / "s.yaml"
    f.write_text(f"name: s\nduration_s: 1\nvehicle: {v}\ntrajectory: {{type: hover}}\n")
    code, text = _run("validate", str(f))
    assert code == 2 and f"{v}:2: mass_kg: must be a finite number" in text


def test_divergence_is_its_own_status_and_never_a_pass(tmp_path: Path) -> None:
    code, text = _run("run", str(FIX / "diverges.yaml"), "--out", str(tmp_path / "d"), "-q")
    assert code == 1, text
    s = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert s["exit_status"] == "diverged" and s["passed"] is False and s["verdict"] == "DIVERGED"
    assert s["crashed"] is False and s["completed"] is False


def test_an_early_end_under_crash_allowed_fails(tmp_path: Path) -> None:
    code, text = _run("run", str(FIX / "falls_allowed.yaml"), "--out", str(tmp_path / "f"), "-q")
    assert code == 1, text
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    gates = {g["name"]: g for g in s["gates"]}
    assert gates["crash"]["passed"] is True and gates["whole_flight"]["passed"] is False
    assert gates["mae_m"]["passed"] is False and "whole flight" in gates["mae_m"]["note"]


# --- 3. signals keep what was flown ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("sig", "code", "status"), [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_signal_mid_flight_writes_what_was_flown(
    root: Path, tmp_path: Path, sig: signal.Signals, code: int, status: str
) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "run", str(FIX / "long_hover.yaml"), "--out", str(out), "-q"],
        cwd=root, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60.0  # the imports and the build: --out is made just before the flight
    while time.monotonic() < deadline and not out.is_dir() and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(1.0)  # about a second of flight
    proc.send_signal(sig)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == code, text
    s = json.loads((out / "summary.json").read_text())
    assert s["exit_status"] == status and s["passed"] is False and s["flown_s"] > 0
    assert (out / "trajectory.csv").read_text().count("\n") > 10
    assert s["verdict"] == status.upper()
    assert status.upper() in (out / "report.md").read_text().splitlines()[0]


# --- 4. files that are not UTF-8 text ------------------------------------------------------------


def test_latin1_and_binary_files_are_named_and_validate_goes_on(root: Path, tmp_path: Path) -> None:
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"# vitesse du vent \xe9lev\xe9e\nname: l\nduration_s: 1\ntrajectory: {type: hover}\n")
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(bytes(range(256)))
    code, text = _run("validate", str(latin), str(binary), _hover(root))
    assert code == 2 and "Traceback" not in text
    assert f"{latin}:1: not UTF-8 text" in text and f"{binary}: not a text file" in text
    assert "ok" in text and "hover.yaml" in text


# --- 5.-9. ------------------------------------------------------------------------------------


def test_duplicate_keys_are_refused_with_both_lines(tmp_path: Path) -> None:
    f = tmp_path / "dup.yaml"
    f.write_text("name: d\nduration_s: 1\ntrajectory: {type: hover}\nduration_s: 2\n")
    code, text = _run("validate", str(f))
    assert code == 2 and f"{f}:4: duplicate key 'duration_s' (first at line 2)" in text
    g = tmp_path / "dup2.yaml"
    g.write_text("name: d\nduration_s: 1\ntrajectory:\n  type: circle\n  radius_m: 1\n  radius_m: 2\n")
    code, text = _run("validate", str(g))
    assert code == 2 and f"{g}:6: duplicate key 'radius_m' (first at line 5)" in text


def test_a_duration_shorter_than_one_tick_is_refused(root: Path, tmp_path: Path) -> None:
    code, text = _run("run", _hover(root), "--duration", "0.001", "--out", str(tmp_path / "o"))
    assert code == 2 and "--duration" in text and "one control period" in text
    assert not (tmp_path / "o").exists()


def test_report_md_gate_table_renders(root: Path, tmp_path: Path) -> None:
    code, text = _run("run", _hover(root), "--duration", "0.5", "--out", str(tmp_path / "r"), "-q")
    assert code == 0, text
    lines = (tmp_path / "r" / "report.md").read_text().splitlines()
    i = lines.index("| gate | value | limit | result |")
    assert lines[i + 1] == "|---|---|---|---|" and lines[i + 2].startswith("| mae_m |")
    html = (tmp_path / "r" / "report.html").read_text()
    for part in ("PASS", "Gates", "Metrics", "Configuration", "px4_like", "xy.png"):
        assert part in html, part


def test_nan_is_not_called_out_of_range(tmp_path: Path) -> None:
    f = tmp_path / "n.yaml"
    f.write_text("name: n\nduration_s: .nan\ntrajectory: {type: hover}\n")
    code, text = _run("validate", str(f))
    assert code == 2 and "must be a finite number (got nan)" in text and "3600" not in text


def test_a_controller_override_is_announced_and_recorded(root: Path, tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(
        "name: s\nduration_s: 0.3\ntrajectory: {type: hover}\n"
        "controller: {type: l1_mpc, rate_lpf_hz: 20.0}\n"
    )
    code, text = _run("run", str(f), "--controller", "px4_pid", "--seed", "4", "--out", str(tmp_path / "o"), "-q")
    assert code == 0, text
    assert "drops its fields: rate_lpf_hz" in text
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    ov = {o["flag"]: o for o in s["provenance"]["overrides"]}
    assert ov["--controller"]["was"]["type"] == "l1_mpc" and ov["--controller"]["dropped"] == ["rate_lpf_hz"]
    assert ov["--seed"]["now"] == 4 and s["seed"] == 4


# --- what users expect -------------------------------------------------------------------------


def test_summary_says_what_made_it(root: Path, tmp_path: Path) -> None:
    code, text = _run("run", _hover(root), "--duration", "0.2", "--out", str(tmp_path / "o"), "-q")
    assert code == 0, text
    p = json.loads((tmp_path / "o" / "summary.json").read_text())["provenance"]
    assert p["sampi_version"] and p["utc"].endswith("+00:00") and isinstance(p["command"], list)
    for pkg in ("python", "numpy", "warp-lang", "casadi", "rerun-sdk"):
        assert pkg in p["versions"]
    assert p["machine"]["cpus"] >= 1
    if (root / ".git").exists():
        assert p["git_commit"] and len(p["git_commit"]) >= 40


def test_version_flag() -> None:
    code, text = _run("--version")
    assert code == 0 and text.startswith("sampi ")


def test_output_reads_in_a_ci_log(root: Path, tmp_path: Path) -> None:
    """Piped: no escape codes, no 80-column wrapping, no CUDA warning on a CPU-only machine."""
    env = {k: v for k, v in os.environ.items() if k not in ("FORCE_COLOR", "COLUMNS")}
    proc = subprocess.run(
        [sys.executable, "-m", "cli", "run", _hover(root), "--controller", "sa_mppi", "--duration", "0.05",
         "--out", str(tmp_path / ("a_long_folder_name_" * 4))],
        cwd=root, capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    both = proc.stdout + proc.stderr
    assert proc.returncode == 0, both
    assert "\x1b[" not in both and "CUDA" not in both
    wrote = [line for line in proc.stdout.splitlines() if line.startswith("wrote ")]
    assert len(wrote) == 1 and len(wrote[0]) > 80 and wrote[0].endswith("_/"), proc.stdout  # not wrapped


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _accepts(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_view_streams_to_a_running_rerun_proxy(root: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    rerun_bin = Path(sys.executable).parent / "rerun"
    if not rerun_bin.exists():
        pytest.skip("the rerun binary is not installed beside this Python")
    port = _free_port()
    saved = tmp_path / "live.rrd"
    # its own process group: the `rerun` beside Python is a wrapper that starts the viewer's binary
    # as its child, which outlives the wrapper's end
    srv = subprocess.Popen(
        [str(rerun_bin), "--save", str(saved), "--port", str(port), "--bind", "127.0.0.1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    want = {"/world/vehicle", "/plots/error_m", "/verdict"}

    def saved_paths() -> set[str]:
        with contextlib.suppress(Exception):  # not there yet, or a chunk half written
            return {str(c.entity_path) for c in RrdReader(saved).stream().to_chunks()}
        return set()

    try:
        deadline = time.monotonic() + 10.0  # the proxy listening (0.25 s here)
        while time.monotonic() < deadline and not _accepts(port):
            time.sleep(0.05)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        code, text = _run("run", _hover(root), "--duration", "1", "--out", str(tmp_path / "o"), "-q", "--view", url)
        assert code == 0, text
        deadline = time.monotonic() + 10.0  # what was streamed, saved
        while time.monotonic() < deadline and not want <= saved_paths():
            time.sleep(0.1)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(srv.pid, signal.SIGTERM)
        srv.wait(timeout=10)
    paths = {str(c.entity_path) for c in RrdReader(saved).stream().to_chunks()}
    assert want <= paths
    assert (tmp_path / "o" / "run.rrd").is_file()
    assert "/verdict" in {str(c.entity_path) for c in RrdReader(tmp_path / "o" / "run.rrd").stream().to_chunks()}


def test_view_to_nowhere_is_invalid_input(root: Path, tmp_path: Path) -> None:
    code, text = _run("run", _hover(root), "--duration", "0.2", "--out", str(tmp_path / "o"), "--view", "not a url")
    assert code == 2 and "--view" in text and "Traceback" not in text


# --- the README's exit-code table, row by row ------------------------------------------------------


def test_the_readme_exit_code_table_holds(root: Path) -> None:
    readme = (root / "README.md").read_text()
    for row in ("| 0 |", "| 1 |", "| 2 |", "| 130 |", "| 143 |"):
        assert row in readme, row
