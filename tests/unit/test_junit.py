"""The one JUnit writer: counts that agree with the cases, and each command's cases from its
records (a gate that failed is a failure, a flight that did not complete or a run that raised an
error, a preflight check skipped is skipped)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from harness.junit import Case, check_junit_path, junit_xml, preflight_cases, run_cases, suite_cases


def parse(xml: bytes) -> ET.Element:
    suite = ET.fromstring(xml).find("testsuite")
    assert suite is not None
    return suite


def kinds(suite: ET.Element) -> dict[str, str]:
    out = {}
    for c in suite.iter("testcase"):
        tag = next((t for t in ("failure", "error", "skipped") if c.find(t) is not None), "pass")
        out[str(c.get("name"))] = tag
    return out


def test_the_counts_agree_with_the_cases() -> None:
    cases = [Case("a", "ok"), Case("a", "bad", failure="too big"), Case("a", "raised", error="boom"),
             Case("a", "not judged", skipped="no scenario")]  # fmt: skip
    suite = parse(junit_xml("s", cases, 1.5))
    counts = tuple(suite.get(k) for k in ("tests", "failures", "errors", "skipped"))
    assert counts == ("4", "1", "1", "1")
    assert kinds(suite) == {"ok": "pass", "bad": "failure", "raised": "error", "not judged": "skipped"}


def test_a_run_is_a_case_a_gate_and_the_flight() -> None:
    gates = [{"name": "mae_m", "value": 0.2, "limit": 0.1, "passed": False, "note": ""},
             {"name": "crash", "value": "no crash", "limit": "must_not", "passed": True, "note": ""}]  # fmt: skip
    done = {"scenario": "hover", "controller": "px4_pid", "gate_set": "px4_pid", "gates": gates, "completed": True,
            "exit_message": "completed the scenario"}  # fmt: skip
    assert kinds(parse(junit_xml("r", run_cases(done), 0))) == {"mae_m": "failure", "crash": "pass", "flight": "pass"}
    diverged = {**done, "completed": False, "exit_message": "state became non-finite at t = 0.40 s"}
    suite = parse(junit_xml("r", run_cases(diverged), 0))
    assert kinds(suite)["flight"] == "error" and "non-finite" in ET.tostring(suite, encoding="unicode")


def test_a_suite_is_a_case_a_run_and_a_preflight_a_case_a_check() -> None:
    recs = [{"run_id": "a", "scenario": "s", "status": "ok", "passed": True},
            {"run_id": "b", "scenario": "s", "status": "ok", "passed": False, "verdict": "FAIL"},
            {"run_id": "c", "scenario": "s", "status": "error", "passed": False, "error": "ValueError: x"}]  # fmt: skip
    assert kinds(parse(junit_xml("s", suite_cases(recs), 0))) == {"a": "pass", "b": "failure", "c": "error"}
    checks = [{"name": n, "status": st, "value": "v", "limit": "l", "action": "do"}
              for n, st in (("battery", "fail"), ("mocap", "skip"), ("latency", "warn"), ("disk", "pass"))]  # fmt: skip
    got = kinds(parse(junit_xml("p", preflight_cases(checks), 0)))
    assert got == {"battery": "failure", "mocap": "skipped", "latency": "pass", "disk": "pass"}


def test_a_junit_path_is_checked_before_anything_runs(tmp_path: Path) -> None:
    assert check_junit_path(None) == "" and check_junit_path(tmp_path / "new" / "j.xml") == ""
    assert "is a folder" in check_junit_path(tmp_path)
    (tmp_path / "file").write_text("")
    assert "is not a folder" in check_junit_path(tmp_path / "file" / "j.xml")
