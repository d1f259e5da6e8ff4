"""End to end: `sampi run` and `sampi validate` on short scenarios, in process."""

from __future__ import annotations

import csv
import json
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
