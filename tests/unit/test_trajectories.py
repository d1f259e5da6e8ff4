from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter

from harness.scenario import TrajectoryConfig
from harness.trajectories import make_trajectory, phase_time, ref_window

ADAPTER: TypeAdapter[object] = TypeAdapter(TrajectoryConfig)
CONFIGS = [
    {"type": "hover", "altitude_m": 1.5, "center_m": (1.0, -1.0)},
    {"type": "circle", "radius_m": 1.2, "period_s": 4.0, "ramp_s": 1.0},
    {"type": "lemniscate", "size_m": 1.5, "period_s": 6.0, "ramp_s": 0.5},
    {"type": "star", "size_m": 1.5, "period_s": 10.0, "sharpness": 0.6, "ramp_s": 1.0},
    {"type": "circle", "radius_m": 1.0, "period_s": 5.0, "ramp_s": 0.0},
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: str(c["type"]))
@settings(max_examples=40, deadline=None)
@given(t=st.floats(0.01, 20.0))
def test_derivatives_match_finite_differences(cfg: dict[str, object], t: float) -> None:
    traj = make_trajectory(ADAPTER.validate_python(cfg))  # type: ignore[arg-type]
    h = 1e-5
    _, v0, a0 = traj.pos_vel_acc(t)
    pp, vp, _ = traj.pos_vel_acc(t + h)
    pm, vm, _ = traj.pos_vel_acc(t - h)
    assert np.allclose((pp - pm) / (2 * h), v0, atol=1e-5)
    assert np.allclose((vp - vm) / (2 * h), a0, atol=1e-4)


@pytest.mark.parametrize("cfg", CONFIGS[:4], ids=lambda c: str(c["type"]))
def test_moving_references_start_at_rest(cfg: dict[str, object]) -> None:
    traj = make_trajectory(ADAPTER.validate_python(cfg))  # type: ignore[arg-type]
    _, v, a = traj.pos_vel_acc(0.0)
    assert np.allclose(v, 0.0) and np.allclose(a, 0.0)


def test_phase_ramp_is_continuous() -> None:
    for ramp in (0.5, 2.0):
        below, above = phase_time(ramp - 1e-9, ramp), phase_time(ramp + 1e-9, ramp)
        assert np.allclose(below, above, atol=1e-6)


def test_circle_has_its_radius_and_period() -> None:
    traj = make_trajectory(ADAPTER.validate_python(CONFIGS[4]))  # type: ignore[arg-type]
    ts = np.linspace(0, 5, 200)
    p = np.array([traj.pos_vel_acc(t)[0] for t in ts])
    assert np.allclose(np.linalg.norm(p[:, :2], axis=1), 1.0)
    assert np.allclose(traj.pos_vel_acc(0.3)[0], traj.pos_vel_acc(5.3)[0])
    assert np.allclose(p[:, 2], 1.0)


def test_star_has_five_tips_at_its_size() -> None:
    cfg = {"type": "star", "size_m": 1.5, "period_s": 10.0, "sharpness": 0.6, "ramp_s": 0.0}
    traj = make_trajectory(ADAPTER.validate_python(cfg))  # type: ignore[arg-type]
    ts = np.linspace(0, 10, 5001)[:-1]
    r = np.array([np.linalg.norm(traj.pos_vel_acc(t)[0][:2]) for t in ts])
    tips = [i for i in range(len(r)) if r[i] > r[i - 1] and r[i] >= r[(i + 1) % len(r)]]
    assert len(tips) == 5
    assert np.allclose(r[tips], 1.5, atol=1e-4)
    speed = np.array([np.linalg.norm(traj.pos_vel_acc(t)[1]) for t in ts])
    assert speed[tips].max() < 0.5 * speed.max()  # it slows into sharp turns


def test_ref_window_spacing() -> None:
    traj = make_trajectory(ADAPTER.validate_python(CONFIGS[1]))  # type: ignore[arg-type]
    w = ref_window(traj, 2.0, 10, 0.1)
    assert w.pos_w_m.shape == (11, 3) and w.t_s.shape == (11,)
    assert np.allclose(w.t_s, 2.0 + 0.1 * np.arange(11))
    assert np.allclose(w.pos_w_m[3], traj.pos_vel_acc(2.3)[0])
