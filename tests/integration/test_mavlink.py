"""The vehicle link over loopback UDP, with clients no one here wrote (MAVSDK, pymavlink's
mavutil) against `sim-vehicle`, and the MAVLink backend against it. Every port is a fresh free
one on 127.0.0.1; every wait is bounded."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mavsdk")
pytest.importorskip("pymavlink")

from harness.core import CTBR
from harness.mavlink import frames
from harness.mavlink.backend import BackendError, BackendOptions, fly_mavlink
from harness.mavlink.link import Link, mav, parse_url, px4_custom_mode, px4_mode_name
from harness.mavlink.sim_vehicle import SimOptions, SimVehicle, default_loaded
from harness.metrics import compute_metrics
from harness.runner import run_scenario
from harness.scenario_io import apply_overrides, load_scenario

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def port() -> int:
    return free_port()


Start = Callable[..., SimVehicle]


@pytest.fixture
def sim(port: int, serve_when_heard: Start) -> Iterator[SimVehicle]:
    """A sim-vehicle serving from the moment its client listens on `port`."""
    v = serve_when_heard(SimVehicle(default_loaded(), SimOptions(connect=f"udpin://127.0.0.1:{port}")), port)
    yield v
    v.stop()


class Client:
    """A bare pymavlink client listening where the vehicle sends (udpin)."""

    def __init__(self, port: int, sysid: int = 245) -> None:
        self.link = Link(parse_url(f"udpin://127.0.0.1:{port}"), sysid, 190)
        self.msgs: list[tuple[float, Any]] = []

    def pump(self, seconds: float) -> list[Any]:
        end = time.monotonic() + seconds
        got = []
        while time.monotonic() < end:
            for m in self.link.recv(0.005):
                self.msgs.append((time.monotonic(), m))
                got.append(m)
        return got

    def wait(self, pred: Any, timeout_s: float) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for m in self.link.recv(0.005):
                self.msgs.append((time.monotonic(), m))
                if pred(m):
                    return m
        return None

    def command(self, cmd: int, *p: float) -> int | None:
        args = [*p, *([0.0] * (7 - len(p)))]
        self.link.send(self.link.mav.command_long_encode(1, 1, cmd, 0, *args))
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 2.0)
        return None if ack is None else int(ack.result)

    def setpoint(self, thrust: float, rates: tuple[float, float, float] = (0.0, 0.0, 0.0), target: int = 1,
                 mask: int = 128) -> None:  # fmt: skip
        self.link.send(self.link.mav.set_attitude_target_encode(0, target, 1, mask, [1, 0, 0, 0], *rates, thrust))

    def stream(self, thrust: float, seconds: float, hz: float = 50.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.setpoint(thrust)
            self.pump(1.0 / hz)

    def close(self) -> None:
        self.link.close()


def hover_norm(v: SimVehicle) -> float:
    return frames.hover_thrust_normalized(v.vp)


def test_mavsdk_connects_sees_health_battery_position_arms_offboard_and_lands(sim: SimVehicle, port: int) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import AttitudeRate, Offboard
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = m.first_autopilot(5.0)
        assert system is not None
        tel, act, off, par = Telemetry(system), Action(system), Offboard(system), Param(system)
        end = time.monotonic() + 3.0
        while not tel.health_all_ok() and time.monotonic() < end:
            time.sleep(0.05)
        assert tel.health_all_ok()
        assert tel.health().is_armable and tel.health().is_local_position_ok
        bat = tel.battery()
        assert bat.remaining_percent > 90 and 16.0 < bat.voltage_v < 17.0
        assert math.isclose(tel.position().latitude_deg, 47.397742, abs_tol=1e-6)
        assert par.get_param_float("COM_OF_LOSS_T") == pytest.approx(0.5)
        assert par.get_param_int("COM_RCL_EXCEPT") == 4
        act.arm()
        assert tel.armed()
        off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, hover_norm(sim) + 0.05))
        time.sleep(1.2)  # MAVSDK re-sends at 20 Hz: PX4 wants > 1 s above 2 Hz
        off.start()
        assert tel.flight_mode() == FlightMode.OFFBOARD
        time.sleep(1.0)
        assert -tel.position_velocity_ned().position.down_m > 0.1  # it climbed
        act.land()
        end = time.monotonic() + 8.0
        while tel.landed_state() != LandedState.ON_GROUND and time.monotonic() < end:
            time.sleep(0.05)
        assert tel.landed_state() == LandedState.ON_GROUND
        assert sim.stats["setpoints_accepted"] > 20
    finally:
        m.destroy()


def test_mavutil_reads_heartbeat_and_odometry_at_the_requested_rates(sim: SimVehicle, port: int) -> None:
    """As PX4 v1.16: ODOMETRY at the rate asked for, stamped on EKF2's 8 ms grid and no faster than
    it (125 Hz); a faster HEARTBEAT is refused (MAV_RESULT_FAILED) and it stays at 1 Hz."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common", source_system=200)

    def rates(seconds: float) -> tuple[list[int], int]:
        odo_t, hb_n, end = [], 0, time.monotonic() + seconds
        while time.monotonic() < end:
            m = conn.recv_match(type=["ODOMETRY", "HEARTBEAT"], blocking=True, timeout=0.5)
            if m is None:
                continue
            if m.get_type() == "ODOMETRY":
                odo_t.append(m.time_usec)
            else:
                hb_n += 1
        return odo_t, hb_n

    def ask(msg_id: int, hz: float) -> int:
        conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0,
                                   0, 0)  # fmt: skip
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
        assert ack is not None
        return int(ack.result)

    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
        assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR and px4_mode_name(hb.custom_mode) == "HOLD"
        assert ask(mavutil.mavlink.MAVLINK_MSG_ID_ODOMETRY, 50.0) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        assert ask(mavutil.mavlink.MAVLINK_MSG_ID_HEARTBEAT, 5.0) == mavutil.mavlink.MAV_RESULT_FAILED
        odo_t, hb_n = rates(2.0)
        span_s = (odo_t[-1] - odo_t[0]) * 1e-6
        rate = (len(odo_t) - 1) / span_s  # in the vehicle's clock
        assert 45.0 <= rate <= 55.0, rate
        assert all(t % 8000 == 0 for t in odo_t)  # EKF2's sample times
        assert hb_n <= 1.5 * span_s + 2, (hb_n, span_s)
        assert ask(mavutil.mavlink.MAVLINK_MSG_ID_ODOMETRY, 400.0) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        odo_t, _ = rates(1.5)
        odo_t = odo_t[5:]
        rate = (len(odo_t) - 1) / ((odo_t[-1] - odo_t[0]) * 1e-6)
        assert 115.0 <= rate <= 126.0, rate  # capped at EKF2's 125 Hz
    finally:
        conn.close()


