"""End to end: `sampi run` and `sampi validate` on short scenarios, in process."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

from typer.testing import CliRunner

from cli import app
from harness.record import CSV_COLUMNS

runner = CliRunner()


def _run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def test_short_hover_passes_and_writes_every_artefact(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "hover"
    code, text = _run("run", str(root / "scenarios" / "hover.yaml"), "--out", str(out), "--duration", "2", "-q")
    assert code == 0, text
    for name in ("summary.json", "trajectory.csv", "run.rrd", "report.md", "report.html", "xy.png", "altitude.png",
                 "error.png", "motors.png"):  # fmt: skip
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    for key in ("scenario", "controller", "plant", "seed", "duration_s", "mae_m", "rmse_m", "max_error_m", "crashed",
                "exit_status", "step_ms", "gates", "passed"):  # fmt: skip
        assert key in s, key
    assert s["passed"] is True and s["crashed"] is False and s["duration_s"] == 2.0
    assert set(s["step_ms"]) == {"median", "p99", "max"}
    assert all({"name", "value", "limit", "passed"} <= set(g) for g in s["gates"])
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 1 + 200
    report = (out / "report.md").read_text()
    assert "PASS" in report and "![xy](xy.png)" in report


def test_rrd_reads_back(root: Path, tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    out = tmp_path / "rrd"
    code, text = _run("run", str(root / "scenarios" / "hover.yaml"), "--out", str(out), "--duration", "1", "-q")
    assert code == 0, text
    chunks = RrdReader(out / "run.rrd").stream().to_chunks()
    paths = {str(c.entity_path) for c in chunks}
    assert {"/world/reference", "/world/flown", "/world/vehicle", "/plots/error_m", "/plots/motors/m1_n"} <= paths
    rows = sum(c.num_rows for c in chunks if str(c.entity_path) == "/plots/error_m")
    assert rows == 100


def test_short_circle_flies(root: Path, tmp_path: Path) -> None:
    code, text = _run(
        "run", str(root / "scenarios" / "circle_wind.yaml"), "--out", str(tmp_path / "c"), "--duration", "4", "-q"
    )
    assert code in (0, 1), text  # the scenario's gates are for the whole 12 s flight
    s = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert s["completed"] and s["mae_m"] < 0.2 and s["controller"] == "px4_pid"  # 0.155 m measured over 4 s


def test_impossible_gate_exits_1(root: Path, tmp_path: Path) -> None:
    code, text = _run(
        "run", str(root / "fixtures" / "scenarios" / "impossible_gate.yaml"), "--out", str(tmp_path / "i"), "-q"
    )
    assert code == 1, text
    s = json.loads((tmp_path / "i" / "summary.json").read_text())
    assert s["passed"] is False and s["gates"][0]["passed"] is False


def test_expected_crash_passes_and_reports_the_reason(root: Path, tmp_path: Path) -> None:
    code, text = _run("run", str(root / "fixtures" / "scenarios" / "falls.yaml"), "--out", str(tmp_path / "f"), "-q")
    assert code == 0, text
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert s["crashed"] is True and s["exit_status"] == "ground" and "hit the ground" in s["exit_message"]


def test_invalid_input_exits_2_without_traceback_or_output(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "never"
    bad = root / "fixtures" / "scenarios" / "bad" / "bad_disturbance.yaml"
    code, text = _run("run", str(bad), "--out", str(out))
    assert code == 2
    assert "bad_disturbance.yaml:9: disturbances[1].outlet_speed_mps" in text
    assert "Traceback" not in text
    assert not out.exists()
    code, text = _run("run", str(root / "scenarios" / "hover.yaml"), "--out", str(out), "--device", "tpu")
    assert code == 2 and "--device" in text and not out.exists()


def test_validate(root: Path) -> None:
    code, text = _run("validate", *[str(p) for p in sorted((root / "scenarios").glob("*.yaml"))])
    assert code == 0, text
    assert "ok" in text
    code, text = _run(
        "validate", str(root / "scenarios" / "hover.yaml"), str(root / "fixtures/scenarios/bad/syntax.yaml")
    )
    assert code == 2
    assert "ok" in text and "syntax.yaml:4: YAML syntax error" in text


def test_the_flying_controllers_gates_judge_and_junit_has_a_case_a_gate(tmp_path: Path) -> None:
    """The file flies mppi; --controller px4_pid takes px4_pid's set (summary.json names it), and
    --junit writes one case a gate and one for the flight; the default set would have failed."""
    scn = tmp_path / "sets.yaml"
    scn.write_text("name: sets\nduration_s: 1.0\ntrajectory: {type: hover}\ncontroller: {type: mppi}\n"
                   "disturbances:\n  - {type: actuator_noise, std_n: 0.05}\n"
                   "gates:\n  default: {mae_m_max: 1.0e-6}\n  px4_pid: {mae_m_max: 0.05}\n")  # fmt: skip
    code, text = _run("run", str(scn), "--controller", "px4_pid", "--out", str(tmp_path / "r"), "--junit",
                      str(tmp_path / "j" / "run.xml"), "-q")  # fmt: skip
    assert code == 0, text
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["gate_set"] == "px4_pid" and s["gates"][0]["limit"] == 0.05 and "(gates: px4_pid)" in text
    suite = ET.parse(tmp_path / "j" / "run.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "0" and suite.get("errors") == "0"
    assert [c.get("name") for c in suite.iter("testcase")] == ["mae_m", "crash", "flight"]

    scn.write_text(scn.read_text().replace("px4_pid: {mae_m_max: 0.05}", "px4_pid: {mae_m_max: 1.0e-6}"))
    code, text = _run("run", str(scn), "--controller", "px4_pid", "--out", str(tmp_path / "r2"), "--junit",
                      str(tmp_path / "run2.xml"), "-q")  # fmt: skip
    assert code == 1, text
    suite = ET.parse(tmp_path / "run2.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "1"
    failure = next(c for c in suite.iter("testcase") if c.get("name") == "mae_m").find("failure")
    assert failure is not None and "gate set px4_pid" in str(failure.get("message"))


def test_a_junit_path_that_is_a_folder_is_bad_input_before_flying(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "never"
    code, text = _run("run", str(root / "scenarios" / "hover.yaml"), "--out", str(out), "--junit", str(tmp_path))
    assert code == 2 and f"--junit {tmp_path}: is a folder" in text and not out.exists()


def test_list_reads_the_registries_and_schema_is_json(tmp_path: Path) -> None:
    from controller.registry import CONTROLLERS
    from harness.trajectories import TRAJECTORIES

    code, text = _run("list", "controllers")
    assert code == 0 and all(name in text for name in CONTROLLERS.names()), text
    assert "SA-MPPI" in text and "the warp extra" in text
    code, text = _run("list")
    assert code == 0 and all(name in text for name in TRAJECTORIES.names()) and "disturbances" in text
    code, text = _run("list", "robots")
    assert code == 2 and "ROLE: must be one of controllers, plants, trajectories, disturbances" in text
    code, text = _run("schema")
    assert code == 0 and json.loads(text)["title"] == "sampi scenario"
    code, text = _run("schema", "--out", str(tmp_path / "s" / "scenario.schema.json"))
    assert code == 0 and json.loads((tmp_path / "s" / "scenario.schema.json").read_text())["type"] == "object"
