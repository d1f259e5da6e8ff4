"""What PX4 v1.16 does that the vehicle link must meet (issue 28's findings against the real PX4
SITL + SIH), flown against `sim-vehicle` in its PX4 behaviour: each test names the finding it
guards and failed on the code before it (the commit says how)."""

from __future__ import annotations

import gc
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mavsdk")
pytest.importorskip("pymavlink")

from controller.px4_pid import PX4PID, PX4PIDConfig
from harness.core import VEL
from harness.mavlink import frames
from harness.mavlink.backend import BackendError, BackendOptions, fly_mavlink
from harness.mavlink.link import Link, mav, parse_url
from harness.mavlink.sim_vehicle import ESTIMATE_PRESETS, SimOptions, SimVehicle
from harness.metrics import compute_metrics
from harness.rig.state import StateBias, StateConfig
from harness.scenario_io import apply_overrides, load_scenario

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def scenario(name: str, duration_s: float) -> Any:
    return apply_overrides(load_scenario(ROOT / "scenarios" / f"{name}.yaml"), duration_s=duration_s)[0]


Sim = Callable[..., SimVehicle]


@pytest.fixture
def sim(serve_when_heard: Sim) -> Sim:
    """sim(loaded, port, **options): a sim-vehicle serving from the moment its client listens."""

    def start(loaded: Any, port: int, **kw: Any) -> SimVehicle:
        return serve_when_heard(SimVehicle(loaded, SimOptions(connect=f"udpin://127.0.0.1:{port}", **kw)), port)

    return start


class _SlowFirst:
    """px4_pid whose first update takes 0.3 s (a Warp kernel's build, a CasADi solver's), and which
    leaves garbage for the collector; the rest are px4_pid's."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.first = inner, True
        self.name, self.ref_steps, self.ref_dt_s, self.realtime = "slow_first", 0, inner.ref_dt_s, False
        self.junk = [[object() for _ in range(50)] for _ in range(4000)]

    def reset(self, t_s: float, state: Any) -> None:
        self.inner.reset(t_s, state)

    def update(self, t_s: float, state: Any, ref: Any) -> Any:
        if self.first:
            self.first = False
            time.sleep(0.3)
        return self.inner.update(t_s, state, ref)

    def telemetry(self) -> dict[str, float]:
        return {}

    def info(self) -> dict[str, object]:
        return {}

    def close(self) -> None:
        pass


def test_a_slow_first_update_and_the_collection_come_before_arming_not_as_a_stall(sim: Sim) -> None:
    """Finding 1: against a vehicle whose clock runs on (realtime, as PX4), the first update after
    OFFBOARD (0.3 s here) and the runner's collection read as a controller stall at t = 0. Now they
    run before arming and a keep-alive holds the stream through the setup; the stall limit is 50 ms."""
    loaded = scenario("hover", 1.0)  # the stall came at t = 0: a second of flight shows it
    port = free_port()
    v = sim(loaded, port)
    gc.freeze()  # the junk below is for the flight's own collection, not this test's
    ctrl = _SlowFirst(PX4PID(PX4PIDConfig(), loaded.vehicle, 0.01))
    gc.unfreeze()
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"), controller=ctrl)
    finally:
        v.stop()
    assert run.log is not None and run.log.exit_status.completed, run.log and run.log.error
    assert any(e["what"].startswith("controller warmed up") for e in run.backend["events"])
    assert run.backend["abort"] is None and run.backend["stale_refused"] == 0


def test_the_stall_limit_stays_below_px4s_offboard_loss_and_at_most_100_ms(sim: Sim) -> None:
    loaded = scenario("hover", 0.5)
    port = free_port()
    v = sim(loaded, port, lockstep=True)
    try:
        for stall_s in (0.2, 0.0):
            with pytest.raises(BackendError, match="stall limit"):
                fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}", stall_s=stall_s))
    finally:
        v.stop()


def test_odometry_carries_the_local_ned_velocity_as_px4_sends_it(sim: Sim, port: int = 0) -> None:
    """Finding 10: PX4 sends ODOMETRY's velocity in LOCAL_NED (child_frame_id 1); sim-vehicle sent
    it in BODY_FRD, so the tests covered only the other branch of the backend."""
    loaded = scenario("hover", 1.0)
    port = free_port()
    v = sim(loaded, port)
    client = Link(parse_url(f"udpin://127.0.0.1:{port}"), 245, 190)
    try:
        client.send(client.mav.command_long_encode(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                   mav.MAVLINK_MSG_ID_ODOMETRY, 20_000, 0, 0, 0, 0, 0))  # fmt: skip
        end, odo = time.monotonic() + 2.0, None
        while odo is None and time.monotonic() < end:
            odo = next((m for m in client.recv(0.01) if m.get_type() == "ODOMETRY"), None)
        assert odo is not None
        assert odo.frame_id == mav.MAV_FRAME_LOCAL_NED and odo.child_frame_id == mav.MAV_FRAME_LOCAL_NED
        assert odo.time_usec % 8000 == 0  # EKF2's sample time
        x = v.plant.state.copy()
        x[VEL] = (0.3, -0.2, 0.1)  # moving east, south and up
        _, vel_ned, _, _ = frames.state_to_px4(x)
        assert vel_ned == pytest.approx([-0.2, 0.3, -0.1])
        back = frames.state_from_odometry(np.zeros(3), np.array([1.0, 0, 0, 0]), vel_ned, False, np.zeros(3))
        assert back[VEL] == pytest.approx(x[VEL])
    finally:
        client.close()
        v.stop()


def test_with_vision_yaw_the_velocity_is_read_in_the_mocaps_frame_and_arming_waits_for_the_estimate(sim: Sim) -> None:
    """Findings 3-5: mocap goes to PX4 as VISION; with EKF2_EV_CTRL's yaw bit PX4's local frame is
    the mocap's, so its velocity is in the mocap's FRD, not NED (read as NED, a flight east reads as
    one north); PX4 refuses to arm until the vision heading has settled, so the backend waits for
    its estimate to agree with the mocap first."""
    loaded = scenario("circle_nominal", 2.0)
    port, mp = free_port(), free_port()
    v = sim(loaded, port, lockstep=True, mocap_out=f"udpout://127.0.0.1:{mp}", mocap_rate_hz=200.0)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}", mocap=f"udpin://127.0.0.1:{mp}"))
    finally:
        v.stop()
    log = run.log
    assert log is not None and log.exit_status.completed, log and log.error
    assert run.backend["local_frame"] == "mocap_frd"
    assert any(e["what"].startswith("estimate converged to the mocap") for e in run.backend["events"])
    assert log.seen_state is not None
    speed = np.linalg.norm(log.state[:, VEL], axis=1)
    assert speed.max() > 0.5  # the circle moves
    vel_err = np.linalg.norm(log.seen_state[:, VEL] - log.state[:, VEL], axis=1)
    assert np.median(vel_err) < 0.05, np.median(vel_err)  # read as NED it is the speed itself, 0.6 m/s
    assert v.stats["vision_fused"] > 50 and not v.stats["external_odometry_not_fused"]


def test_an_arm_refusal_gives_px4s_reason(sim: Sim) -> None:
    """Finding 5: the refusal said only command_denied, never PX4's STATUSTEXT."""
    loaded = scenario("hover", 1.0)
    port = free_port()
    v = sim(loaded, port, fault="estimator_unhealthy")
    try:
        with pytest.raises(BackendError, match=r"refused to arm: .*the vehicle says: Arming denied: pre-arm checks"):
            fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()


