"""`sampi bench flight` accounts for a whole flight (no timing is asserted: only that the parts
add up to what was flown and every part was called)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

pytest.importorskip("warp")
pytest.importorskip("casadi")

from cli import app
from harness.bench import bench_flight


def test_the_parts_of_a_flight_add_up(root: Path) -> None:
    r = bench_flight(root / "scenarios" / "star_composite_sa_mppi.yaml", duration_s=0.3)
    assert r.exit_status == "completed" and r.simulated_s == pytest.approx(0.3)
    assert r.calls["update"] == 30 and r.calls["plant"] == 300 and r.calls["disturbances"] == 300
    assert r.calls["guidance"] > 0 and r.calls["ref_windows"] >= 30
    assert sum(r.parts_s.values()) == pytest.approx(r.wall_s, rel=1e-9)
    assert all(v >= 0 for k, v in r.parts_s.items() if k != "runner_and_logging")
    assert r.real_time_factor == pytest.approx(r.simulated_s / r.wall_s)
    assert r.deadlines["ticks"] == 30 and r.deadlines["realtime"] is False
    assert r.fly_cpu_s > 0 and r.blas_threads == "1"  # tests/conftest.py sets one BLAS thread, as cli.py


def test_bench_guidance_times_the_compiled_and_the_interpreted_functions() -> None:
    from harness.bench import bench_guidance

    (compiled,) = bench_guidance(("gn",), solves=10, warmup=2)
    (interpreted,) = bench_guidance(("gn",), solves=10, warmup=2, compiled=False)
    assert compiled.failures == interpreted.failures == 0
    assert compiled.functions in ("c", "interpreted (no C compiler (set CC, or install cc))")
    assert interpreted.functions == "interpreted (compiled: false)"


def test_the_command_writes_its_json(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "flight.json"
    res = CliRunner().invoke(
        app, ["bench", "flight", str(root / "scenarios" / "hover.yaml"), "--duration", "0.2", "--json", str(out)]
    )
    assert res.exit_code == 0, res.output
    payload = json.loads(out.read_text())
    assert payload["result"]["controller"] == "px4_pid" and "load" in payload
    bad = CliRunner().invoke(app, ["bench", "flight", str(tmp_path / "missing.yaml")])
    assert bad.exit_code == 2