def test_setpoint_loss_triggers_the_failsafe_within_com_of_loss_t(sim: SimVehicle, port: int) -> None:
    c = Client(port)
    try:
        c.pump(0.3)
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        c.stream(hover_norm(sim) + 0.03, 0.4)
        refused = c.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0)  # < 1 s of setpoints: PX4 refuses
        assert refused == mav.MAV_RESULT_TEMPORARILY_REJECTED
        c.stream(hover_norm(sim) + 0.03, 0.9)
        assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
        c.stream(hover_norm(sim), 0.5)
        t_last = time.monotonic()
        loss_s = sim.param("COM_OF_LOSS_T")
        # a failsafe's mode change shows at once in CURRENT_MODE (asked for at 20 Hz), not in a HEARTBEAT
        assert c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_CURRENT_MODE, 50_000) == 0
        cm = c.wait(lambda m: m.get_type() == "CURRENT_MODE" and px4_mode_name(m.custom_mode) != "OFFBOARD", loss_s + 1)
        assert cm is not None, "no failsafe"
        assert time.monotonic() - t_last <= loss_s + 0.2
        assert px4_mode_name(cm.custom_mode) == "HOLD"  # COM_OBL_RC_ACT = 5
        assert px4_mode_name(cm.intended_custom_mode) == "OFFBOARD"
        assert sim.stats["failsafes"] == 1
        # PX4 v1.16's failsafe goes back to OFFBOARD by itself when setpoints come again
        c.setpoint(hover_norm(sim))
        back = c.wait(lambda m: m.get_type() == "CURRENT_MODE" and px4_mode_name(m.custom_mode) == "OFFBOARD", 1.0)
        assert back is not None, "no return to OFFBOARD"
        n_before = len(c.msgs)
        assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 3) == mav.MAV_RESULT_ACCEPTED  # hold, commanded
        c.pump(0.1)  # a commanded change is announced at once: a HEARTBEAT (PX4 answers DO_SET_MODE so)
        assert any(m.get_type() == "HEARTBEAT" and px4_mode_name(m.custom_mode) == "HOLD" for _, m in c.msgs[n_before:])
        c.stream(hover_norm(sim), 0.3)  # a commanded hold stays a hold
        assert sim.mode == "HOLD"
    finally:
        c.close()


