"""The rig: what the controller reads, and when its command acts (harness.rig). Each test states
what it would catch."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from harness.core import CTBR, QUAT, Effect, ExitStatus, RateGains, Wrench, hover_state, quat_mul
from harness.metrics import seen_vs_truth
from harness.rig import RIG_PARTS, IdealRig, RigConfig, SimRig, build_rig
from harness.rig.command import CommandConfig, CommandPath
from harness.rig.inner import InnerLoopConfig
from harness.rig.state import StateConfig, StateSource
from harness.runner import run_scenario
from harness.scenario_io import ScenarioError, apply_overrides, known_rigs, load_rig, load_scenario

ROOT = Path(__file__).resolve().parents[2]


def with_rig(name: str, rig: dict[str, Any] | str, duration_s: float, **kw: Any) -> Any:
    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / f"{name}.yaml"), duration_s=duration_s, **kw)
    cfg = rig if isinstance(rig, str) else RigConfig.model_validate(rig)
    cfg = load_rig(cfg) if isinstance(cfg, str) else cfg
    return loaded.model_copy(update={"scenario": loaded.scenario.model_copy(update={"rig": cfg})})


def test_the_ideal_rig_is_the_loop_before_it_bit_for_bit(params: Any) -> None:
    """`rig: ideal`, an all-zero rig and no rig fly the same states (the golden flights stay)."""
    loaded = apply_overrides(load_scenario(ROOT / "scenarios" / "star_composite.yaml"), duration_s=1.0)[0]
    base = run_scenario(loaded)
    for rig in ("ideal", {"name": "zeros", "state": {"latency_s": 0.0}}):
        log = run_scenario(with_rig("star_composite", rig, 1.0))
        assert np.array_equal(log.state, base.state) and log.seen_state is None
    assert isinstance(build_rig(RigConfig(), params, RateGains(), 1e-3, 1e-2, 0), IdealRig)


def test_a_state_delay_shows_in_the_controllers_input_as_itself() -> None:
    """A 30 ms state latency (every plant step sampled, no noise): the log's measured delay is 30 ms
    within one plant step, and what the controller read at t is the truth at t - 30 ms."""
    log = run_scenario(with_rig("circle_nominal", {"name": "late", "state": {"latency_s": 0.03}}, 3.0))
    seen = seen_vs_truth(log)
    assert seen is not None and seen["delay_s"] == pytest.approx(0.03, abs=0.001)
    k = 100  # t = 1.0 s: the controller read the truth of t = 0.97 s (3 ticks back on the 10 ms log)
    assert log.seen_state is not None
    assert np.allclose(log.seen_state[k, :3], log.state[k - 3, :3], atol=1e-9)


def test_the_noise_is_the_rigs_within_10_percent() -> None:
    noise = {"pos_m": 0.002, "vel_mps": 0.02, "att_rad": 0.003, "rate_radps": 0.05}
    log = run_scenario(with_rig("hover", {"name": "noisy", "state": {"noise": noise}}, 10.0))
    seen = seen_vs_truth(log)
    assert seen is not None and log.seen_state is not None
    std = seen["per_axis_std"]
    for part in ("pos_m", "vel_mps", "rate_radps"):
        assert np.allclose(std[part], noise[part], rtol=0.1), (part, std[part])
    # the attitude's noise: the rotation from the truth to what was read, per axis
    q_t, q_s = log.state[:, QUAT], log.seen_state[:, QUAT]
    conj = q_t * np.array([1.0, -1.0, -1.0, -1.0])
    d = np.array([quat_mul(a, b) for a, b in zip(conj, q_s, strict=True)])
    d *= np.sign(d[:, :1])
    assert np.allclose((2 * d[:, 1:]).std(axis=0), noise["att_rad"], rtol=0.1)
    assert seen["delay_s"] == pytest.approx(0.0, abs=0.001)


def test_a_command_acts_its_compute_and_latency_later_in_order(params: Any) -> None:
    path = CommandPath(CommandConfig(compute_s=0.003, latency_s=0.004, jitter_s=0.002), np.random.default_rng(1),
                       0.01, CTBR(7.0, np.zeros(3)))  # fmt: skip
    for k in range(50):
        path.issue(k * 10_000, CTBR(float(k), np.zeros(3)))
    delays = np.array(path.delays_us)
    assert delays.min() >= 7000 and delays.max() <= 9000 and len(set(delays.tolist())) > 1
    assert path.active(6999).thrust_n == 7.0  # the hover it held before the first arrives
    t = 10_000 * 20 + int(delays[20])
    assert path.active(t).thrust_n == 20.0 and path.active(t - 1).thrust_n in (19.0, 20.0)


def test_the_rate_low_pass_smooths_a_step_at_its_cutoff() -> None:
    path = CommandPath(CommandConfig(rate_lowpass_hz=30.0), np.random.default_rng(0), 0.01, CTBR(7.0, np.zeros(3)))
    path.issue(0, CTBR(7.0, np.zeros(3)))
    for k in range(1, 4):
        path.issue(k * 10_000, CTBR(7.0, np.array([1.0, 0.0, 0.0])))
    first = path.active(10_000).rate_b_radps[0]
    assert first == pytest.approx(1.0 - np.exp(-2 * np.pi * 30.0 * 0.01))  # 85 % of the step in one tick


def test_the_state_source_keeps_the_grid_the_cap_and_the_order() -> None:
    """PX4's EKF2: samples on the 8 ms grid, sent at most 125 Hz, each stamped with its sample
    time; dropped messages leave the last one; deliveries never reorder."""
    cfg = StateConfig(rate_hz=250, max_rate_hz=125, grid_s=0.008, latency_s=0.002, jitter_s=0.003, dropout=0.2)
    src = StateSource(cfg, np.random.default_rng(3), 1000)
    got = []
    for t in range(0, 2_000_000, 1000):
        src.push(t, hover_state(np.array([t * 1e-6, 0.0, 1.0])))
        s = src.read(t)
        if s is not None and (not got or s.stamp_us != got[-1][0]):
            got.append((s.stamp_us, s.arrival_us, s.x[0]))
    stamps = np.array([g[0] for g in got])
    assert np.all(stamps % 8000 == 0) and np.all(np.diff(stamps) > 0)
    assert np.all(np.diff([g[1] for g in got]) >= 0)
    assert np.allclose([g[2] for g in got], stamps * 1e-6)  # the state of its sample time
    assert 0.1 < src.dropped / src.sent < 0.3 and src.sent <= 2.0 * 125 + 1


def test_the_inner_loop_flies_the_rate_command_through_pxs_filters(params: Any) -> None:
    """A roll-rate step through the rig's inner loop (400 Hz PID on the 40 Hz gyro): the plant is
    given a Wrench, and it reaches the commanded rate; the rates it reports lag the truth."""
    from harness.plants import PX4LikeConfig, make_plant

    plant = make_plant(PX4LikeConfig(), params)
    plant.reset(hover_state(np.array([0.0, 0.0, 1.0])))
    rig = SimRig(RigConfig(inner_loop=InnerLoopConfig()), params, RateGains(), 1e-3, 1e-2, 0)
    rig.reset(plant.state)
    cmd = CTBR(params.hover_thrust_n, np.array([1.0, 0.0, 0.0]))
    rig.issue(0.0, cmd)
    flown = []
    for j in range(300):
        c = rig.command_at(j * 1e-3, cmd, plant)
        flown.append(c)
        plant.step(1e-3, c, Effect())
        rig.after_step((j + 1) * 1e-3, plant)
    assert all(isinstance(c, Wrench) for c in flown)
    assert plant.state[10] == pytest.approx(1.0, abs=0.1)
    assert rig.inner is not None and 115 <= rig.inner.runs <= 121  # 400 Hz on 1 ms steps: 0.3 s
    seen = rig.seen(0.3, plant, plant.state)
    assert seen[10] != plant.state[10]  # the controller reads the filtered gyro, not the truth


@pytest.mark.parametrize("name", sorted(RIG_PARTS))
def test_every_rig_part_has_a_default_that_is_ideal_and_a_record(name: str) -> None:
    """Each part's config defaults to no effect (a rig names only what differs), and a rig with it
    set is not ideal and records it under its name in summary.json's rig block."""
    entry = RIG_PARTS[name]
    default = entry.config()
    cfg = RigConfig()
    assert cfg.ideal and entry.description
    examples = {"state": {"latency_s": 0.01}, "command": {"latency_s": 0.01}, "inner_loop": {},
                "battery": {"sag_frac": 0.1}, "motors": {"thrust_spread": 0.05}}  # fmt: skip
    rig = RigConfig.model_validate({name: examples[name]})
    assert not rig.ideal
    log = run_scenario(with_rig("hover", rig.model_dump(), 0.3))
    assert name in log.rig_info and log.exit_status is ExitStatus.COMPLETED
    assert default == entry.config.model_validate({}) or name == "inner_loop"


