"""A new user's trial (issue 23): bad input is one `error:` line and exit 2, found before anything
flies or is written; flights that cannot succeed are refused; a resumed suite is the suite it
resumes. One test per finding."""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli import app

runner = CliRunner()


def _run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def _hover(root: Path) -> str:
    return str(root / "scenarios" / "hover.yaml")


def _one_error_line(text: str) -> str:
    """The output is exactly one line, the project's `error: ...` (no usage box, no traceback)."""
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    assert lines[0].startswith("error: "), text
    assert "Traceback" not in text and "\u256d" not in text and "Usage:" not in text, text
    return lines[0]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --- 2. one line, exit 2, before anything flies --------------------------------------------------------

SIM = ["--connect", "udpin://127.0.0.1:{port}", "--duration", "1"]  # a value let through serves for 1 s only


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["run", "{hover}", "--seed", "abc"], "--seed"),
        (["run", "{hover}", "--duration", "x"], "--duration"),
        (["run", "{hover}", "--no-such-option"], "--no-such-option"),
        (["run"], "scenario"),
        (["run", "{missing}"], "cannot read"),
        (["run", "{folder}"], "cannot read"),
        (["validate", "{missing}"], "cannot read"),
        (["suite", "{hover}", "--seeds", "abc"], "--seeds"),
        (["bench", "controllers", "--steps", "3"], "--steps"),
        (["sim-vehicle", *SIM, "--mocap-rate", "fast"], "--mocap-rate"),
        (["sim-vehicle", *SIM, "--mocap-dropout", "1.5"], "--mocap-dropout"),
        (["sim-vehicle", *SIM, "--mocap-dropout", "-0.1"], "--mocap-dropout"),
        (["sim-vehicle", *SIM, "--mocap-rate", "0"], "--mocap-rate"),
        (["sim-vehicle", *SIM, "--mocap-latency", "-1"], "--mocap-latency"),
        (["preflight", "--window", "soon"], "--window"),
        (["bench", "controllers", "--controller", "px4_pid", "--no-peer", "--check", "{missing}"], "--check"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(root: Path, tmp_path: Path, args: list[str], named: str) -> None:
    fmt = {"hover": _hover(root), "missing": str(tmp_path / "nothing.yaml"), "folder": str(tmp_path),
           "port": str(_free_udp_port())}  # fmt: skip
    code, text = _run(*(a.format(**fmt) for a in args))
    assert code == 2, text
    assert named in _one_error_line(text)


def test_a_bench_on_a_device_that_is_not_here_is_refused_before_timing(tmp_path: Path) -> None:
    from harness.bench import device_problem

    if device_problem("cuda:0") is None:
        pytest.skip("this machine has a CUDA device 0")
    out = tmp_path / "b.json"
    for args in (["controllers", "--steps", "10", "--no-peer"], ["profile"], ["trace", "--out", str(tmp_path / "t")]):
        code, text = _run("bench", *args, "--device", "cuda:0", *(["--json", str(out)] if args[0] == "controllers"
                                                                 else []))  # fmt: skip
        assert code == 2, text
        assert "--device cuda:0" in _one_error_line(text)
    assert not out.exists() and not (tmp_path / "t").exists()


@pytest.mark.parametrize("what", ["junit", "json"])
def test_an_output_file_that_is_a_folder_is_refused_before_anything_runs(root: Path, tmp_path: Path, what: str) -> None:
    """`gate --junit DIR` flew the whole gate and then raised; `bench ... --json DIR` timed first."""
    folder = tmp_path / "a_folder"
    folder.mkdir()
    if what == "junit":
        base = tmp_path / "ci.json"
        scn = os.path.relpath(_hover(root), tmp_path)
        base.write_text(json.dumps({"runs": [{"id": "h", "scenario": scn, "controller": "px4_pid", "seed": 1,
                                              "duration_s": 0.5}]}))  # fmt: skip
        args = ["gate", "--baseline", str(base), "--junit", str(folder), "--out", str(tmp_path / "g")]
    else:
        args = ["bench", "jitter", "--seconds", "0.1", "--json", str(folder)]
    code, text = _run(*args)
    assert code == 2, text
    assert str(folder) in _one_error_line(text) and "folder" in text
    assert not (tmp_path / "g").exists() and list(folder.iterdir()) == []


# --- 2. --mocap's URL, checked before the link is used --------------------------------------------------


@pytest.fixture(scope="module")
def vehicle() -> Iterator[str]:
    pytest.importorskip("mavsdk")
    pytest.importorskip("pymavlink")
    from harness.mavlink.sim_vehicle import SimOptions, SimVehicle
    from harness.scenario_io import load_scenario

    url = f"udpin://127.0.0.1:{_free_udp_port()}"
    root = Path(__file__).resolve().parents[2]
    sim = SimVehicle(load_scenario(root / "scenarios" / "hover.yaml"), SimOptions(connect=url)).start()
    yield url
    sim.stop()


@pytest.mark.parametrize("mocap", ["tcp://x", "udpin://127.0.0.1", "udpout://127.0.0.1:5005"])
def test_a_bad_mocap_url_is_one_line_with_a_vehicle_answering(
    root: Path, tmp_path: Path, vehicle: str, mocap: str
) -> None:
    out = tmp_path / "pf"
    code, text = _run("preflight", "--connect", vehicle, "--scenario", _hover(root), "--mocap", mocap,
                      "--json", str(out / "p.json"), "--md", str(out / "p.md"), "--window", "0.5")  # fmt: skip
    assert code == 2, text
    assert _one_error_line(text).startswith(f"error: --mocap {mocap}") and not out.exists()
    run_out = tmp_path / "run"
    code, text = _run("run", _hover(root), "--backend", "mavlink", "--connect", vehicle, "--mocap", mocap,
                      "--out", str(run_out), "-q")  # fmt: skip
    assert code == 2, text
    assert _one_error_line(text).startswith(f"error: --mocap {mocap}") and not run_out.exists()


def test_a_bad_mocap_url_is_found_before_waiting_for_a_heartbeat(root: Path, tmp_path: Path) -> None:
    """Nothing answers here: the --mocap error comes first, not the heartbeat's timeout."""
    pytest.importorskip("mavsdk")
    nowhere = f"udpin://127.0.0.1:{_free_udp_port()}"
    code, text = _run("preflight", "--connect", nowhere, "--mocap", "tcp://x", "--json", str(tmp_path / "p.json"))
    assert code == 2 and "--mocap" in _one_error_line(text) and "heartbeat" not in text, text


# --- 3. flights that cannot succeed are refused ---------------------------------------------------------

CANNOT = {
    "thrust": ("trajectory: {type: circle, radius_m: 1.0, period_s: 0.9}\n", ":3: trajectory: "),
    "tilt": ("trajectory: {type: circle, period_s: 3.0}\nlimits: {max_tilt_rad: 0.3}\n", ":3: trajectory: "),
    "floor": ("trajectory: {type: hover}\nlimits: {floor_m: 1.5}\n", ":4: limits.floor_m: "),
    "wind": ("trajectory: {type: hover}\ndisturbances: [{type: wind, vel_w_mps: [35.0, 0, 0]}]\n",
             ":4: disturbances[0].vel_w_mps: "),
    "vehicle": ("trajectory: {type: hover}\nplant: {type: px4_like, mismatch: {mass: 5.0}}\n", ":4: plant.mismatch: "),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CANNOT))