def test_malformed_setpoints_are_rejected_and_counted(sim: SimVehicle, port: int) -> None:
    c = Client(port)
    try:
        c.pump(0.2)
        c.setpoint(math.nan)
        c.setpoint(0.5, (math.nan, 0.0, 0.0))
        c.setpoint(1.5)
        c.setpoint(-0.1)
        c.setpoint(0.5, (100.0, 0.0, 0.0))
        c.setpoint(0.5, target=7)
        c.setpoint(0.5, mask=0)
        c.setpoint(0.5)
        c.pump(0.3)
        st = sim.stats
        assert st["setpoints_rejected_nan"] == 2
        assert st["setpoints_rejected_range"] == 3
        assert st["setpoints_rejected_target"] == 1
        assert st["setpoints_rejected_type_mask"] == 1
        assert st["setpoints_accepted"] == 1
        assert c.wait(lambda m: m.get_type() == "HEARTBEAT", 1.5) is not None  # still alive
        texts = [str(m.text) for _, m in c.msgs if m.get_type() == "STATUSTEXT"]
        assert any("non-finite" in t for t in texts)
    finally:
        c.close()


def test_a_second_client_cannot_take_over_an_armed_session(sim: SimVehicle, port: int) -> None:
    a = Client(port, sysid=245)
    b = Link(parse_url(f"udpout://127.0.0.1:{sim.link._sock.getsockname()[1]}"), 77, 190)  # type: ignore[union-attr]
    try:
        a.pump(0.2)
        assert a.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        a.stream(hover_norm(sim) + 0.03, 1.2)
        assert a.command(mav.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mav.MAV_RESULT_ACCEPTED
        before = sim.stats["setpoints_accepted"]
        for _ in range(5):
            b.send(b.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.9))
        b.send(b.mav.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        a.stream(hover_norm(sim) + 0.05, 0.4)  # climbs
        assert sim.stats["setpoints_rejected_foreign"] == 5
        assert sim.stats["foreign_commands"] == 1
        assert sim.stats["setpoints_accepted"] > before and sim.mode == "OFFBOARD" and sim.owner == 245
        b.send(b.mav.command_long_encode(1, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))  # safety: anyone
        a.pump(0.2)
        assert sim.mode == "LAND"
    finally:
        a.close()
        b.close()


@pytest.fixture
def lockstep(serve_when_heard: Start) -> Start:
    """lockstep(loaded, port, **options): a lockstep sim-vehicle serving from the moment its client listens."""

    def start(loaded: Any, port: int, **kw: Any) -> SimVehicle:
        opt = SimOptions(connect=f"udpin://127.0.0.1:{port}", lockstep=True, **kw)
        return serve_when_heard(SimVehicle(loaded, opt), port)

    return start


def test_same_scenario_in_process_and_over_mavlink_give_comparable_mae(port: int, lockstep: Start) -> None:
    """circle_nominal, 6 s: the MAVLink path (lockstep sim-vehicle, frames, normalized thrust,
    the approach from the ground) flies within 25 % of the in-process MAE (measured 1.01,
    README 'sim-vehicle')."""
    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "circle_nominal.yaml"), duration_s=6.0)
    v = lockstep(loaded, port)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()
    assert run.log is not None and run.log.exit_status.completed, run.log and run.log.error
    mae_link = compute_metrics(run.log).mae_m
    mae_here = compute_metrics(run_scenario(loaded)).mae_m
    assert 0.8 <= mae_link / mae_here <= 1.25, (mae_link, mae_here)
    assert run.backend["landing"].startswith("landed")
    # the vehicle's clock: states on EKF2's 8 ms grid, a tick at the first state of each 10 ms slot
    # (8 or 16 ms apart), so the 6 s scenario lasts 6 s of vehicle time, not 9.6 s at 16 ms a tick
    dt_ms = np.round(np.diff(run.log.t_s) * 1e3, 6)
    assert set(dt_ms.tolist()) <= {8.0, 16.0}, sorted(set(dt_ms.tolist()))
    assert len(run.log.t_s) == 600 and 5.99 <= run.log.t_s[-1] <= 5.99 + 0.008 + 1e-9
    assert run.backend["judged_on"].startswith("the ground truth")


