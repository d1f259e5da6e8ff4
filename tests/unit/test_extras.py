"""An extra installs what its code imports: the serial MAVLink link (the Jetson's TELEM2) imports
`serial`, which the `vehicle` extra must bring (pyserial)."""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROVIDES = {"serial": "pyserial", "pymavlink": "pymavlink", "mavsdk": "mavsdk"}  # import name -> distribution


def test_the_vehicle_extra_brings_every_package_the_mavlink_link_imports() -> None:
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    vehicle = {re.split(r"[<>=!~\[ ]", req, maxsplit=1)[0].lower() for req in extras["vehicle"]}
    tree = ast.parse((ROOT / "harness" / "mavlink" / "link.py").read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {str(n.module).split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
    needed = {PROVIDES[m] for m in imported if m in PROVIDES}
    assert "pyserial" in needed and needed <= vehicle, (needed, vehicle)
