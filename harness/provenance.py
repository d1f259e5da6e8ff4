"""What made a run: versions, the git commit (from a checkout), the command line, the machine."""

from __future__ import annotations

import datetime as dt
import importlib.metadata as md
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from harness import __version__

PACKAGES = ("numpy", "warp-lang", "casadi", "rerun-sdk", "pydantic", "rotorpy", "jsbsim", "mavsdk", "pymavlink")


def git_commit() -> str | None:
    """The commit of the checkout the code runs from (None for an installed wheel)."""
    here = Path(__file__).resolve().parent.parent
    if not (here / ".git").exists():
        return None
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=5, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out + ("-dirty" if dirty else "")


def versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version(), "sampi": __version__}
    for name in PACKAGES:
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out


def machine() -> dict[str, Any]:
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {
        "host": platform.node(),
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpus": os.cpu_count(),
        "load_1_5_15": [round(v, 2) for v in load],
    }


def provenance(argv: list[str] | None = None, overrides: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    return {
        "sampi_version": __version__,
        "git_commit": git_commit(),
        "utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": list(sys.argv if argv is None else argv),
        "overrides": overrides or [],
        "versions": versions(),
        "machine": machine(),
    }