class _Staller:
    """px4_pid that hangs once for `hang_s` at t = 0.5 s of the scenario (its third reset: the
    warm-up before arming and the approach come first)."""

    def __init__(self, inner: Any, hang_s: float) -> None:
        self.inner, self.hang_s, self.done = inner, hang_s, False
        self.name, self.ref_steps, self.ref_dt_s, self.realtime = "staller", 0, inner.ref_dt_s, False
        self.resets = 0

    @property
    def scenario(self) -> bool:
        return self.resets >= 3

    def reset(self, t_s: float, state: Any) -> None:
        self.resets += 1
        self.inner.reset(t_s, state)

    def update(self, t_s: float, state: Any, ref: Any) -> Any:
        if self.scenario and t_s >= 0.5 and not self.done:
            self.done = True
            time.sleep(self.hang_s)
        return self.inner.update(t_s, state, ref)

    def telemetry(self) -> dict[str, float]:
        return {}

    def info(self) -> dict[str, object]:
        return {}

    def close(self) -> None:
        pass


def test_a_controller_stall_triggers_our_watchdog(port: int, tmp_path: Path, lockstep: Start) -> None:
    from controller.px4_pid import PX4PID, PX4PIDConfig

    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "hover.yaml"), duration_s=3.0)
    ctrl = _Staller(PX4PID(PX4PIDConfig(), loaded.vehicle, 0.01), hang_s=1.5)
    # the vehicle's clock runs on after 0.6 s without a setpoint (the default waits 1 s): shorter
    # than this 1.5 s stall, longer than the pauses of a loaded CI machine before the first tick
    # (0.25 s read as a stall at t = 0 in a fresh-clone run beside other tests)
    v = lockstep(loaded, port, idle_s=0.6)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"), controller=ctrl)
    finally:
        v.stop()
    log = run.log
    assert log is not None and log.exit_status.name == "ABORTED"
    assert "controller stall" in log.error
    assert 0.45 <= log.exit_t_s <= 0.6
    assert run.backend["landing"].startswith("landed")
    assert any(e["what"] == "mode OFFBOARD -> HOLD" for e in v.summary()["events"])


def test_bad_input_is_a_clear_error_never_a_hang(port: int, serve_when_heard: Start) -> None:
    loaded = default_loaded()
    t0 = time.monotonic()
    with pytest.raises(BackendError, match="no heartbeat"):
        fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}", heartbeat_timeout_s=1.0))
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(BackendError, match="not a connection URL"):
        fly_mavlink(loaded, BackendOptions(connect="127.0.0.1:14540"))
    for fault, match in (("not_px4", "not PX4"), ("estimator_unhealthy", "refused to arm")):
        p = free_port()
        v = serve_when_heard(SimVehicle(loaded, SimOptions(connect=f"udpin://127.0.0.1:{p}", fault=fault)), p)
        try:
            with pytest.raises(BackendError, match=match):
                fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{p}"))
        finally:
            v.stop()


