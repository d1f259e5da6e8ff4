"""The guidance's request carries the controller's reference window; the NMPC's reference states
are made from it where the NMPC is solved (controller.nmpc.pack_window / window_states)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.guidance_worker import REALTIME_HEAD, pack_problem, request_size, unpack_problem
from controller.nmpc import (
    WINDOW_COLS,
    NMPCConfig,
    pack_window,
    reference_grid_s,
    reference_states,
    window_states,
    window_steps,
)
from harness.core import NX, RefWindow
from harness.trajectories import CircleConfig, StarConfig, make_trajectory, ref_window

G = 9.81
STAR = StarConfig(type="star", ramp_s=1.0, yaw_rad=0.7)
CIRCLE = CircleConfig(type="circle", radius_m=1.5, period_s=3.0, ramp_s=0.5, yaw_rad=-1.2)


def _rows(ref: RefWindow, t_s: float) -> np.ndarray:
    rows = np.full((len(ref.t_s), WINDOW_COLS), np.nan)
    pack_window(rows, ref, t_s)
    return rows


@pytest.mark.parametrize("traj_cfg", [STAR, CIRCLE])
@pytest.mark.parametrize("t_s", [0.0, 0.37, 2.51, 7.9])
def test_a_window_on_the_nmpcs_grid_gives_its_reference_states_bit_for_bit(traj_cfg: object, t_s: float) -> None:
    """What the flight's process computed before its window was sent as it is."""
    cfg = NMPCConfig()
    ref = ref_window(make_trajectory(traj_cfg), t_s, cfg.horizon_steps, cfg.horizon_s / cfg.horizon_steps)  # type: ignore[arg-type]
    got = window_states(_rows(ref, t_s), reference_grid_s(cfg), G)
    want = reference_states(ref, G)
    assert got.shape == (cfg.horizon_steps + 1, NX)
    assert np.array_equal(got, want)


@pytest.mark.parametrize("traj_cfg", [STAR, CIRCLE])
def test_a_finer_window_is_interpolated_onto_the_nmpcs_grid(traj_cfg: object) -> None:
    """An MPPI window at 0.05 s (41 points) for the NMPC's 0.1 s grid: the states at the grid's
    points, the attitude a unit quaternion."""
    cfg = NMPCConfig()
    traj = make_trajectory(traj_cfg)  # type: ignore[arg-type]
    t_s = 3.3
    fine = ref_window(traj, t_s, 40, 0.05)
    got = window_states(_rows(fine, t_s), reference_grid_s(cfg), G)
    want = reference_states(ref_window(traj, t_s, cfg.horizon_steps, 0.1), G)
    assert got.shape == want.shape
    assert np.allclose(np.linalg.norm(got[:, 6:10], axis=1), 1.0, atol=1e-12)
    assert np.abs(got[:, 0:6] - want[:, 0:6]).max() < 1e-9  # the grid's points are the window's (every other one)
    assert np.abs(got[:, 6:10] - want[:, 6:10]).max() < 1e-9


@pytest.mark.parametrize(("steps", "dt_s"), [(30, 0.07), (20, 0.15)])
def test_a_window_off_the_nmpcs_grid_is_interpolated_onto_it(steps: int, dt_s: float) -> None:
    """Points that are not the grid's (0.07 s), or as many points as the grid at another spacing
    (an MPPI horizon of 3 s over 20 steps): interpolated, the attitude renormalized."""
    cfg = NMPCConfig()
    traj = make_trajectory(CIRCLE)
    t_s = 4.2
    got = window_states(_rows(ref_window(traj, t_s, steps, dt_s), t_s), reference_grid_s(cfg), G)
    want = reference_states(ref_window(traj, t_s, cfg.horizon_steps, 0.1), G)
    assert got.shape == want.shape
    assert np.allclose(np.linalg.norm(got[:, 6:10], axis=1), 1.0, atol=1e-12)
    # linear interpolation's error between points dt_s apart on this circle: under 0.02 m, 0.03 m/s
    assert np.abs(got[:, 0:3] - want[:, 0:3]).max() < 0.03
    assert np.abs(got[:, 3:6] - want[:, 3:6]).max() < 0.06
    assert np.abs(np.abs((got[:, 6:10] * want[:, 6:10]).sum(axis=1)) - 1.0).max() < 1e-3


def test_times_are_relative_to_the_post() -> None:
    """A window that starts 0.1 s before the post: the NMPC's first state is the reference at
    the post, not the window's first point."""
    cfg = NMPCConfig()
    traj = make_trajectory(CIRCLE)
    early = ref_window(traj, 2.0, 21, 0.1)  # 2.0 .. 4.1 s
    got = window_states(_rows(early, 2.1), reference_grid_s(cfg), G)
    want = reference_states(ref_window(traj, 2.1, cfg.horizon_steps, 0.1), G)
    assert np.abs(got[:, 0:6] - want[:, 0:6]).max() < 1e-9
    assert not np.allclose(got[0, 0:3], early.pos_w_m[0])


def test_a_window_shorter_than_the_guidance_takes_is_refused() -> None:
    ref = ref_window(make_trajectory(CIRCLE), 0.0, 10, 0.1)
    with pytest.raises(ValueError, match="11 points; the guidance takes 21"):
        pack_window(np.zeros((21, WINDOW_COLS)), ref, 0.0)


