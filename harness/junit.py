"""JUnit XML, the one writer for every command that takes `--junit FILE`: `sampi run` (one case a
gate, and the flight), `sampi suite` (one case a run), `sampi preflight` (one case a check) and
`sampi gate` (one case a metric of a run). CI systems (GitLab, Jenkins, GitHub's test reporters)
read it."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Case:
    """One testcase: a pass unless it has a `failure` (judged and not met), an `error` (it did not
    run as asked: it raised) or a `skipped` reason (not judged)."""

    classname: str
    name: str
    time_s: float = 0.0
    failure: str = ""  # the failure's one-line message
    error: str = ""
    skipped: str = ""
    text: str = ""  # the detail under the failure or error
    output: str = ""  # system-out: what was measured


def junit_xml(suite: str, cases: list[Case], time_s: float) -> bytes:
    """One <testsuites> holding one <testsuite> of `cases`."""
    root = ET.Element("testsuites")
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(cases)),
                       failures=str(sum(bool(c.failure) for c in cases)),
                       errors=str(sum(bool(c.error) and not c.failure for c in cases)),
                       skipped=str(sum(bool(c.skipped) and not (c.failure or c.error) for c in cases)),
                       time=f"{time_s:.3f}")  # fmt: skip
    for c in cases:
        el = ET.SubElement(ts, "testcase", classname=c.classname, name=c.name, time=f"{c.time_s:.3f}")
        if c.failure:
            ET.SubElement(el, "failure", message=c.failure).text = c.text or c.failure
        elif c.error:
            ET.SubElement(el, "error", message=c.error).text = c.text or c.error
        elif c.skipped:
            ET.SubElement(el, "skipped", message=c.skipped)
        if c.output:
            ET.SubElement(el, "system-out").text = c.output
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def write_junit(path: Path, suite: str, cases: list[Case], time_s: float) -> str:
    """Write the XML to `path` (its folder made); "" or what went wrong (a warning: the command's
    own records are already written)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(junit_xml(suite, cases, time_s))
    except OSError as e:
        return f"--junit {path}: {e.strerror or e}"
    return ""


def check_junit_path(path: Path | None) -> str:
    """"" when `path` can be written (checked before anything flies), else the input error."""
    if path is None:
        return ""
    if path.is_dir():
        return f"--junit {path}: is a folder; give a file name (e.g. {path / 'junit.xml'})"
    parent = next((p for p in path.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        return f"--junit {path}: {parent} is not a folder"
    return ""


# --- the cases of each command, from its records (plain dicts: summary.json, results.jsonl, preflight.json)


def run_cases(summary: dict[str, Any]) -> list[Case]:
    """`sampi run`: one case a gate of the verdict, then `flight` (a failure when the flight did
    not complete as asked: diverged, interrupted, the controller raised)."""
    cls = f"run.{summary.get('scenario')}.{summary.get('controller')}"
    cases = []
    for g in summary.get("gates", []):
        measured = f"{g.get('name')} = {g.get('value')} (limit {g.get('limit')}; gate set {summary.get('gate_set')})"
        note = f": {g['note']}" if g.get("note") else ""
        cases.append(Case(cls, str(g.get("name")), failure="" if g.get("passed") else measured + note,
                          output=measured))  # fmt: skip
    done = bool(summary.get("completed", True))
    cases.append(Case(cls, "flight", error="" if done else str(summary.get("exit_message")),
                      output=str(summary.get("exit_message"))))  # fmt: skip
    return cases


def suite_cases(records: list[dict[str, Any]]) -> list[Case]:
    """`sampi suite`: one case a run (classname suite.<scenario>, name the run id): a failure when
    it did not pass (the gates it failed, or how it ended), an error when it raised."""
    cases = []
    for r in records:
        cls = f"suite.{r.get('scenario')}"
        t = float((r.get("timing") or {}).get("wall_s", 0.0))
        out = f"{r.get('verdict')}: {r.get('exit_message')}; MAE {r.get('mae_m')} m, gate set {r.get('gate_set')}"
        if r.get("status") != "ok":
            cases.append(Case(cls, str(r.get("run_id")), t, error=str(r.get("error") or r.get("exit_message"))))
        elif not r.get("passed"):
            cases.append(Case(cls, str(r.get("run_id")), t, failure=out, output=out))
        else:
            cases.append(Case(cls, str(r.get("run_id")), t, output=out))
    return cases


def preflight_cases(checks: list[dict[str, Any]]) -> list[Case]:
    """`sampi preflight`: one case a check: fail a failure, skip skipped, warn a pass (said in its output)."""
    cases = []
    for c in checks:
        measured = f"{c.get('status')}: {c.get('value')} (limit {c.get('limit')})"
        status = c.get("status")
        failure = f"{c.get('value')} (limit {c.get('limit')}); {c.get('action')}" if status == "fail" else ""
        skipped = str(c.get("value")) if status == "skip" else ""
        cases.append(Case("preflight", str(c.get("name")), failure=failure, skipped=skipped, output=measured))
    return cases