def test_the_cli_flies_a_subprocess_sim_vehicle_and_refuses_a_malformed_url(tmp_path: Path) -> None:
    p = free_port()
    exe = [sys.executable, str(ROOT / "cli.py")]
    sim_out = (tmp_path / "sim.txt").open("w")
    sim = subprocess.Popen([*exe, "sim-vehicle", "--connect", f"udpin://127.0.0.1:{p}", "--lockstep",
                            "--scenario", str(ROOT / "scenarios" / "hover.yaml"), "--duration", "40",
                            "--stats", str(tmp_path / "stats.json")], cwd=ROOT, stdout=sim_out)  # fmt: skip
    try:
        out = tmp_path / "run"
        # --force-preflight: the preflight's deadline check is a timing (tests/integration/test_preflight.py)
        r = subprocess.run([*exe, "run", str(ROOT / "scenarios" / "hover.yaml"), "--backend", "mavlink", "--connect",
                            f"udpin://127.0.0.1:{p}", "--duration", "2", "--out", str(out), "--force-preflight"],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
        assert r.returncode in (0, 1), r.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["backend"] == "mavlink" and summary["exit_status"] == "completed", summary["exit_message"]
        assert summary["mavlink"]["landing"].startswith("landed")
        assert (out / "trajectory.csv").is_file() and (out / "preflight.md").is_file()
        # compensated over the loop the pre-flight measured, as its twin flight flew
        comp = summary["mavlink"]["delay_compensation"]
        assert comp["on"] and comp["from"] == "pre-flight's measurement" and comp["delay_s"] > 0.004, comp
        assert "delay_compensation" in summary["controller_info"]
        report = (out / "report.md").read_text()  # the flight over the wire, in the report's words
        for part in ("## MAVLink flight", "| approach |", "| start error |", "| landing | landed",
                     "scenario starts", "## STATUSTEXTs from the vehicle"):  # fmt: skip
            assert part in report, (part, report)
        # the gate table of the in-process run (Verdict.table), not lines of its own
        lines = r.stdout.splitlines()
        i = lines.index(f"hover: {summary['verdict']} (gates: {summary['gate_set']})")
        assert lines[i + 1].split() == ["gate", "value", "limit", "result"], r.stdout
        assert lines[i + 2].split()[:2] == ["mae_m", f"{summary['mae_m']:.4f}"], r.stdout
    finally:
        sim.terminate()
        sim.wait(timeout=10)
        sim_out.close()
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["stats"]["setpoints_accepted"] > 300
    said = (tmp_path / "sim.txt").read_text().splitlines()
    assert f"sends to 127.0.0.1:{p}" in said[0] and "waiting for a client" in said[0], said  # before it serves
    counters = {line.rsplit(None, 1)[0]: line.rsplit(None, 1)[1] for line in said[2:] if line.strip()}
    assert counters.get("setpoints_accepted") == str(stats["stats"]["setpoints_accepted"]), said  # a table
    bad = subprocess.run([*exe, "run", str(ROOT / "scenarios" / "hover.yaml"), "--backend", "mavlink", "--connect",
                          "udpin:/127.0.0.1", "--out", str(tmp_path / "bad")],
                         cwd=ROOT, capture_output=True, text=True, timeout=30)  # fmt: skip
    assert bad.returncode == 2 and "not a connection URL" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "bad").exists()


def test_mocap_is_forwarded_as_local_frd_odometry_at_30_to_50_hz(port: int, lockstep: Start) -> None:
    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "hover.yaml"), duration_s=2.0)
    mp = free_port()
    v = lockstep(loaded, port, mocap_out=f"udpout://127.0.0.1:{mp}", mocap_latency_s=0.005, mocap_dropout=0.1)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}", mocap=f"udpin://127.0.0.1:{mp}"))
    finally:
        v.stop()
    assert run.log is not None and run.log.exit_status.completed
    rx = v.mocap_rx
    walls = np.array([w for w, _ in rx])
    span = walls[-1] - walls[0]
    assert len(rx) > 20
    rate = (len(rx) - 1) / span
    assert 25.0 <= rate <= 52.0, rate  # 50 Hz nominal on the wall clock; dropouts thin it
    # VISION (PX4 v1.16 routes MOCAP where EKF2 does not read it), with the pose's variances
    assert all(m.frame_id == mav.MAV_FRAME_LOCAL_FRD and m.estimator_type == mav.MAV_ESTIMATOR_TYPE_VISION
               for _, m in rx)  # fmt: skip
    cov = np.array(rx[0][1].pose_covariance)
    assert cov[[0, 6, 11]] == pytest.approx([1e-6] * 3) and cov[[15, 18, 20]] == pytest.approx([2.5e-5] * 3)
    assert v.stats["vision_fused"] == len(rx) and v.stats["vision_zero_variance"] == 0
    heights = [frames.mocap_from_local_frd(np.array([m.x, m.y, m.z]), np.array(m.q))[0][2] for _, m in rx]
    assert 0.9 < max(heights) < 1.1  # hovered at 1 m: the FRD z (down) flips back to up


def test_px4_modes_and_thrust_setpoints_round_trip() -> None:
    for name in ("HOLD", "OFFBOARD", "LAND", "TAKEOFF", "POSCTL"):
        assert px4_mode_name(px4_custom_mode(name)) == name
    vp = default_loaded().vehicle
    cmd = CTBR(vp.hover_thrust_n, np.zeros(3))
    assert frames.normalized_to_thrust(frames.thrust_to_normalized(cmd.thrust_n, vp), vp) == pytest.approx(
        cmd.thrust_n
    )


