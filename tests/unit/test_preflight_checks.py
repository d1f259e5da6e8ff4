"""The preflight's checks as pure functions of what was measured: each threshold on both sides,
the battery's cell-0-holds-the-total rule, sequence-number loss across the wrap, the battery bit
left to the battery check, the geofence margin, the hover thrust predicted from the vehicle file."""

from __future__ import annotations

import time
import types
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("pymavlink")

from harness.mavlink import frames
from harness.mavlink.link import mav
from harness.preflight import checks as ck
from harness.preflight import load_limits
from harness.preflight.limits import PreflightLimits
from harness.preflight.measure import _Tap
from harness.preflight.report import markdown
from harness.record.report import _preflight_line
from harness.scenario_io import ScenarioError, load_vehicle

LIM = PreflightLimits()
ROOT = Path(__file__).resolve().parents[2]
GOOD_PARAMS = {"COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 5, "COM_RCL_EXCEPT": 4, "EKF2_EV_CTRL": 15,
               "MPC_THR_HOVER": 0.2367, "THR_MDL_FAC": 0.0, "GF_ACTION": 2, "GF_MAX_HOR_DIST": 10.0,
               "GF_MAX_VER_DIST": 5.0, "BAT1_N_CELLS": 4}  # fmt: skip


def link(**kw: Any) -> ck.LinkData:
    base = ck.LinkData(connect="udpin://127.0.0.1:1", autopilot=mav.MAV_AUTOPILOT_PX4, vehicle_type=2, system_id=1,
                       armed=False, mode="HOLD", heartbeat_walls=[0.0, 1.0, 2.0], end_wall=2.2,
                       params=dict(GOOD_PARAMS))  # fmt: skip
    return replace(base, **kw)


def local(**kw: Any) -> ck.LocalData:
    vp = load_vehicle("table1")
    base = ck.LocalData(scenario="s.yaml", vehicle=vp.model_dump(), hover_predicted=frames.hover_thrust_normalized(vp),
                        thr_mdl_fac_predicted=frames.thr_mdl_fac(vp), extent_m=(1.0, 1.0))  # fmt: skip
    return replace(base, **kw)


def test_battery_warns_below_40_percent_fails_below_the_bound_and_reads_a_total_in_cell_0() -> None:
    def bat(pct: int, cells: list[int]) -> ck.Check:
        return ck.battery(link(battery={"cells_mv": cells + [65535] * (10 - len(cells)), "remaining_pct": pct}), LIM)

    assert bat(90, [4100] * 4).status == "pass"
    assert bat(39, [4100] * 4).status == "warn"  # QGroundControl's default warning
    assert bat(24, [4100] * 4).status == "fail"
    assert bat(90, [4100, 4100, 3450, 4100]).status == "fail"  # the lowest cell judges
    total = bat(90, [16600])  # cells not measured: cell 0 holds the total, divided by BAT1_N_CELLS
    assert total.status == "pass" and total.data["cell_v"] == pytest.approx(4.15)
    assert bat(90, [14400]).status == "warn"  # 3.6 V per cell
    assert ck.battery(link(), LIM).status == "fail"  # no reading at all


def test_latency_prefers_timesync_and_grades_the_median() -> None:
    assert ck.latency(link(rtt_timesync_ms=[1.0, 2.0, 90.0], rtt_ping_ms=[80.0]), LIM).status == "pass"
    assert ck.latency(link(rtt_ping_ms=[30.0, 31.0]), LIM).status == "warn"
    assert ck.latency(link(rtt_ping_ms=[151.0]), LIM).status == "fail"
    assert ck.latency(link(), LIM).status == "fail"


class Msg:
    def __init__(self, seq: int, name: str = "ATTITUDE", sysid: int = 1, comp: int = 1) -> None:
        self.seq, self.name, self.sysid, self.comp = seq, name, sysid, comp

    def get_seq(self) -> int:
        return self.seq

    def get_type(self) -> str:
        return self.name

    def get_srcSystem(self) -> int:
        return self.sysid

    def get_srcComponent(self) -> int:
        return self.comp


