"""What the batch flies together and what it refuses (harness.batch.batch_key / batch_problem),
without flying: shapes that differ split the batch; what the batch cannot fly as the single flight
does is a reason (the executor then flies it on the local executor)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from harness.batch import batch_key, batch_problem
from harness.scenario_io import LoadedScenario, load_scenario


def _loaded(tmp_path: Path, name: str, **over: Any) -> LoadedScenario:
    data: dict[str, Any] = {
        "name": name, "duration_s": 1.0, "seed": 1,
        "trajectory": {"type": "circle", "radius_m": 1.0, "period_s": 5.0, "altitude_m": 1.0, "ramp_s": 1.0},
        "controller": {"type": "sa_mppi"},
    }  # fmt: skip
    data.update(over)
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data))
    return load_scenario(p)


def test_seeds_and_gains_share_a_batch_shapes_do_not(tmp_path: Path) -> None:
    a = _loaded(tmp_path, "a")
    b = _loaded(tmp_path, "b", seed=7, controller={"type": "sa_mppi", "gamma": 0.5})
    assert batch_key(a) == batch_key(b)
    for name, ctrl in (
        ("k", {"type": "sa_mppi", "samples": 200}),
        ("n", {"type": "sa_mppi", "nmpc_guidance": {"nmpc": {"horizon_steps": 10, "horizon_s": 1.0}}}),
        ("g", {"type": "sa_mppi", "nmpc_guidance": {"nmpc": {"gn_iterations": 3}}}),
    ):
        assert batch_key(_loaded(tmp_path, name, controller=ctrl)) != batch_key(a), name
    off = {"type": "sa_mppi", "guidance": "off", "nmpc_guidance": {"nmpc": {"gn_iterations": 3}}}
    assert batch_key(_loaded(tmp_path, "off", controller=off)) == batch_key(
        _loaded(tmp_path, "off2", controller={"type": "sa_mppi", "guidance": "off"})
    )  # without guidance its NMPC's shape does not matter


def test_what_the_batch_cannot_fly_is_a_reason(tmp_path: Path) -> None:
    assert batch_problem(_loaded(tmp_path, "ok")) == ""
    assert batch_problem(_loaded(tmp_path, "ok_rig", rig="paper")) == ""
    cases = {
        "l1_mpc has no batched form": {"controller": {"type": "l1_mpc"}},
        "plant model has no batched form": {"plant": {"type": "model"}},
        "controller.horizon_s / horizon_steps": {"controller": {"type": "mppi", "horizon_s": 1.0,
                                                                "horizon_steps": 15}},
        "nmpc_guidance.nmpc's step": {"controller": {
            "type": "sa_mppi", "nmpc_guidance": {"nmpc": {"horizon_s": 1.0, "horizon_steps": 15}}}},
        "realtime guidance": {"controller": {"type": "sa_mppi", "nmpc_guidance": {"mode": "realtime"}}},
        "compensated command delay": {"rig": {"command": {"latency_s": 0.012}, "inner_loop": {"rate_hz": 400}}},
    }  # fmt: skip
    for i, (why, over) in enumerate(cases.items()):
        got = batch_problem(_loaded(tmp_path, f"c{i}", **over))
        assert why in got, (why, got)
