"""`sampi suite`, `sampi gate` and `sampi compare` end to end, on short px4_pid flights (the point
is the machinery: warm workers, results.jsonl, resume, tables, the gate's verdicts)."""

from __future__ import annotations

import csv
import json
import os
import re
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


def _run(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.output


def _records(out: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def suite_dir(root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One suite: a hover that passes, a fall (crash expected), an impossible gate; 2 seeds."""
    out = tmp_path_factory.mktemp("suite") / "s"
    fx = root / "fixtures" / "scenarios"
    code, text = _run("suite", str(root / "scenarios" / "hover.yaml"), str(fx / "falls.yaml"),
                      str(fx / "impossible_gate.yaml"), "--controllers", "px4_pid", "--seeds", "2", "--duration", "1",
                      "--jobs", "2", "--out", str(out), "--junit", str(out.parent / "junit.xml"))  # fmt: skip
    assert code == 1, text  # the impossible gate fails, the suite goes on
    assert "6 runs flown" in text and "[6/6]" in text, text  # plain progress lines off a terminal
    for r in _records(out):  # each run's line has its MAE and its wall time
        line = f"{r['verdict']} {r['run_id']}: MAE {r['mae_m']:.4f} m, {r['timing']['wall_s']:.1f} s"  # type: ignore[index]
        assert line in text, (line, text)
    return out


def test_the_suites_junit_has_one_case_a_run(suite_dir: Path) -> None:
    import xml.etree.ElementTree as ET

    suite = ET.parse(suite_dir.parent / "junit.xml").getroot().find("testsuite")
    assert suite is not None
    cases = {c.get("name"): c for c in suite.iter("testcase")}
    recs = {r["run_id"]: r for r in _records(suite_dir)}
    assert set(cases) == set(recs) and suite.get("tests") == "6"
    failed = {k for k, c in cases.items() if c.find("failure") is not None}
    assert failed == {k for k, r in recs.items() if not r["passed"]} and suite.get("failures") == str(len(failed))
    assert all(r["gate_set"] == "default" for r in recs.values())  # px4_pid: hover.yaml's default set


def test_the_suite_writes_every_run_and_the_tables(suite_dir: Path) -> None:
    recs = _records(suite_dir)
    assert len(recs) == 6 and len({r["run_id"] for r in recs}) == 6
    by = {(r["scenario"], r["seed"]): r for r in recs}
    assert by[("hover", 1)]["verdict"] == "PASS" and by[("hover", 2)]["seed"] == 2
    assert by[("falls", 0)]["crashed"] is True and by[("falls", 0)]["exit_status"] == "ground"
    assert by[("impossible_gate", 0)]["verdict"] == "FAIL"
    for r in recs:
        d = suite_dir / str(r["run_dir"])
        assert {"summary.json", "trajectory.csv", "step_ms.npy"} <= {p.name for p in d.iterdir()}
        assert json.loads((d / "summary.json").read_text())["run_id"] == r["run_id"]
    for name in ("table.md", "table.csv", "report.md", "report.html", "suite.json", "figures/xy_paths.png",
                 "figures/step_time.png", "figures/mae_distribution.png"):  # fmt: skip
        assert (suite_dir / name).stat().st_size > 0, name
    table = (suite_dir / "table.md").read_text()
    assert "## nominal" in table and "## force" in table and "crash 2/2" in table
    assert "| Hover | px4_pid | 2 / 2 | 34.2-100 % | - | - | - | 0 |" in table  # falls.yaml: Wilson of 2 in 2
    with (suite_dir / "table.csv").open() as f:
        rows = list(csv.DictReader(f))
    hover = next(r for r in rows if r["column"] == "hover")
    maes = [float(r["mae_m"]) for r in recs if r["scenario"] == "hover"]
    assert abs(float(hover["mae_mean_m"]) - sum(maes) / 2) < 1e-9 and hover["runs"] == "2"
    report = (suite_dir / "report.md").read_text()
    assert "impossible_gate__px4_pid__px4_like__seed0" in report  # listed among the runs that did not pass
    assert "figures/xy_paths.png" in report and "<img" in (suite_dir / "report.html").read_text()


def test_workers_are_reused_and_stay_small(suite_dir: Path) -> None:
    recs = _records(suite_dir)
    pids = {r["worker"]["pid"] for r in recs}
    assert len(pids) <= 2  # --jobs 2: two warm processes flew all six runs
    assert max(r["worker"]["runs"] for r in recs) >= 2
    assert max(r["worker"]["peak_rss_mib"] for r in recs) < 1024


def _suite_with_runs_done(root: Path, out: Path, runs: int) -> subprocess.Popen[bytes]:
    """An 8-run hover suite in its own session, once `runs` of its runs are in results.jsonl."""
    cmd = [sys.executable, "-m", "cli", "suite", str(root / "scenarios" / "hover.yaml"), "--seed-list",
           "1,2,3,4,5,6,7,8", "--duration", "1.5", "--jobs", "1", "--out", str(out), "-q"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=root, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "results.jsonl").is_file() and (out / "results.jsonl").read_text().count("\n") >= runs:
            break
        time.sleep(0.05)
    if proc.poll() is not None:
        raise AssertionError("the suite finished before it could be stopped")
    return proc


def test_a_killed_suite_keeps_its_runs_and_resume_skips_them(root: Path, tmp_path: Path) -> None:
    out = tmp_path / "k"
    proc = _suite_with_runs_done(root, out, 2)
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its forkserver and workers (this test's processes)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    kept = [r["run_id"] for r in _records(out)]
    assert 2 <= len(kept) < 8
    code, text = _run("suite", str(root / "scenarios" / "hover.yaml"), "--seed-list", "1,2,3,4,5,6,7,8", "--duration",
                      "1.5", "--jobs", "2", "--out", str(out), "--resume")  # fmt: skip
    assert code == 0, text
    assert f"{len(kept)} of 8 runs were already finished" in text
    lines = (out / "results.jsonl").read_text().splitlines()
    ids = [json.loads(line)["run_id"] for line in lines if line.startswith("{") and line.endswith("}")]
    assert ids[: len(kept)] == kept and len(ids) == 8 and len(set(ids)) == 8  # none flown twice


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_suite_exits_with_its_code_and_keeps_its_runs(
    root: Path, tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    """Ctrl-C (to the driver) or SIGTERM: the finished runs stay, the tables are written, and the
    process exits with 130 or 143. (A hang at exit was seen once, with --jobs 2 and Warp
    controllers; this small suite does not reproduce it, so this test does not guard that fix.)"""
    out = tmp_path / "i"
    proc = _suite_with_runs_done(root, out, 1)
    try:
        proc.send_signal(sig)
        assert proc.wait(timeout=60) == code
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert 1 <= len(_records(out)) < 8 and (out / "table.md").is_file()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("args", "named"),
    [
        ([], "PATH"),
        (["{hover}", "--controllers", "px4_pid,warp_pid"], "--controllers"),
        (["{hover}", "--plants", "gazebo"], "--plants"),
        (["{hover}", "--sweep", "controller.gama=1"], "--sweep controller.gama"),
        (["{hover}", "--seed-list", "1,two"], "--seed-list"),
        (["{hover}", "--jobs", "0"], "--jobs"),
        (["{hover}", "--executor", "ray", "--ray-address", "127.0.0.1:{port}"], "--ray-address"),
        (["{hover}", "--out", "{nonempty}"], "--out"),
    ],
)
def test_bad_input_exits_2_naming_the_argument(root: Path, tmp_path: Path, args: list[str], named: str) -> None:
    nonempty = tmp_path / "full"
    nonempty.mkdir()
    (nonempty / "keep.txt").write_text("x")
    fmt = {"hover": str(root / "scenarios" / "hover.yaml"), "port": str(_free_port()), "nonempty": str(nonempty)}
    out = tmp_path / "never"
    argv = ["suite", *(a.format(**fmt) for a in args)]
    if "--out" not in args:
        argv += ["--out", str(out)]
    code, text = _run(*argv)
    assert code == 2, text
    assert named in text and "Traceback" not in text, text
    assert not out.exists()  # nothing written
    assert [p.name for p in nonempty.iterdir()] == ["keep.txt"]


def test_a_run_that_raises_is_recorded_and_the_worker_goes_on(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import harness.flight
    from harness.suite.matrix import expand
    from harness.suite.worker import Job, run_job

    spec = expand([root / "scenarios" / "hover.yaml"], duration_s=0.1)[0]
    job = Job(spec.run_id, spec.loaded, spec.meta())

    def boom(*a: object, **k: object) -> None:
        raise RuntimeError("no such part")

    monkeypatch.setattr(harness.flight, "build", boom)
    rec, files = run_job(job)
    assert rec["status"] == "error" and "no such part" in rec["error"] and rec["passed"] is False and files == {}
    monkeypatch.undo()
    rec, files = run_job(job)
    assert rec["status"] == "ok" and "trajectory.csv" in files


def test_the_gate_fails_on_a_regression_only(root: Path, tmp_path: Path) -> None:
    base = tmp_path / "ci.json"
    scn = os.path.relpath(root / "scenarios" / "hover.yaml", tmp_path)
    base.write_text(json.dumps({"runs": [{"id": "hover", "scenario": scn, "controller": "px4_pid", "seed": 1,
                                          "duration_s": 1.0}]}))  # fmt: skip
    code, text = _run("gate", "--baseline", str(base), "--update-baseline", "--out", str(tmp_path / "g0"))
    assert code == 0 and "updated" in text and "hover.mae_m: None ->" in text, text
    numbers = json.loads(base.read_text())["runs"][0]["metrics"]
    assert numbers["mae_m"] > 0 and numbers["crashed"] is False
    code, text = _run("gate", "--baseline", str(base), "--out", str(tmp_path / "g1"), "--junit", str(tmp_path / "j"))
    assert code == 0 and "gate: PASS" in text, text
    assert 'failures="0"' in (tmp_path / "j").read_text() and (tmp_path / "g1" / "gate.md").is_file()

    data = json.loads(base.read_text())
    data["runs"][0]["metrics"]["mae_m"] = numbers["mae_m"] / 10  # today's flight is now 10x worse than the baseline
    data["runs"][0]["metrics"]["rmse_m"] = numbers["rmse_m"] * 10  # ... and 10x better on RMSE
    data["tolerances"] = {"mae_m": {"abs": 0.0, "rel": 0.05}}
    base.write_text(json.dumps(data))
    code, text = _run("gate", "--baseline", str(base), "--out", str(tmp_path / "g2"), "--junit", str(tmp_path / "j2"))
    assert code == 1 and "REGRESSION" in text, text
    xml = (tmp_path / "j2").read_text()
    assert 'failures="1"' in xml and 'name="mae_m"' in xml
    rows = [line for line in (tmp_path / "g2" / "gate.md").read_text().splitlines() if line.startswith("| hover")]
    assert any("rmse_m" in r and "improved" in r for r in rows)


def test_the_ci_baseline_names_scenarios_that_load(root: Path) -> None:
    from harness.suite.gate import gate_specs, load_baseline

    path = root / "fixtures" / "baselines" / "ci.json"
    specs = gate_specs(load_baseline(path), path)
    assert len(specs) >= 5 and all(s.loaded.scenario.duration_s <= 6 for s in specs)
    assert all(getattr(s.loaded.scenario.controller, "nmpc_guidance", None) is None
               or s.loaded.scenario.controller.nmpc_guidance.mode == "simtime" for s in specs)  # fmt: skip


def test_compare_runs_and_suites(suite_dir: Path, tmp_path: Path) -> None:
    runs = suite_dir / "runs"
    good, bad = runs / "hover__px4_pid__px4_like__seed1", runs / "impossible_gate__px4_pid__px4_like__seed0"
    code, text = _run("compare", str(good), str(good), "--out", str(tmp_path / "c0"))
    assert code == 0 and "not worse" in text, text
    assert (tmp_path / "c0" / "overlay_00.png").stat().st_size > 0 and (tmp_path / "c0" / "compare.md").is_file()
    falls = runs / "falls__px4_pid__px4_like__seed0"  # a crash and a larger error than the hover
    code, text = _run("compare", str(good), str(falls), "--out", str(tmp_path / "c1"))
    assert code == 1 and "WORSE" in text, text
    assert "warning: A flew hover and B flew falls: different scenarios" in " ".join(text.split()), text
    assert "warning" not in _run("compare", str(good), str(good), "--out", str(tmp_path / "c5"))[1]
    md = (tmp_path / "c1" / "compare.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| ") and "hover" in line]
    assert rows and all(len(re.findall(r"(?<!\\)\|", row)) == 7 for row in rows), md  # 6 columns: `|` escaped
    assert "**Warning**: A flew hover and B flew falls" in md
    code, text = _run("compare", str(falls), str(good), "--out", str(tmp_path / "c2"))
    assert code == 0, text
    code, text = _run("compare", str(suite_dir), str(suite_dir), "--out", str(tmp_path / "c3"))
    assert code == 0, text
    assert json.loads((tmp_path / "c3" / "compare.json").read_text())["worse"] is False
    code, text = _run("compare", str(suite_dir), str(bad), "--out", str(tmp_path / "c4"))
    assert code == 2 and "RUN_B" in text, text