def test_packet_loss_counts_sequence_gaps_across_the_wrap_per_component() -> None:
    tap = _Tap(system_id=1, own_system=245)
    for s in (253, 254, 255, 0, 1, 3, 4, 4, 6):  # 2 and 5 lost; 4 repeated
        tap(Msg(s), 0.0)
    for s in (10, 11, 12):  # another component of the same system has its own counter
        tap(Msg(s, comp=2), 0.0)
    tap(Msg(99, sysid=7), 0.0)  # another system: not the vehicle's
    assert (tap.lost, tap.received) == (2, 12)
    d = link(seq_received=tap.received, seq_lost=tap.lost)
    assert ck.packet_loss(d, LIM).status == "fail"  # 2 of 14 = 14 %
    assert ck.packet_loss(link(seq_received=995, seq_lost=5), LIM).status == "pass"
    # PX4 v1.16 SITL skips 0.3-1.7 % of its own sequence numbers on localhost: not a warning
    assert ck.packet_loss(link(seq_received=983, seq_lost=17), LIM).status == "pass"
    assert ck.packet_loss(link(seq_received=970, seq_lost=30), LIM).status == "warn"


def test_the_state_stream_is_at_rate_and_fresh_as_two_checks() -> None:
    walls = [0.2 + 0.01 * k for k in range(100)]
    times = [10_000 * k for k in range(100)]
    ok = link(state_requested_hz=100.0, state_walls=walls, state_times_us=times, rate_window=(0.2, 1.2))
    assert ck.state_rate(ok, LIM).status == "pass" and ck.state_fresh(ok, LIM).status == "pass"
    frozen = replace(ok, state_times_us=[5] * 100)  # at rate, but the estimate does not advance
    assert ck.state_rate(frozen, LIM).status == "pass" and ck.state_fresh(frozen, LIM).status == "fail"
    slow = replace(ok, state_walls=walls[::5], state_times_us=times[::5])  # 20 Hz, advancing
    assert ck.state_rate(slow, LIM).status == "fail" and ck.state_fresh(slow, LIM).status == "pass"
    late = replace(ok, state_walls=walls[:60], state_times_us=times[:60])  # stops 0.4 s before the end
    assert ck.state_fresh(late, LIM).status == "fail"


def test_health_leaves_the_battery_bit_to_the_battery_check() -> None:
    present = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_BATTERY | mav.MAV_SYS_STATUS_AHRS
    st = {"present": present, "enabled": present, "voltage_mv": 16000, "remaining_pct": 15}
    no_battery = link(sys_status={**st, "health": present & ~mav.MAV_SYS_STATUS_SENSOR_BATTERY})
    assert ck.health(no_battery, LIM).status == "pass"
    no_gyro = link(sys_status={**st, "health": present & ~mav.MAV_SYS_STATUS_SENSOR_3D_GYRO})
    c = ck.health(no_gyro, LIM)
    assert c.status == "fail" and "3d_gyro" in c.value
    good_flags = sum(ck.EST_REQUIRED.values())
    est = {"flags": float(good_flags), **{r: 0.1 for r in ck.RATIOS}}
    assert ck.health(replace(no_battery, estimator=est), LIM).status == "pass"
    assert ck.health(replace(no_battery, estimator={**est, "pos_horiz_ratio": 1.2}), LIM).status == "fail"
    no_pos = {**est, "flags": float(good_flags & ~mav.ESTIMATOR_POS_HORIZ_REL)}
    assert ck.health(replace(no_battery, estimator=no_pos), LIM).status == "fail"
    assert ck.health(link(), LIM).status == "fail"  # no SYS_STATUS
    nan = ck.health(replace(no_battery, estimator={**est, "mag_ratio": float("nan")}), LIM)
    assert nan.status == "warn" and "not reported (NaN): mag_ratio" in nan.value  # NaN >= 1 is False: unseen


def test_parameters_are_judged_one_check_each() -> None:
    assert ck.com_of_loss_t(link(), LIM).status == "pass"
    assert ck.com_of_loss_t(link(params={**GOOD_PARAMS, "COM_OF_LOSS_T": 10.0}), LIM).status == "fail"
    for action, want in ((4, "pass"), (5, "pass"), (3, "warn"), (2, "fail"), (7, "fail")):
        assert ck.com_obl_rc_act(link(params={**GOOD_PARAMS, "COM_OBL_RC_ACT": action}), LIM).status == want
    # PX4 v1.16 ignores an RC loss when no RC was there at arming: a warning that says so, not a refusal
    no_bit = ck.com_rcl_except(link(params={**GOOD_PARAMS, "COM_RCL_EXCEPT": 3}), LIM)
    assert no_bit.status == "warn" and "no RC was there at arming" in no_bit.action
    no_ev = link(params={**GOOD_PARAMS, "EKF2_EV_CTRL": 4})
    assert ck.ekf2_ev_ctrl(no_ev, LIM, mocap_used=True).status == "fail"
    assert ck.ekf2_ev_ctrl(no_ev, LIM, mocap_used=False).status == "skip"
    missing = ck.com_of_loss_t(link(params={}), LIM)
    assert missing.status == "fail" and "not read" in missing.value