def test_a_gps_estimate_is_judged_on_the_truth_and_its_error_is_recorded(sim: Sim) -> None:
    """Finding 6: the MAE and crash checks read PX4's estimate (0.27-1.0 m off SIH's truth). Where the
    vehicle sends its truth (HIL_STATE_QUATERNION), the flight is judged on it and says so."""
    loaded = scenario("hover", 3.0)
    port = free_port()
    # an estimate off the truth by a slowly drifting 0.3 m (the px4_sitl rig's bias, slower: the
    # px4_pid approach flies the estimate to the start, and its 0.1 m/s noise can end it 0.5 m off)
    drift = StateConfig(grid_s=0.008, bias=StateBias(pos_m=ESTIMATE_PRESETS["gps"].bias.pos_m, tau_s=30.0))
    v = sim(loaded, port, lockstep=True, estimate=drift)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()
    log = run.log
    assert log is not None and log.exit_status.completed, log.error
    assert run.backend["judged_on"].startswith("the ground truth")
    assert log.seen_state is not None
    est_err = log.telemetry["estimate_error_m"]
    assert np.median(est_err) > 0.1  # the controller flew the estimate to the start: the truth is off
    on_estimate = np.linalg.norm(log.seen_state[:, :3] - log.ref_pos_w_m, axis=1).mean()
    on_truth = np.linalg.norm(log.state[:, :3] - log.ref_pos_w_m, axis=1).mean()
    assert compute_metrics(log).mae_m == pytest.approx(on_truth) and abs(on_truth - on_estimate) > 0.01
    assert run.backend["came"]["HIL_STATE_QUATERNION"] > 50


def test_motors_are_asked_for_and_read_from_raw_pwm(sim: Sim) -> None:
    """Finding 7: ACTUATOR_OUTPUT_STATUS was never asked for (PX4 does not send it unasked) and its
    raw PWM was read as normalized."""
    loaded = scenario("hover", 1.0)
    port = free_port()
    v = sim(loaded, port, lockstep=True)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()
    assert run.log is not None and run.backend["motors"] == "pwm_us"
    total = run.log.motor_thrusts_n.sum(axis=1)
    assert np.nanmedian(total) == pytest.approx(loaded.vehicle.hover_thrust_n, rel=0.1)


def test_a_failsafes_mode_change_is_known_within_0_2_s_and_nothing_is_sent_after_it(sim: Sim) -> None:
    """Finding 8: mode changes were seen only in the 1 Hz HEARTBEAT (a failsafe's is not announced
    otherwise), and commands went on after PX4 had left OFFBOARD. CURRENT_MODE at 20 Hz tells it."""
    loaded = scenario("hover", 4.0)
    port = free_port()
    v = sim(loaded, port, lockstep=True, fault="failsafe_hold")
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()
    log = run.log
    assert log is not None and log.exit_status.name == "ABORTED" and "left OFFBOARD" in log.error, log.error
    t_fail = next(e.t_s for e in v.events if e.what == "mode OFFBOARD -> HOLD")
    t_abort = next(e["vehicle_t_s"] for e in run.backend["events"] if e["what"].startswith("abort"))
    # (the abort is stamped with the newest estimate's time, up to one 8 ms step and a control period behind)
    assert -0.02 <= t_abort - t_fail <= 0.2, (t_fail, t_abort)
    assert v.stats["setpoints_outside_offboard"] <= 20  # 0.2 s at 100 Hz at most, then none
    assert any(c["from"] == "CURRENT_MODE" and c["mode"] == "HOLD" for c in run.backend["mode_changes"])
