"""The rotorpy and jsbsim plants through `sampi run`: bad input exits 2 naming the file, field or
missing extra and writes nothing; a mismatched plant is named with every difference in
summary.json and the report."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from cli import app

runner = CliRunner()
BASE = {
    "name": "plant_cli", "duration_s": 1.0, "trajectory": {"type": "hover", "altitude_m": 1.0},
    "controller": {"type": "px4_pid"},
}  # fmt: skip


def _scenario(tmp_path: Path, plant: dict[str, object], **extra: object) -> Path:
    f = tmp_path / "scn.yaml"
    f.write_text(yaml.safe_dump({**BASE, "plant": plant, **extra}, sort_keys=False))
    return f


def _run_refused(scn: Path, tmp_path: Path) -> str:
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(scn), "--out", str(out), "-q"])
    assert result.exit_code == 2, result.output
    assert not out.exists()  # nothing written
    assert "Traceback" not in result.output
    return " ".join(result.output.split())


def test_an_unknown_plant_type_names_the_known_ones(tmp_path: Path) -> None:
    text = _run_refused(_scenario(tmp_path, {"type": "gazebo"}), tmp_path)
    assert "plant" in text and "'gazebo'" in text and "rotorpy" in text and "jsbsim" in text


def test_a_missing_aircraft_file_is_named_with_its_line(tmp_path: Path) -> None:
    text = _run_refused(_scenario(tmp_path, {"type": "jsbsim", "aircraft": "nowhere.xml"}), tmp_path)
    assert "scn.yaml:" in text and "plant.aircraft" in text and "nowhere.xml" in text


def test_a_missing_rotorpy_params_name_is_named_with_the_known_ones(tmp_path: Path) -> None:
    text = _run_refused(_scenario(tmp_path, {"type": "rotorpy", "params": "hummingbird"}), tmp_path)
    assert "plant.params" in text and "hummingbird" in text and "table1" in text


def test_a_malformed_aircraft_file_is_named(tmp_path: Path) -> None:
    pytest.importorskip("jsbsim")
    (tmp_path / "broken.xml").write_text("<fdm_config>\n<metrics>\n</fdm_config>\n")
    text = _run_refused(_scenario(tmp_path, {"type": "jsbsim", "aircraft": "broken.xml"}), tmp_path)
    assert "broken.xml:3" in text and "not well-formed XML" in text


def test_a_non_physical_rotorpy_parameter_is_named(tmp_path: Path) -> None:
    pytest.importorskip("rotorpy")
    (tmp_path / "neg.yaml").write_text("rotor_speed_max_radps: 2500.0\nk_flap: -3.0e-7\n")
    text = _run_refused(_scenario(tmp_path, {"type": "rotorpy", "params": "neg.yaml"}), tmp_path)
    assert "neg.yaml:2" in text and "k_flap" in text and "greater than or equal to 0" in text


def test_inverted_rotor_speed_limits_are_named(tmp_path: Path) -> None:
    pytest.importorskip("rotorpy")
    (tmp_path / "inv.yaml").write_text("rotor_speed_max_radps: 100.0\nrotor_speed_min_radps: 200.0\n")
    text = _run_refused(_scenario(tmp_path, {"type": "rotorpy", "params": "inv.yaml"}), tmp_path)
    assert "inv.yaml" in text and "rotor_speed_min_radps (200.0) must be below rotor_speed_max_radps" in text


def test_turbulence_on_a_plant_without_it_is_refused(tmp_path: Path) -> None:
    text = _run_refused(_scenario(tmp_path, {"type": "rotorpy", "turbulence": {"severity": "light"}}), tmp_path)
    assert "plant.turbulence" in text and "unknown field" in text


@pytest.mark.parametrize(("plant", "module", "extra"), [("jsbsim", "jsbsim", "sim"), ("rotorpy", "rotorpy", "rotorpy")])
def test_a_missing_extra_is_named(tmp_path: Path, root: Path, plant: str, module: str, extra: str) -> None:
    """In a process where the package cannot be imported (as on a machine without the extra)."""
    scn = _scenario(tmp_path, {"type": plant})
    out = tmp_path / "out"
    code = f"import sys; sys.modules[{module!r}] = None; sys.argv[0] = 'sampi'; from cli import app; app()"
    env = {**os.environ, "PYTHONPATH": str(root)}
    r = subprocess.run([sys.executable, "-c", code, "run", str(scn), "--out", str(out), "-q"], capture_output=True,
                       text=True, cwd=root, env=env, timeout=120)  # fmt: skip
    text = " ".join((r.stdout + r.stderr).split())
    assert r.returncode == 2, text
    assert f"plant {plant} needs {module}" in text and f"'{extra}' extra" in text
    assert not out.exists() and "Traceback" not in text


def test_a_mismatched_rotorpy_plant_is_named_in_the_summary_and_report(tmp_path: Path) -> None:
    pytest.importorskip("rotorpy")
    plant = {"type": "rotorpy", "mismatch": {"mass": 1.12, "motor_tau": 1.3}}
    scn = _scenario(tmp_path, plant, disturbances=[{"type": "dryden", "mean_wind_w_mps": [2.0, 0.0, 0.0],
                                                   "severity": "light"}])  # fmt: skip
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(scn), "--out", str(out), "-q"])
    assert result.exit_code in (0, 1), result.output
    s = json.loads((out / "summary.json").read_text())
    info = s["plant_info"]
    assert s["plant"] == "rotorpy" and info["type"] == "rotorpy" and info["params_file"].endswith("table1.yaml")
    assert set(info["model_differences"]) == {"mass_kg", "motor_tau_s"}
    assert info["rotorpy"]["k_eta"] > 0
    report = (out / "report.md").read_text()
    assert "rotorpy" in report and "mass_kg" in report and "motor_tau_s" in report
    assert "RotorPy params table1.yaml" in report