@pytest.mark.parametrize(("t0_s", "steps", "dt_s", "post_s", "ok", "rows_n"), [
    (0.0, 20, 0.1, 0.0, True, None),  # the NMPC's own grid, exactly 2.0 s
    (0.0, 40, 0.05, 0.0, True, None),  # the MPPI's finer window over the same 2.0 s
    (1.9, 22, 0.1, 2.0, True, None),  # starts before the request (the test above)
    (0.0, 20, 0.05, 0.0, False, None),  # 21 points over 1.0 s: the NMPC's last second would be a held point
    (0.0, 20, 0.1, 0.05, False, None),  # ends 0.05 s short of the horizon after the request
    (0.1, 20, 0.1, 0.0, False, None),  # starts after the request
    (0.3, 20, 0.1, 0.3, True, None),  # (0.3 + 2.0) - 0.3 is 1.9999999999999998: float rounding, taken
    (0.0, 20, 0.0995, 0.0, False, None),  # 1.99 s: 10 ms short
    (0.001, 20, 0.1, 0.0, False, None),  # starts 1 ms after the request
    (0.0, 40, 0.05, 0.0, False, 21),  # 41 points over 2.0 s, but the guidance takes its first 21 (1.0 s)
])  # fmt: skip
def test_a_window_must_cover_the_nmpcs_horizon(
    t0_s: float, steps: int, dt_s: float, post_s: float, ok: bool, rows_n: int | None
) -> None:
    """window_states holds a window's end points past its ends: a window that stops short of the
    NMPC's horizon is refused where it is packed, not tracked as a reference that stops."""
    ref = ref_window(make_trajectory(CIRCLE), t0_s, steps, dt_s)
    rows = np.zeros((rows_n or steps + 1, WINDOW_COLS))
    if ok:
        pack_window(rows, ref, post_s, span_s=NMPCConfig().horizon_s)
        assert rows[0, 0] <= 1e-12 and rows[-1, 0] >= 2.0 - 1e-9
    else:
        with pytest.raises(ValueError, match=r"the guidance's NMPC needs 0 to 2\.000 s"):
            pack_window(rows, ref, post_s, span_s=NMPCConfig().horizon_s)


@pytest.mark.parametrize(("dt_s", "steps"), [(0.1, 20), (0.05, 40), (0.3, 7), (2.0 / 30, 30), (0.15, 14)])
def test_window_steps_cover_the_horizon_and_pack(dt_s: float, steps: int) -> None:
    """The MPPI's window length (window_steps) is what pack_window takes: no fewer points, none
    more than needed, at a flight's times."""
    assert window_steps(2.0, dt_s) == steps
    for t_s in (0.0, 0.37, 123.45):
        ref = ref_window(make_trajectory(CIRCLE), t_s, steps, dt_s)
        pack_window(np.zeros((steps + 1, WINDOW_COLS)), ref, t_s, span_s=2.0)


def test_the_guidance_refuses_a_window_short_of_its_horizon(monkeypatch: pytest.MonkeyPatch) -> None:
    """Through SimtimeGuidance.post: 11 points 0.05 s apart cover 0.5 s of the NMPC's 2.0 s and are
    refused; 11 points 0.2 s apart are passed on to the solve (recorded here, not solved)."""
    from controller.guidance import GuidanceConfig, make_guidance
    from harness.core import RateLoop, TrackingCost, VehicleParams, hover_state

    g = make_guidance(GuidanceConfig(worker=False), TrackingCost(), RateLoop(), VehicleParams(), 11)
    solved: list[np.ndarray] = []
    monkeypatch.setattr(g, "_post", lambda t_s, state, rows, sigma: solved.append(rows.copy()))
    traj = make_trajectory(CIRCLE)
    short = r"cover 0\.000 to 0\.500 s after the request; the guidance's NMPC needs 0 to 2\.000 s"
    with pytest.raises(ValueError, match=short):
        g.post(0.0, hover_state(np.zeros(3)), ref_window(traj, 0.0, 10, 0.05), np.zeros(6))
    with pytest.raises(ValueError, match=r"cover 0\.000 to 1\.900 s"):  # short of the NMPC's horizon only
        g.post(0.0, hover_state(np.zeros(3)), ref_window(traj, 0.0, 10, 0.19), np.zeros(6))
    assert solved == []
    g.post(0.0, hover_state(np.zeros(3)), ref_window(traj, 0.0, 10, 0.2), np.zeros(6))
    assert len(solved) == 1 and solved[0][-1, 0] == pytest.approx(2.0)


def test_the_request_round_trips_state_window_and_estimate() -> None:
    ref = ref_window(make_trajectory(STAR), 1.7, 20, 0.1)
    rows = _rows(ref, 1.7)
    x0 = np.arange(NX, dtype=float)
    sigma = np.array([0.1, -0.2, 0.3, 1e-3, -2e-3, 3e-3])
    buf = np.full(request_size(len(rows)), np.nan)
    pack_problem(buf, REALTIME_HEAD, x0, rows, sigma)
    got_x0, got_rows, got_sigma = unpack_problem(buf, REALTIME_HEAD)
    assert np.array_equal(got_x0, x0) and np.array_equal(got_rows, rows) and np.array_equal(got_sigma, sigma)
    assert np.isnan(buf[0]) and not np.isnan(buf[REALTIME_HEAD:]).any()  # the head is the caller's
