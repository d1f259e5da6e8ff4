"""Constraints end to end, through `python -m cli`: a constraint the scenario's reference itself
breaks is refused (exit 2, one line naming it, nothing flown); a flight records its violations in
summary.json (the same numbers as the true trajectory it wrote) and the gate violation_s_max
judges them; sa_mppi flies its hover above a floor it would otherwise sit 3 cm above, which a
flight with the barrier's weight at 0 does not."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HOVER_LOW = """name: hover_low
duration_s: 2.0
seed: 1
trajectory: {type: hover, altitude_m: 0.3}
disturbances:
  - {type: actuator_noise, std_n: 0.05}
  - {type: process_noise, force_std_n: 0.02, torque_std_nm: 2.0e-4}
"""


def _cli(root: Path, *args: str) -> tuple[int, str]:
    proc = subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True, cwd=root, timeout=300)
    return proc.returncode, proc.stdout + proc.stderr


@pytest.mark.parametrize(
    ("block", "field"),
    [("constraints: {floor_m: 0.3}", "constraints.floor_m"),
     ("constraints: {tube_m: 0.1, box_m: [[-3, -3, 0.35], [3, 3, 3]]}", "constraints.box_m")],
)  # fmt: skip
def test_a_constraint_the_reference_breaks_is_exit_2_naming_it(
    root: Path, tmp_path: Path, block: str, field: str
) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(HOVER_LOW + block + "\n")
    code, text = _cli(root, "validate", str(f))
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"error: {f}:8: {field}: "), text
    assert "Traceback" not in text
    out = tmp_path / "o"
    code, text = _cli(root, "run", str(f), "--out", str(out), "-q")
    assert code == 2 and f"{field}: " in text and not out.exists(), text


def test_a_flight_records_its_violations_and_the_gate_judges_them(root: Path, tmp_path: Path) -> None:
    """px4_pid (no cost to add a barrier to) hovers at 0.3 m over a floor 2 cm below, in a tube of
    5 cm: an unmodeled 0.5 N push down from t = 1 s takes it through both for a while; summary.json
    has what the true trajectory it wrote shows."""
    f = tmp_path / "s.yaml"
    f.write_text(HOVER_LOW + "  - {type: body_force, force_b_n: [0.0, 0.0, -0.5], start_s: 1.0}\n"
                 "constraints: {floor_m: 0.28, tube_m: 0.05}\ngates: {violation_s_max: 0.0}\n")  # fmt: skip
    out = tmp_path / "o"
    code, text = _cli(root, "run", str(f), "--out", str(out), "-q")
    assert code == 1 and "warning" not in text, text  # 0.3 m is margin_m above the floor: no warning
    s = json.loads((out / "summary.json").read_text())
    assert s["constraints"] == {"margin_m": 0.02, "floor_m": 0.28, "tube_m": 0.05}
    traj = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    p = np.stack([traj["x_m"], traj["y_m"], traj["z_m"]], axis=1)
    ref = np.stack([traj["x_ref_m"], traj["y_ref_m"], traj["z_ref_m"]], axis=1)
    depths = {"floor": np.maximum(0.28 - p[:, 2], 0.0), "tube": np.maximum(np.linalg.norm(p - ref, axis=1) - 0.05, 0)}
    assert set(s["violations"]) == set(depths)
    for name, depth in depths.items():
        got = s["violations"][name]
        assert got["time_s"] > 0.1 and got["time_s"] == pytest.approx(np.count_nonzero(depth > 0) * 0.01), name
        assert got["depth_max_m"] == pytest.approx(depth.max(), abs=2e-6)  # (the CSV's printed precision)
        assert got["depth_integral_m_s"] == pytest.approx(depth.sum() * 0.01, rel=1e-3)
    either = np.count_nonzero((depths["floor"] > 0) | (depths["tube"] > 0)) * 0.01
    assert s["violation_s"] == pytest.approx(either) and either < sum(v["time_s"] for v in s["violations"].values())
    gate = next(g for g in s["gates"] if g["name"] == "violation_s")
    assert gate["value"] == s["violation_s"] and gate["limit"] == 0.0 and not gate["passed"]
    assert s["verdict"] == "FAIL" and not s["crashed"]


Flight = tuple[dict[str, object], np.ndarray]


def _sa_mppi_over_a_floor(root: Path, tmp_path: Path, weights: tuple[float, ...]) -> list[Flight]:
    """One flight a barrier weight, all at once (simulated time: what they fly does not depend on
    the machine's load): (summary, z) each."""
    procs = []
    for weight in weights:
        f = tmp_path / f"w{weight:g}.yaml"
        f.write_text(HOVER_LOW + f"controller: {{type: sa_mppi, barrier_weight: {weight}}}\n"
                     "constraints: {floor_m: 0.27}\ngates: {violation_s_max: 0.0}\n")  # fmt: skip
        out = tmp_path / f"o{weight:g}"
        proc = subprocess.Popen([sys.executable, "-m", "cli", "run", str(f), "--out", str(out), "-q"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=root)  # fmt: skip
        procs.append((proc, out))
    texts = [proc.communicate(timeout=300)[0] for proc, _ in procs]  # all ended before any is judged
    flights: list[Flight] = []
    for (proc, out), text in zip(procs, texts, strict=True):
        assert proc.returncode == 0, text
        traj = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
        flights.append((json.loads((out / "summary.json").read_text()), traj["z_m"]))
    return flights


def test_sa_mppi_sees_the_floor(root: Path, tmp_path: Path) -> None:
    """The hover of the issue's example (0.3 m, a floor at 0.27 m, 2 s): recorded and judged;
    with the barrier the nested rollouts' spread (Sigma_w) reaches below its line, and the hover
    rises; with the weight at 0 it holds the reference."""
    (fenced, z), (blind, z_blind) = _sa_mppi_over_a_floor(root, tmp_path, (10.0, 0.0))
    for s in (fenced, blind):
        assert s["violations"] == {"floor": {"time_s": 0.0, "depth_max_m": 0.0, "depth_integral_m_s": 0.0}}
        assert [g["passed"] for g in s["gates"] if g["name"] == "violation_s"] == [True]  # type: ignore[attr-defined]
    assert z[100:].mean() > z_blind[100:].mean() + 0.005  # the last second
