"""The plug-in template (templates/sampi_plugin) as another package: its entry points, read
from its own pyproject.toml, installed as a dist-info on the path; `sampi list` shows its types
and `sampi run` flies a scenario with its controller and its disturbance."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

TEMPLATE = Path(__file__).resolve().parents[2] / "templates" / "sampi_plugin"


def install(site: Path) -> None:
    """What `pip install` of the template leaves: the module and its dist-info with entry_points.txt."""
    shutil.copy(TEMPLATE / "sampi_altitude_hold.py", site)
    project = tomllib.loads((TEMPLATE / "pyproject.toml").read_text())["project"]
    info = site / "sampi_altitude_hold-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: 0.1.0\n")
    groups = project["entry-points"].items()
    (info / "entry_points.txt").write_text(
        "".join(f"[{g}]\n" + "".join(f"{k} = {v}\n" for k, v in eps.items()) for g, eps in groups)
    )


def sampi(root: Path, site: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(site)])}
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=root, env=env, capture_output=True, text=True,
                          timeout=300)  # fmt: skip


def test_the_template_plugs_in_and_flies(root: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    install(site)
    listed = sampi(root, site, "list", "controllers")
    assert listed.returncode == 0, listed.stderr
    assert "altitude_hold" in listed.stdout and "sampi_altitude_hold:CONTROLLER" in listed.stdout
    scn = tmp_path / "plugged.yaml"
    scn.write_text("name: plugged\nduration_s: 2.0\ntrajectory: {type: hover, altitude_m: 1.0}\n"
                   "disturbances:\n  - {type: side_push, force_n: 0.1, on_s: [[0.5, 1.0]]}\n"
                   "controller: {type: altitude_hold, z_p: 6.0}\n"
                   "gates:\n  default: {mae_m_max: 1.0e-6}\n  altitude_hold: {mae_m_max: 0.1}\n")  # fmt: skip
    ran = sampi(root, site, "run", str(scn), "--out", str(tmp_path / "run"), "-q")
    assert ran.returncode == 0, ran.stdout + ran.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["controller"] == "altitude_hold" and s["gate_set"] == "altitude_hold" and s["exit_status"] == "completed"
    assert 0 < s["mae_m"] < 0.1  # it flew, and the push moved it


def test_a_broken_plugin_is_one_warning_and_the_rest_flies(root: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    info = site / "broken_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[sampi.controllers]\nbroken = no_such_module_here:CONTROLLER\n")
    ran = sampi(root, site, "run", str(root / "scenarios" / "hover.yaml"), "--duration", "0.5", "--out",
                str(tmp_path / "run"), "-q")  # fmt: skip
    assert ran.returncode == 0, ran.stdout + ran.stderr
    warned = [line for line in ran.stderr.splitlines() if "broken" in line]
    assert warned == ["warning: sampi.controllers entry point 'broken' (no_such_module_here:CONTROLLER) not loaded: "
                      "ModuleNotFoundError: No module named 'no_such_module_here'"], ran.stderr  # fmt: skip