def test_the_estimate_at_rest_fails_against_the_mocap_and_warns_against_the_truth() -> None:
    assert ck.estimate(link(), LIM).status == "skip"
    assert ck.estimate(link(estimate_offset_m=0.02, estimate_against="mocap"), LIM).status == "pass"
    assert ck.estimate(link(estimate_offset_m=0.3, estimate_against="mocap"), LIM).status == "fail"
    gps = ck.estimate(link(estimate_offset_m=0.6, estimate_against="truth"), LIM)  # SIH's GPS at rest: 0.3-0.8 m
    assert gps.status == "warn" and "0.6 m from the ground truth" in gps.value
    assert ck.estimate(link(estimate_offset_m=float("nan"), estimate_against="truth"), LIM).status == "warn"


def test_hover_thrust_is_predicted_from_the_vehicle_file() -> None:
    assert ck.hover_thrust(link(), local(), LIM).status == "pass"
    sih = load_vehicle("px4_sih")  # 0.49: the SIH's PX4 with our Table I file is a mismatch
    c = ck.hover_thrust(link(), local(hover_predicted=frames.hover_thrust_normalized(sih)), LIM)
    assert c.status == "fail" and "0.490" in c.value


def test_the_geofence_must_be_set_and_hold_the_trajectory_with_its_margin() -> None:
    assert ck.geofence(link(), local(extent_m=(8.9, 1.0)), LIM).status == "pass"
    assert ck.geofence(link(), local(extent_m=(9.5, 1.0)), LIM).status == "fail"  # inside, but not by 1 m
    assert ck.geofence(link(), local(extent_m=(1.0, 4.5)), LIM).status == "fail"
    assert ck.geofence(link(params={**GOOD_PARAMS, "GF_ACTION": 1}), local(), LIM).status == "warn"
    off = {**GOOD_PARAMS, "GF_ACTION": 0, "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0}
    assert ck.geofence(link(params=off), local(), LIM).status == "fail"
    assert ck.geofence(link(params={**GOOD_PARAMS, "GF_MAX_VER_DIST": 0.0}), local(), LIM).status == "warn"


def test_thrust_margin_and_deadline_compare_with_their_limits() -> None:
    assert ck.thrust_margin(local(thrust_needed_n=20.0, thrust_available_n=32.0), LIM).status == "pass"
    assert ck.thrust_margin(local(thrust_needed_n=28.0, thrust_available_n=32.0), LIM).status == "fail"
    fast = local(controller="px4_pid", control_period_ms=10.0, step_ms={"median": 0.3, "p99": 4.9, "max": 6.0})
    assert ck.controller_deadline(fast, LIM).status == "pass"
    slow = replace(fast, step_ms={"median": 3.0, "p99": 5.1, "max": 6.0})
    assert ck.controller_deadline(slow, LIM).status == "fail"
    assert ck.controller_deadline(local(scenario=None), LIM).status == "skip"


def _series(spikes: int, fast_ms: float = 0.12, spike_ms: float = 8.3, n: int = 300) -> list[float]:
    """A px4_pid timing window: `fast_ms` steps, `spikes` of them in one burst at `spike_ms`
    (the machine's load for a moment: 3 of 300 over the budget fail a p99)."""
    return [spike_ms if 100 <= i < 100 + spikes else fast_ms for i in range(n)]


def test_one_burst_of_the_machines_load_does_not_fail_the_controller_deadline() -> None:
    burst, quiet = ck.step_window(_series(4)), ck.step_window(_series(0))
    assert burst["p99"] > 5.0 and burst["median"] == pytest.approx(0.12)  # one window: the p99 fails
    assert ck.time_again(burst, 5.0) and not ck.time_again(quiet, 5.0)
    fast = local(controller="px4_pid", control_period_ms=10.0, step_ms=burst, step_ms_again=quiet)
    c = ck.controller_deadline(fast, LIM)
    assert c.status == "pass" and "burst" in c.value and c.data["again"] == quiet
    assert ck.controller_deadline(replace(fast, step_ms_again=None), LIM).status == "fail"  # never timed again
    spiky = replace(fast, step_ms_again=ck.step_window(_series(5)))  # slow steps every time: the controller's
    c = ck.controller_deadline(spiky, LIM)
    assert c.status == "fail" and "two windows" in c.value
    slow = ck.step_window(_series(0, fast_ms=5.5))  # the median over the budget: no second window
    assert not ck.time_again(slow, 5.0)
    c = ck.controller_deadline(replace(fast, step_ms=slow, step_ms_again=None), LIM)
    assert c.status == "fail" and "median" in c.value


@pytest.mark.parametrize(("spikes", "timed_again"), [(4, True), (0, False)])
def test_the_deadline_is_timed_again_only_when_the_first_p99_failed(
    monkeypatch: pytest.MonkeyPatch, spikes: int, timed_again: bool
) -> None:
    """time_controller times a second window after a burst in the first (on a scripted clock:
    the controller's steps take what the series says), and judges on it."""
    import harness.flight
    from harness.preflight import measure
    from harness.scenario_io import load_scenario

    real_build = harness.flight.build
    durations = [0.1] * 30 + _series(spikes) + _series(0)  # warm-up, the first window, a second
    clock = {"s": 0.0, "steps": 0}

    def build(*a: Any, **kw: Any) -> Any:
        flight = real_build(*a, **kw)
        update = flight.controller.update

        def timed_update(*ua: Any, **ukw: Any) -> Any:
            clock["s"] += durations[int(clock["steps"])] / 1e3
            clock["steps"] += 1
            return update(*ua, **ukw)

        flight.controller.update = timed_update
        return flight

    fake_time = types.SimpleNamespace(perf_counter=lambda: clock["s"], monotonic=time.monotonic, sleep=time.sleep)
    monkeypatch.setattr(harness.flight, "build", build)
    monkeypatch.setattr(measure, "time", fake_time)
    loc = local(control_period_ms=10.0)
    measure.time_controller(load_scenario(ROOT / "scenarios" / "hover.yaml"), "cpu", LIM, loc)
    assert loc.step_ms is not None and (loc.step_ms_again is not None) == timed_again
    assert clock["steps"] == 30 + 300 + (300 if timed_again else 0)
    assert ck.controller_deadline(loc, LIM).status == "pass"


def test_a_non_px4_autopilot_fails_only_the_autopilot_check() -> None:
    d = link(autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert ck.autopilot(d, LIM).status == "fail" and ck.mode(d, LIM).status == "skip"
    assert ck.autopilot(link(), LIM).status == "pass"


def test_limits_files_are_validated_with_their_line(tmp_path: Path) -> None:
    f = tmp_path / "limits.yaml"
    f.write_text("battery_warn_pct: 50\nstate_min_fraction: 1.5\n")
    with pytest.raises(ScenarioError, match=r"limits.yaml:2: state_min_fraction"):
        load_limits(f)
    f.write_text("battery_warn_pct: 20\n")  # below battery_min_pct 25
    with pytest.raises(ScenarioError, match="battery_min_pct"):
        load_limits(f)
    f.write_text("battery_warn_pct: 50\nwindow_s: 3\n")
    assert load_limits(f, window_s=1.0).window_s == 1.0 and load_limits(f).battery_warn_pct == 50


def test_the_records_say_passed_or_forced() -> None:
    record = {"verdict": "FORCED", "forced": True, "failed": ["geofence"], "warned": [], "started_utc": "t",
              "duration_s": 1.0, "connect": "udpin://x:1", "scenario": None, "device": "cpu",
              "checks": [ck.Check("geofence", "fail", "a | b", "-", "fix it").as_dict()],
              "autopilot": {"autopilot": 12, "version": None}, "params": {"GF_ACTION": 0}, "vehicle": {"name": "v"},
              "limits": {}}  # fmt: skip
    md = markdown(record)
    assert "**Forced**" in md and "| geofence | FAIL | a \\| b | - | fix it |" in md
    assert _preflight_line({"preflight": {"passed": False, "failed": ["geofence"]}}) == (
        "Preflight FORCED (--force-preflight) past failed checks: geofence."
    )
    assert _preflight_line({"preflight": {"passed": True, "warned": []}}) == "Preflight passed."
    assert _preflight_line({}) is None