def _numbers(node: Any, prefix: str = "") -> list[str]:
    """The field paths of every number in a rig file's data."""
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _numbers(v, f"{prefix}.{k}" if prefix else str(k))]
    return [prefix] if isinstance(node, int | float) and not isinstance(node, bool) else []


def test_every_number_of_a_shipped_rig_says_where_it_comes_from() -> None:
    for name in known_rigs():
        rig = load_rig(name)
        data = yaml.safe_load((ROOT / "fixtures" / "rigs" / f"{name}.yaml").read_text())
        paths = _numbers({k: v for k, v in data.items() if k not in ("sources", "name", "description")})
        assert not [p for p in paths if p not in rig.sources], name
        assert not [p for p in rig.sources if p not in paths], name  # no source for a number not there


def test_a_bad_rig_file_is_one_line_naming_file_line_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad_rig.yaml"
    bad.write_text("name: bad\nstate:\n  rate_hz: 200\n  latency_s: -0.01\n")
    scn = tmp_path / "s.yaml"
    scn.write_text((ROOT / "scenarios" / "hover.yaml").read_text() + "rig: bad_rig.yaml\n")
    with pytest.raises(ScenarioError, match=r"bad_rig.yaml:4: state.latency_s: Input should be greater than"):
        load_scenario(scn)
    r = subprocess.run([sys.executable, "-m", "cli", "validate", str(scn)], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "bad_rig.yaml:4: state.latency_s" in r.stderr and "Traceback" not in r.stderr
    none = tmp_path / "s2.yaml"
    none.write_text((ROOT / "scenarios" / "hover.yaml").read_text() + "rig: nowhere\n")
    with pytest.raises(ScenarioError, match=r"s2.yaml:\d+: rig: no rig file .*known names: ideal, paper, px4_sitl"):
        load_scenario(none)