def test_a_composite_scenario_lifts_off_against_its_downward_force_and_flies(
    port: int, tmp_path: Path, lockstep: Start
) -> None:
    """star_composite (3 m/s wind, 2 N down along body z) over MAVLink, 3 s: the sim-vehicle's
    ground holds it until its motors out-pull the weight and the force, then it flies the star
    (before: the liftoff reset the motors to hover thrust, the force put it back on the ground the
    next millisecond, and a flight at z = 0 throughout was 'completed')."""
    loaded, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "star_composite.yaml"), duration_s=3.0)
    v = lockstep(loaded, port)
    try:
        run = fly_mavlink(loaded, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()
    assert run.log is not None and run.log.exit_status.completed, run.log and run.log.error
    events = [e.what for e in v.events]
    assert events.count("liftoff") == 1, events[:20]
    assert run.backend["start_error_m"] < loaded.scenario.limits.max_start_error_m
    z = run.log.state[:, 2]
    assert z.min() > 0.4 and run.log.motor_thrusts_n.sum(axis=1).min() > loaded.vehicle.hover_thrust_n
    assert compute_metrics(run.log).mae_m < 0.6


def test_a_vehicle_that_cannot_lift_off_never_starts_the_scenario(port: int, tmp_path: Path, lockstep: Start) -> None:
    """30 N down on a 0.77 kg vehicle with 32 N of motors: it never leaves the ground; the run is
    NO_START with its start error, exit 1, in the terminal lines and report.md (before: 'completed
    the scenario', 'no crash')."""
    from harness.mavlink.backend import run_command

    loaded, overrides = apply_overrides(load_scenario(ROOT / "scenarios" / "hover.yaml"), duration_s=2.0)
    heavy = {"type": "body_force", "force_b_n": [0.0, 0.0, -30.0]}
    scn = loaded.scenario.model_validate({**loaded.scenario.model_dump(), "disturbances": [heavy]})
    loaded = loaded.model_copy(update={"scenario": scn})
    v = lockstep(loaded, port)
    try:
        code, lines = run_command(loaded, overrides, "heavy.yaml", tmp_path, "cpu", f"udpin://127.0.0.1:{port}",
                                  None, ["sampi"])  # fmt: skip
    finally:
        v.stop()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert code == 1 and summary["exit_status"] == "no_start" and not summary["passed"]
    assert "never reached the scenario's start point" in summary["exit_message"]
    assert "limits.max_start_error_m" in summary["exit_message"]
    assert any("never reached" in line for line in lines if isinstance(line, str)), lines
    assert "never reached the scenario's start point" in (tmp_path / "report.md").read_text()
    assert summary["mavlink"]["start_error_m"] > 0.9


def test_a_sim_vehicle_flying_other_disturbances_is_refused_and_another_trajectory_noted(
    port: int, lockstep: Start
) -> None:
    """Before: star_composite flown against a circle_wind sim-vehicle passed, unnamed."""
    served, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "circle_wind.yaml"), duration_s=1.0)
    asked, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "star_composite.yaml"), duration_s=1.0)
    v = lockstep(served, port)
    try:
        with pytest.raises(BackendError, match="flies scenario 'circle_wind' with other disturbances than"):
            fly_mavlink(asked, BackendOptions(connect=f"udpin://127.0.0.1:{port}"))
    finally:
        v.stop()
    assert v.stats["setpoints_accepted"] == 0 and not v.armed  # refused before anything flew
    p = free_port()
    nominal, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "circle_nominal.yaml"), duration_s=0.5)
    star, _ = apply_overrides(load_scenario(ROOT / "scenarios" / "star_nominal.yaml"), duration_s=0.5)
    said: list[str] = []
    v = lockstep(nominal, p)
    try:
        run = fly_mavlink(star, BackendOptions(connect=f"udpin://127.0.0.1:{p}", echo=said.append))
    finally:
        v.stop()
    assert run.backend["sim_vehicle"] == {"scenario": "circle_nominal", "differs_in": ["trajectory"]}
    assert len(said) == 1 and "another trajectory" in said[0]
