"""The preflight's record: the table rows (for the terminal), preflight.json (every check with its
measured numbers, the vehicle file, the parameters read, the autopilot, the limits) and
preflight.md (the same for a person)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from harness.preflight.checks import AUTOPILOT_NAMES, Check

COLUMNS = ("check", "result", "measured", "limit", "what to do")
WORD = {"pass": "pass", "warn": "WARN", "fail": "FAIL", "skip": "skip"}


def rows(checks: list[Check]) -> list[list[str]]:
    """One row per check: what to do only where it did not pass."""
    return [[c.name, WORD[c.status], c.value, c.limit, c.action if c.status in ("warn", "fail") else "-"]
            for c in checks]  # fmt: skip


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def write_json(path: Path, record: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_finite(record), indent=2, default=str) + "\n")


def markdown(record: dict[str, Any]) -> str:
    checks = record["checks"]
    verdict = record["verdict"]
    ap = record["autopilot"]
    lines = [
        f"# Preflight: {verdict}", "",
        f"{record['started_utc']}, {record['duration_s']:.1f} s, `{record['connect']}`, "
        f"scenario `{record['scenario'] or '-'}`, vehicle `{record['vehicle'].get('name')}`, "
        f"device {record['device']}.",
        "",
    ]  # fmt: skip
    if record.get("forced"):
        lines += [f"**Forced** (`--force-preflight`) past the failed checks: {', '.join(record['failed'])}.", ""]
    elif record["failed"]:
        lines += [f"Failed: {', '.join(record['failed'])}.", ""]
    if record["warned"]:
        lines += [f"Warnings: {', '.join(record['warned'])}.", ""]
    lines += ["| check | result | measured | limit | what to do |", "|---|---|---|---|---|"]
    for c in checks:
        todo = c["action"] if c["status"] in ("warn", "fail") else "-"
        cells = [c["name"], WORD[c["status"]], c["value"], c["limit"], todo]
        lines.append("| " + " | ".join(str(x).replace("|", "\\|") for x in cells) + " |")
    lines += ["", "## Autopilot", "", "| field | value |", "|---|---|"]
    name = AUTOPILOT_NAMES.get(ap["autopilot"], str(ap["autopilot"]))
    for k, v in (("autopilot", name), ("version", ap.get("version")), ("system id", ap.get("system_id")),
                 ("mode", ap.get("mode")), ("armed", ap.get("armed")),
                 ("parameters decoded", "bytewise (PX4)" if ap.get("params_bytewise") else "C cast")):  # fmt: skip
        lines.append(f"| {k} | {'-' if v is None else v} |")
    lines += ["", "## Parameters read", "", "| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(record["params"].items())]
    lines += ["", "## Vehicle file", "", "| field | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in record["vehicle"].items()]
    lines += ["", "## Limits", "", "| limit | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in record["limits"].items()]
    return "\n".join(lines) + "\n"


def write_markdown(path: Path, record: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(markdown(record))
