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
        (["early_output=on", "mapped_output=off"], "early_output needs mapped_output"),
    ],
)
def test_a_bad_launch_choice_is_an_input_error(items: list[str], message: str) -> None:
    args = [a for item in items for a in ("--launch", item)]
    res = CliRunner().invoke(app, ["bench", "controllers", "--steps", "10", *args])
    assert res.exit_code == 2
    assert message in res.output and "Traceback" not in res.output


def test_paced_steps_wait_for_their_ticks_and_say_so(tmp_path: Path) -> None:
    """`--paced`: each step starts at its 10 ms tick of the wall clock (the 30 warm-up steps and
    the 20 timed ones take 0.49 s more than back to back), and the record says it was paced;
    without it the same steps run back to back and the record says not."""
    import time

    out = tmp_path / "ctl.json"
    args = ["bench", "controllers", "--controller", "px4_pid", "--steps", "20", "--no-peer", "--json", str(out)]
    t0 = time.monotonic()
    res = CliRunner().invoke(app, [*args, "--paced"])
    paced_s = time.monotonic() - t0
    assert res.exit_code == 0, res.output
    assert "paced at 10 ms" in res.output
    payload = json.loads(out.read_text())
    assert payload["command"].endswith("--paced") and payload["results"][0]["paced"] is True
    t0 = time.monotonic()
    res = CliRunner().invoke(app, args)
    plain_s = time.monotonic() - t0
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["results"][0]["paced"] is False and "paced" not in res.output
    assert paced_s - plain_s >= 0.4  # 49 ticks of 10 ms waited for (the steps themselves: microseconds)
