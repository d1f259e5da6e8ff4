"""`sampi bench controllers --launch`: a launch choice reaches the timed engines and is recorded
(no timing is asserted); a bad choice is an input error."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

pytest.importorskip("warp")

from cli import app


def test_a_launch_choice_is_flown_and_recorded(tmp_path: Path) -> None:
    out = tmp_path / "ctl.json"
    args = ["bench", "controllers", "--controller", "sa_mppi", "--controller", "px4_pid", "--steps", "10", "--no-peer"]
    res = CliRunner().invoke(app, [*args, "--launch", "fused_prepare=on", "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "launches fused_prepare=on" in res.output
    payload = json.loads(out.read_text())
    assert payload["command"].endswith("--launch fused_prepare=on")
    rows = {r["controller"]: r for r in payload["results"]}
    assert rows["sa_mppi"]["launches"]["fused_prepare"] is True and rows["sa_mppi"]["launches"]["fused_sampling"]
    assert rows["px4_pid"]["launches"] is None  # no Warp engine: nothing to choose


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["bogus=on"], "unknown 'bogus'"),
        (["fused_prepare=yes"], "must be on or off"),
        (["fused_prepare=on", "fused_sampling=off"], "fused_prepare needs fused_sampling"),
        (["early_output=on"], "early_output needs mapped_output"),
    ],
)
def test_a_bad_launch_choice_is_an_input_error(items: list[str], message: str) -> None:
    args = [a for item in items for a in ("--launch", item)]
    res = CliRunner().invoke(app, ["bench", "controllers", "--steps", "10", *args])
    assert res.exit_code == 2
    assert message in res.output and "Traceback" not in res.output