def test_validate_and_run_refuse_a_flight_that_cannot_succeed(tmp_path: Path, case: str) -> None:
    body, where = CANNOT[case]
    f = tmp_path / "s.yaml"
    f.write_text("name: s\nduration_s: 1\n" + body)
    code, text = _run("validate", str(f))
    assert code == 2 and _one_error_line(text).startswith(f"error: {f}{where}"), text
    out = tmp_path / "o"
    code, text = _run("run", str(f), "--out", str(out), "-q")
    assert code == 2 and _one_error_line(text).startswith(f"error: {f}{where}"), text
    assert not out.exists()


def test_a_thrust_above_the_margin_warns_and_flies(tmp_path: Path) -> None:
    f = tmp_path / "w.yaml"
    f.write_text("name: w\nduration_s: 1.5\ntrajectory: {type: circle, radius_m: 1.0, period_s: 1.05}\n")
    code, text = _run("validate", str(f))
    assert code == 0 and f"warning: {f}:3: trajectory: " in text and "90%" in text, text
    code, text = _run("run", str(f), "--out", str(tmp_path / "o"), "-q")
    assert f"warning: {f}:3: trajectory: " in text and (tmp_path / "o" / "summary.json").is_file(), text


def test_a_suite_sweep_into_a_flight_that_cannot_succeed_is_refused(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "s"
    code, text = _run("suite", str(root / "scenarios" / "circle_nominal.yaml"), "--sweep",
                      "trajectory.period_s=6.0,0.8", "--out", str(out))  # fmt: skip
    assert code == 2 and "--sweep trajectory.period_s=0.8" in _one_error_line(text) and "trajectory" in text, text
    assert not out.exists()


# --- 4. a resumed suite is the suite it resumes; why a suite failed; --view checked first -----------------


@pytest.fixture(scope="module")
def failed_suite(root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished suite of a hover that passes and a gate no flight can meet."""
    out = tmp_path_factory.mktemp("suite") / "s"
    code, text = _run("suite", _hover(root), str(root / "fixtures" / "scenarios" / "impossible_gate.yaml"),
                      "--controllers", "px4_pid", "--duration", "0.5", "--out", str(out), "-q")  # fmt: skip
    assert code == 1, text
    return out


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["{hover}", "--controllers", "px4_pid", "--duration", "0.5"], "PATH"),
        (["{hover}", "{gate}", "--controllers", "px4_pid", "--duration", "1.0"], "--duration: was 0.5, now 1.0"),
        (["{hover}", "{gate}", "--duration", "0.5"], "--controllers: was px4_pid, now (not given)"),
        (["{hover}", "{gate}", "--controllers", "px4_pid", "--duration", "0.5", "--seeds", "2"], "--seeds"),
        (["{hover}", "{gate}", "--controllers", "px4_pid", "--duration", "0.5", "--sweep", "seed=1,2"], "--sweep"),
    ],
)
def test_resume_with_other_arguments_is_refused_naming_them(
    root: Path, failed_suite: Path, args: list[str], named: str
) -> None:
    before = _snapshot(failed_suite)
    fmt = {"hover": _hover(root), "gate": str(root / "fixtures" / "scenarios" / "impossible_gate.yaml")}
    code, text = _run("suite", *(a.format(**fmt) for a in args), "--out", str(failed_suite), "--resume", "-q")
    assert code == 2, text
    assert named in text and "--resume" in text and "Traceback" not in text, text
    assert _snapshot(failed_suite) == before  # the tables are not rewritten from a subset


def test_a_resumed_suite_with_nothing_to_fly_says_why_it_fails(root: Path, failed_suite: Path) -> None:
    gate = str(root / "fixtures" / "scenarios" / "impossible_gate.yaml")
    code, text = _run("suite", _hover(root), gate, "--controllers", "px4_pid", "--duration", "0.5",
                      "--out", str(failed_suite), "--resume", "-q")  # fmt: skip
    assert code == 1, text
    assert "0 runs flown" in text
    assert "1 of 2 runs did not pass" in text and "impossible_gate__px4_pid__px4_like__seed0" in text, text
    assert "mae_m" in text and "limit 1e-09" in text, text


def test_the_report_names_the_failed_gate_its_value_and_limit(failed_suite: Path) -> None:
    rec = next(r for r in map(json.loads, (failed_suite / "results.jsonl").read_text().splitlines())
               if r["scenario"] == "impossible_gate")  # fmt: skip
    mae = rec["mae_m"]
    lines = (failed_suite / "report.md").read_text().splitlines()
    head = lines.index("## Runs that did not pass")
    table = [line for line in lines[head:] if line.startswith("| impossible_gate")]
    assert len(table) == 1 and "| mae_m |" in table[0] and "| 1e-09 |" in table[0] and f"{mae:.4g}" in table[0]


def test_view_to_a_bad_url_leaves_no_empty_out(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    code, text = _run("run", _hover(root), "--duration", "0.2", "--out", str(out), "--view", "notaurl", "-q")
    assert code == 2 and "--view notaurl" in _one_error_line(text), text
    assert not out.exists()


def test_an_unreachable_viewer_is_found_before_the_flight(root: Path, tmp_path: Path) -> None:
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "o"
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    code, text = _run("run", _hover(root), "--duration", "0.2", "--out", str(out), "--view", url, "-q")
    assert code == 2 and f"--view {url}" in _one_error_line(text), text
    assert not out.exists()
