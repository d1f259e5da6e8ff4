"""The checks, as pure functions of what was measured: `judge(link, local, limits) -> [Check]`.

Each check has one name, one result (pass / warn / fail / skip: not judged here, with the
reason), the measured value, the limit, and what the operator does when it is not a pass. A
check judges one thing, so that one fault of the vehicle fails one check: the battery's SYS_STATUS
health bit is the battery check's, not the sensors'; the PX4 parameters of a non-PX4 autopilot
are decoded the way that autopilot encodes them, and only `autopilot` fails.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from harness.mavlink.link import mav
from harness.preflight.limits import PreflightLimits

S = mav
Status = Literal["pass", "warn", "fail", "skip"]
UINT16_MAX = 65535


@dataclass(frozen=True)
class Check:
    name: str
    status: Status
    value: str  # what was measured, for a person
    limit: str
    action: str  # what to do when it is not a pass
    data: dict[str, Any] = field(default_factory=dict)  # the measured numbers (JSON)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class LinkData:
    """What the link told in the measuring window (walls: time.monotonic(); times from the vehicle)."""

    connect: str
    autopilot: int
    vehicle_type: int
    system_id: int
    armed: bool
    mode: str
    heartbeat_walls: list[float]
    end_wall: float
    landed_state: int | None = None
    sys_status: dict[str, int] | None = None  # present, enabled, health, voltage_mv, remaining_pct
    battery: dict[str, Any] | None = None  # cells_mv (10,), remaining_pct
    estimator: dict[str, float] | None = None  # flags and the innovation test ratios
    state_requested_hz: float = 0.0
    state_accepted: bool = True  # SET_MESSAGE_INTERVAL answered ACCEPTED
    state_walls: list[float] = field(default_factory=list)  # ODOMETRY arrivals in the rate window
    state_times_us: list[int] = field(default_factory=list)  # their time_usec
    rate_window: tuple[float, float] = (0.0, 0.0)
    rtt_timesync_ms: list[float] = field(default_factory=list)
    rtt_ping_ms: list[float] = field(default_factory=list)
    seq_received: int = 0
    seq_lost: int = 0
    params: dict[str, float | int] = field(default_factory=dict)
    params_bytewise: bool = True
    version: str | None = None
    mocap: dict[str, Any] | None = None  # --mocap: received_hz, forwarded_hz, forward_delay_s, received
    estimate_offset_m: float | None = None  # at rest: |the vehicle's estimate - the mocap, or its ground truth|
    estimate_against: str | None = None  # "mocap" or "truth" (HIL_STATE_QUATERNION); None: nothing to compare

    @property
    def is_px4(self) -> bool:
        return self.autopilot == S.MAV_AUTOPILOT_PX4


@dataclass
class LocalData:
    """What this machine and the files say."""

    scenario: str | None  # the scenario file, None: not given
    scenario_error: str | None = None  # the flight cannot be built here (a missing extra, a device)
    vehicle: dict[str, Any] = field(default_factory=dict)  # VehicleParams.model_dump()
    hover_predicted: float | None = None  # MPC_THR_HOVER from the vehicle file
    thr_mdl_fac_predicted: float | None = None
    thrust_map_error: str | None = None
    thrust_needed_n: float | None = None  # peak |m (a_ref + g) + D (v_ref - wind)| (harness.feasibility)
    thrust_available_n: float | None = None  # 4 motors at full command
    extent_m: tuple[float, float] | None = None  # the trajectory's (max horizontal, max up) from home
    controller: str | None = None
    device: str = "cpu"
    control_period_ms: float | None = None
    step_ms: dict[str, float] | None = None  # median, p99, max, steps: the first timed window
    step_ms_again: dict[str, float] | None = None  # a second window, timed when only the first's p99 failed
    guidance: dict[str, Any] | None = None  # mode, rate_hz, solves_per_s, solve_ms, started, error
    disk_path: str = "."
    disk_free_mib: float | None = None
    mocap: bool = False
    twin: dict[str, Any] | None = None  # the twin flight (measure.twin_flight): rig, verdict, mae_m, failed


def _f(v: float | None, unit: str = "", digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}g}{(' ' + unit) if unit else ''}"


def _grade(value: float, warn: float, fail: float, higher_is_worse: bool = True) -> Status:
    if higher_is_worse:
        return "fail" if value > fail else "warn" if value > warn else "pass"
    return "fail" if value < fail else "warn" if value < warn else "pass"


# --- the link --------------------------------------------------------------------------------------


def heartbeat(d: LinkData, lim: PreflightLimits) -> Check:
    w = d.heartbeat_walls
    action = "check the cable / radio and the MAVLink instance on the flight controller (MAV_n_CONFIG, rate)"
    rate = (len(w) - 1) / (w[-1] - w[0]) if len(w) >= 2 and w[-1] > w[0] else math.nan
    age = d.end_wall - w[-1] if w else math.inf
    gaps = np.diff(w) if len(w) >= 2 else np.array([])
    max_gap = float(gaps.max()) if len(gaps) else math.nan
    data = {"count": len(w), "rate_hz": rate, "max_gap_s": max_gap, "last_age_s": age}
    value = f"{_f(rate, 'Hz')} ({len(w)} in {_f(w[-1] - w[0] if w else 0.0, 's')}), last {_f(age, 's')} ago"
    limit = f">= {lim.heartbeat_min_hz:g} Hz, last < 3 s ago"
    ok = len(w) >= 2 and rate >= lim.heartbeat_min_hz and age < 3.0
    return Check("heartbeat", "pass" if ok else "fail", value, limit, action, data)


def latency(d: LinkData, lim: PreflightLimits) -> Check:
    source, rtt = ("TIMESYNC", d.rtt_timesync_ms) if d.rtt_timesync_ms else ("PING", d.rtt_ping_ms)
    action = ("a slow link: use the wired / serial link (921600 baud), lower other streams, move closer to the "
              "access point; the controller's commands arrive that late")  # fmt: skip
    limit = f"median <= {lim.latency_warn_ms:g} ms (fail > {lim.latency_max_ms:g} ms)"
    if not rtt:
        return Check("latency", "fail", "no TIMESYNC or PING answer", limit, action, {"source": None})
    med, p95, mx = (float(np.percentile(rtt, q)) for q in (50, 95, 100))
    data = {"source": source, "samples": len(rtt), "median_ms": med, "p95_ms": p95, "max_ms": mx}
    value = f"{_f(med, 'ms')} median, {_f(p95, 'ms')} p95 ({source}, {len(rtt)})"
    return Check("latency", _grade(med, lim.latency_warn_ms, lim.latency_max_ms), value, limit, action, data)


def packet_loss(d: LinkData, lim: PreflightLimits) -> Check:
    total = d.seq_received + d.seq_lost
    pct = 100.0 * d.seq_lost / total if total else math.nan
    limit = f"<= {lim.loss_warn_pct:g} % (fail > {lim.loss_max_pct:g} %)"
    action = "a lossy link: check the radio / cable, the baud rate and the link's load (streams, other clients)"
    data = {"received": d.seq_received, "lost": d.seq_lost, "loss_pct": pct}
    if not total:
        return Check("packet_loss", "fail", "no messages", limit, action, data)
    value = f"{_f(pct, '%', 2)} ({d.seq_lost} sequence gaps of {total}: lost on the link, or never sent)"
    return Check("packet_loss", _grade(pct, lim.loss_warn_pct, lim.loss_max_pct), value, limit, action, data)


# --- the vehicle's state ---------------------------------------------------------------------------

AUTOPILOT_NAMES = {S.MAV_AUTOPILOT_PX4: "PX4", S.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot"}


def autopilot(d: LinkData, lim: PreflightLimits) -> Check:
    name = AUTOPILOT_NAMES.get(d.autopilot, f"MAV_AUTOPILOT {d.autopilot}")
    value = name + (f" {d.version}" if d.version else "") + f", system {d.system_id}"
    action = "connect to the PX4 flight controller (the backend speaks PX4's offboard protocol only)"
    return Check("autopilot", "pass" if d.is_px4 else "fail", value, "PX4", action,
                 {"autopilot": d.autopilot, "version": d.version, "type": d.vehicle_type})  # fmt: skip


def disarmed(d: LinkData, lim: PreflightLimits) -> Check:
    action = "disarm the vehicle (the run arms it itself, after the checks)"
    return Check("disarmed", "fail" if d.armed else "pass", "armed" if d.armed else "disarmed", "disarmed", action,
                 {"armed": d.armed})  # fmt: skip


LANDED = {0: "undefined", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}


def landed(d: LinkData, lim: PreflightLimits) -> Check:
    action = "land the vehicle and put it on its start spot"
    if d.landed_state is None:
        return Check("landed", "fail", "no EXTENDED_SYS_STATE", "on ground", action, {"landed_state": None})
    ok = d.landed_state == S.MAV_LANDED_STATE_ON_GROUND
    return Check("landed", "pass" if ok else "fail", LANDED.get(d.landed_state, str(d.landed_state)), "on ground",
                 action, {"landed_state": d.landed_state})  # fmt: skip


def mode(d: LinkData, lim: PreflightLimits) -> Check:
    action = "switch the vehicle out of OFFBOARD (e.g. to Hold / Position); the run enters OFFBOARD itself"
    if not d.is_px4:
        return Check("mode", "skip", "custom mode of a non-PX4 autopilot", "not OFFBOARD", action, {"mode": None})
    ok = d.mode != "OFFBOARD"
    return Check("mode", "pass" if ok else "fail", d.mode, "not OFFBOARD", action, {"mode": d.mode})


def _sensor_names(bits: int) -> list[str]:
    out = []
    for bit, entry in S.enums["MAV_SYS_STATUS_SENSOR"].items():
        if bits & bit and bit & (bit - 1) == 0:
            out.append(entry.name.removeprefix("MAV_SYS_STATUS_").removeprefix("SENSOR_").lower())
    return out


EST_REQUIRED = {
    "attitude": S.ESTIMATOR_ATTITUDE, "velocity_horiz": S.ESTIMATOR_VELOCITY_HORIZ,
    "velocity_vert": S.ESTIMATOR_VELOCITY_VERT, "pos_horiz_rel": S.ESTIMATOR_POS_HORIZ_REL,
    "pos_vert_abs": S.ESTIMATOR_POS_VERT_ABS,
}  # fmt: skip
EST_BAD = {"accel_error": S.ESTIMATOR_ACCEL_ERROR, "gps_glitch": S.ESTIMATOR_GPS_GLITCH}
RATIOS = ("vel_ratio", "pos_horiz_ratio", "pos_vert_ratio", "mag_ratio", "hagl_ratio", "tas_ratio")


def health(d: LinkData, lim: PreflightLimits) -> Check:
    """SYS_STATUS present & enabled & not healthy (the battery bit is the battery check's), the
    estimator's local position valid and its innovation test ratios below 1 (ESTIMATOR_STATUS)."""
    action = ("wait for the estimator to converge (mocap / vision received, EKF2_EV_*), calibrate the sensors in "
              "QGroundControl, read the vehicle's STATUSTEXT / pre-arm messages")  # fmt: skip
    limit = "all present & enabled healthy; local position valid; innovation ratios < 1"
    if d.sys_status is None:
        return Check("health", "fail", "no SYS_STATUS", limit, action, {})
    st = d.sys_status
    judged = st["present"] & st["enabled"] & ~S.MAV_SYS_STATUS_SENSOR_BATTERY
    bad = _sensor_names(judged & ~st["health"])
    problems = [f"unhealthy: {', '.join(bad)}"] if bad else []
    data: dict[str, Any] = {"unhealthy": bad, "estimator": d.estimator}
    if d.estimator is not None:
        flags = int(d.estimator["flags"])
        missing = [n for n, b in EST_REQUIRED.items() if not flags & b]
        errors = [n for n, b in EST_BAD.items() if flags & b]
        high = {r: d.estimator[r] for r in RATIOS if d.estimator.get(r, 0.0) >= 1.0}
        unknown = [r for r in RATIOS if not math.isfinite(d.estimator.get(r, 0.0))]
        if missing:
            problems.append(f"estimate not valid: {', '.join(missing)}")
        if errors:
            problems.append(f"estimator flags {', '.join(errors)}")
        if high:
            problems.append("innovations rejected: " + ", ".join(f"{k} {v:.2f}" for k, v in high.items()))
        finite = [v for r in RATIOS if math.isfinite(v := d.estimator.get(r, 0.0))]
        tail = f"; innovation ratio max {max(finite, default=0.0):.2f}"
        if unknown:  # NaN compares false with 1: it would pass unseen
            tail += f"; not reported (NaN): {', '.join(unknown)}"
    else:
        unknown = []
        tail = "; no ESTIMATOR_STATUS (innovations not checked)"
    value = ("; ".join(problems) if problems else f"{len(_sensor_names(judged))} sensors healthy") + tail
    status: Status = "fail" if problems else "warn" if unknown else "pass"
    return Check("health", status, value, limit, action, data)


def cell_voltage_v(d: LinkData) -> tuple[float | None, int | None]:
    """(lowest cell voltage, cells) from BATTERY_STATUS (cell 0 alone holds the total when cells
    are not measured: divided by BAT1_N_CELLS), else SYS_STATUS's total / BAT1_N_CELLS."""
    n_cells = d.params.get("BAT1_N_CELLS")
    n = int(n_cells) if n_cells and n_cells > 0 else None
    if d.battery is not None:
        cells = [c for c in d.battery["cells_mv"] if c != UINT16_MAX]
        if len(cells) == 1 and n and n > 1:
            return cells[0] / 1000.0 / n, n
        if cells:
            return min(cells) / 1000.0, len(cells)
    if d.sys_status is not None and d.sys_status["voltage_mv"] > 0 and n:
        return d.sys_status["voltage_mv"] / 1000.0 / n, n
    return None, n


def battery(d: LinkData, lim: PreflightLimits) -> Check:
    action = "charge or swap the battery (check BAT1_N_CELLS and BAT1_V_CHARGED / V_EMPTY if the reading is wrong)"
    limit = (f">= {lim.battery_warn_pct:g} % (fail < {lim.battery_min_pct:g} %), cell >= {lim.cell_warn_v:g} V "
             f"(fail < {lim.cell_min_v:g} V)")  # fmt: skip
    cell_v, cells = cell_voltage_v(d)
    pct: float | None = None
    if d.battery is not None and d.battery["remaining_pct"] >= 0:
        pct = float(d.battery["remaining_pct"])
    elif d.sys_status is not None and d.sys_status["remaining_pct"] >= 0:
        pct = float(d.sys_status["remaining_pct"])
    data = {"remaining_pct": pct, "cell_v": cell_v, "cells": cells}
    if pct is None and cell_v is None:
        return Check("battery", "fail", "no battery reading", limit, action, data)
    grades = []
    if pct is not None:
        grades.append(_grade(pct, lim.battery_warn_pct, lim.battery_min_pct, higher_is_worse=False))
    if cell_v is not None:
        grades.append(_grade(cell_v, lim.cell_warn_v, lim.cell_min_v, higher_is_worse=False))
    status: Status = "fail" if "fail" in grades else "warn" if "warn" in grades else "pass"
    value = f"{_f(pct, '%')}, {_f(cell_v, 'V', 3)} per cell" + (f" ({cells}S)" if cells else "")
    return Check("battery", status, value, limit, action, data)


def state_rate(d: LinkData, lim: PreflightLimits) -> Check:
    """ODOMETRY messages received per second (whether or not their time advances: that is
    state_fresh's)."""
    need = lim.state_min_fraction * d.state_requested_hz
    limit = f">= {need:g} Hz ({lim.state_min_fraction:g} of {d.state_requested_hz:g} Hz requested)"
    action = ("the vehicle sends the state too slowly: raise the link's rate (MAV_n_RATE, baud), check the "
              "estimator / mocap input rate, stop other streams")  # fmt: skip
    w = d.state_walls
    t0, t1 = d.rate_window
    rate = (len(w) - 1) / (w[-1] - w[0]) if len(w) >= 2 and w[-1] > w[0] else 0.0
    rate = min(rate, len(w) / max(t1 - t0, 1e-9)) if len(w) >= 2 else 0.0  # a burst does not make a rate
    data = {"rate_hz": rate, "count": len(w), "window_s": t1 - t0, "requested_hz": d.state_requested_hz,
            "interval_accepted": d.state_accepted}  # fmt: skip
    value = f"{_f(rate, 'Hz')} ODOMETRY ({len(w)} in {t1 - t0:.2f} s)"
    if not d.state_accepted:
        value += "; SET_MESSAGE_INTERVAL not accepted"
    return Check("state_rate", "pass" if rate >= need else "fail", value, limit, action, data)


def state_fresh(d: LinkData, lim: PreflightLimits) -> Check:
    """The state's own time (ODOMETRY.time_usec) advances: the longest wait for a newer one, and
    how old the newest is when the window closes."""
    limit = f"a newer time_usec at least every {lim.state_max_gap_s:g} s"
    action = ("the estimate is frozen: check the estimator (EKF2 running, the mocap / vision input arriving, "
              "EKF2_EV_DELAY), then reboot the flight controller")  # fmt: skip
    t0, t1 = d.rate_window
    new_walls: list[float] = []
    last = -1
    for wall, t_us in zip(d.state_walls, d.state_times_us, strict=True):
        if t_us > last:
            new_walls.append(wall)
            last = t_us
    edges = [t0, *new_walls, t1]
    gap = float(np.max(np.diff(edges)))
    span_us = (d.state_times_us[-1] - d.state_times_us[0]) if d.state_times_us else 0
    data = {"max_gap_s": gap, "new_samples": len(new_walls), "samples": len(d.state_walls),
            "vehicle_span_s": span_us * 1e-6, "window_s": t1 - t0}  # fmt: skip
    if not d.state_walls:
        return Check("state_fresh", "fail", "no ODOMETRY", limit, action, data)
    value = f"longest wait {gap * 1e3:.0f} ms; {len(new_walls)} new of {len(d.state_walls)}"
    ok = len(new_walls) >= 2 and gap <= lim.state_max_gap_s
    return Check("state_fresh", "pass" if ok else "fail", value, limit, action, data)


def mocap(d: LinkData, lim: PreflightLimits, used: bool) -> Check:
    limit = f">= {lim.mocap_min_rate_hz:g} Hz in, 30-50 Hz forwarded, forwarding p99 <= {lim.mocap_forward_max_ms:g} ms"
    action = ("check the mocap bridge (its rate, the rigid body tracked, the UDP port) and the Jetson's load; the "
              "forwarded ODOMETRY feeds PX4's EKF2")  # fmt: skip
    if not used or d.mocap is None:
        return Check("mocap", "skip", "no --mocap", limit, action, {})
    m = d.mocap
    delays = np.asarray(m["forward_delay_s"], dtype=float) * 1e3
    p99 = float(np.percentile(delays, 99)) if len(delays) else math.nan
    rate_in, rate_out = float(m["received_hz"]), float(m["forwarded_hz"])
    data = {"received_hz": rate_in, "forwarded_hz": rate_out, "forward_p99_ms": p99, "received": m["received"]}
    value = f"{rate_in:.0f} Hz in, {rate_out:.0f} Hz forwarded, forwarding p99 {_f(p99, 'ms')}"
    ok = rate_in >= lim.mocap_min_rate_hz and 25.0 <= rate_out <= 55.0 and len(delays) > 0
    ok = ok and p99 <= lim.mocap_forward_max_ms
    return Check("mocap", "pass" if ok else "fail", value, limit, action, data)


def estimate(d: LinkData, lim: PreflightLimits) -> Check:
    """The vehicle's estimate at rest against the mocap (FAIL beyond estimate_max_m: the controller
    flies the estimate), or, without mocap, against its ground truth where it sends one (SITL's
    HIL_STATE_QUATERNION; a WARN: SIH's GPS estimate reads 0.3-0.8 m off at rest, a FAIL would refuse
    every SITL flight). Heights from the take-off point."""
    limit = f"<= {lim.estimate_max_m:g} m (against the mocap: fail; against the ground truth: warn)"
    action = ("with mocap: check EKF2_EV_CTRL / EKF2_HGT_REF and the mocap's frame and origin; without: the flight "
              "is judged on the truth, off the estimate by this much")  # fmt: skip
    if d.estimate_offset_m is None or d.estimate_against is None:
        return Check("estimate", "skip", "no mocap and no ground truth from the vehicle", limit, action, {})
    off = d.estimate_offset_m
    data = {"offset_m": off, "against": d.estimate_against}
    value = f"{_f(off, 'm')} from the {'mocap' if d.estimate_against == 'mocap' else 'ground truth'} at rest"
    bad = not (off <= lim.estimate_max_m)
    status: Status = ("fail" if d.estimate_against == "mocap" else "warn") if bad else "pass"
    return Check("estimate", status, value, limit, action, data)


# --- parameters --------------------------------------------------------------------------------------


def _param(d: LinkData, name: str) -> float | int | None:
    return d.params.get(name)


def _missing(check: str, param: str | None = None) -> Check:
    param = param or check
    return Check(check, "fail", f"{param} not read (no PARAM_VALUE)", "-",
                 f"read {param} in QGroundControl; check the link", {"value": None})  # fmt: skip


def com_of_loss_t(d: LinkData, lim: PreflightLimits) -> Check:
    v = _param(d, "COM_OF_LOSS_T")
    if v is None:
        return _missing("COM_OF_LOSS_T")
    ok = 0.0 < float(v) <= lim.of_loss_max_s
    action = f"set COM_OF_LOSS_T to 0.5 s (PX4 notices a dead offboard link that late; at most {lim.of_loss_max_s:g})"
    return Check("COM_OF_LOSS_T", "pass" if ok else "fail", f"{float(v):g} s", f"0 < t <= {lim.of_loss_max_s:g} s",
                 action, {"value": v})  # fmt: skip


OBL_ACTIONS = {0: "position", 1: "altitude", 2: "manual", 3: "return", 4: "land", 5: "hold", 6: "terminate",
               7: "disarm"}  # fmt: skip


def com_obl_rc_act(d: LinkData, lim: PreflightLimits) -> Check:
    v = _param(d, "COM_OBL_RC_ACT")
    if v is None:
        return _missing("COM_OBL_RC_ACT")
    a = int(v)
    status: Status = "pass" if a in (4, 5) else "warn" if a in (0, 1, 3) else "fail"
    action = "set COM_OBL_RC_ACT to 5 (hold) or 4 (land): the action on offboard loss without RC"
    return Check("COM_OBL_RC_ACT", status, f"{a} ({OBL_ACTIONS.get(a, 'unknown')})", "4 land or 5 hold", action,
                 {"value": a})  # fmt: skip


def com_rcl_except(d: LinkData, lim: PreflightLimits) -> Check:
    v = _param(d, "COM_RCL_EXCEPT")
    if v is None:
        return _missing("COM_RCL_EXCEPT")
    has = bool(int(v) & 4)
    if not lim.rcl_except_offboard:
        return Check("COM_RCL_EXCEPT", "skip", f"{int(v)}", "not required (rcl_except_offboard: false)", "-",
                     {"value": int(v)})  # fmt: skip
    action = ("set bit 2 (offboard) of COM_RCL_EXCEPT (value 4): PX4 v1.16 ignores an RC loss when no RC was there "
              "at arming (it held OFFBOARD 27 s without one), but an RC link there at arming and lost in flight "
              "ends OFFBOARD without it")  # fmt: skip
    value = f"{int(v)} (offboard bit {'set' if has else 'clear'})"
    return Check("COM_RCL_EXCEPT", "pass" if has else "warn", value, "offboard bit (4) set", action,
                 {"value": int(v)})  # fmt: skip


def ekf2_ev_ctrl(d: LinkData, lim: PreflightLimits, mocap_used: bool) -> Check:
    v = _param(d, "EKF2_EV_CTRL")
    if v is None:
        return _missing("EKF2_EV_CTRL")
    bits = int(v)
    names = [n for b, n in ((1, "hpos"), (2, "vpos"), (4, "vel"), (8, "yaw")) if bits & b]
    value = f"{bits} ({', '.join(names) or 'off'})"
    action = "set EKF2_EV_CTRL to 15 (vision position, velocity, yaw) and EKF2_HGT_REF to 3 (vision) for mocap"
    if not mocap_used:
        return Check("EKF2_EV_CTRL", "skip", value, "hpos + vpos when --mocap", action, {"value": bits})
    ok = bits & 3 == 3
    return Check("EKF2_EV_CTRL", "pass" if ok else "fail", value, "hpos + vpos (bits 0, 1)", action, {"value": bits})


def hover_thrust(d: LinkData, loc: LocalData, lim: PreflightLimits) -> Check:
    hov, fac = _param(d, "MPC_THR_HOVER"), _param(d, "THR_MDL_FAC")
    action = (f"set MPC_THR_HOVER to {_f(loc.hover_predicted, digits=3)} and THR_MDL_FAC to "
              f"{_f(loc.thr_mdl_fac_predicted, digits=3)} (from the vehicle file), or fix the vehicle file's mass / "
              f"thrust_map (the commands are converted with it)")  # fmt: skip
    limit = f"|hover - predicted| <= {lim.hover_tolerance:g}, |fac - predicted| <= {lim.thr_mdl_fac_tolerance:g}"
    if hov is None or fac is None:
        return _missing("hover_thrust", "MPC_THR_HOVER" if hov is None else "THR_MDL_FAC")
    data = {"MPC_THR_HOVER": hov, "THR_MDL_FAC": fac, "hover_predicted": loc.hover_predicted,
            "thr_mdl_fac_predicted": loc.thr_mdl_fac_predicted, "vehicle": loc.vehicle.get("name")}  # fmt: skip
    if loc.thrust_map_error or loc.hover_predicted is None or loc.thr_mdl_fac_predicted is None:
        return Check("hover_thrust", "fail", f"vehicle file: {loc.thrust_map_error}", limit, action, data)
    dh = abs(float(hov) - loc.hover_predicted)
    df = abs(float(fac) - loc.thr_mdl_fac_predicted)
    ok = dh <= lim.hover_tolerance and df <= lim.thr_mdl_fac_tolerance
    value = (f"MPC_THR_HOVER {float(hov):.3f} vs {loc.hover_predicted:.3f}, THR_MDL_FAC {float(fac):.3f} vs "
             f"{loc.thr_mdl_fac_predicted:.3f} ({loc.vehicle.get('name')})")  # fmt: skip
    return Check("hover_thrust", "pass" if ok else "fail", value, limit, action, data)


GF_ACTIONS = {0: "none", 1: "warning", 2: "hold", 3: "return", 4: "terminate", 5: "land"}


def geofence(d: LinkData, loc: LocalData, lim: PreflightLimits) -> Check:
    act, hor, ver = (_param(d, n) for n in ("GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"))
    if act is None or hor is None or ver is None:
        missing = "GF_ACTION" if act is None else "GF_MAX_HOR_DIST" if hor is None else "GF_MAX_VER_DIST"
        return _missing("geofence", missing)
    a, h, v = int(act), float(hor), float(ver)
    action = ("set GF_ACTION to 2 (hold) or 5 (land) and GF_MAX_HOR_DIST / GF_MAX_VER_DIST around the arena, "
              f"{lim.geofence_margin_m:g} m outside the trajectory (or move the trajectory inside)")  # fmt: skip
    problems: list[str] = []
    status: Status = "pass"
    if a == 0 or (h <= 0 and v <= 0):  # no action, or no fence
        status = "fail"
    elif a == 1 or h <= 0 or v <= 0:  # a warning only, or a fence on one axis
        status = "warn"
    data: dict[str, Any] = {"GF_ACTION": a, "GF_MAX_HOR_DIST": h, "GF_MAX_VER_DIST": v, "extent_m": loc.extent_m}
    value = f"action {a} ({GF_ACTIONS.get(a, '?')}), {h:g} m horizontal, {v:g} m up (0: none)"
    if loc.extent_m is not None:
        eh, ev = loc.extent_m
        value += f"; trajectory to {eh:.2f} m / {ev:.2f} m"
        m = lim.geofence_margin_m
        if h > 0 and eh + m > h:
            problems.append(f"{eh:.2f} m + {m:g} m margin is beyond GF_MAX_HOR_DIST")
            status = "fail"
        if v > 0 and ev + m > v:
            problems.append(f"{ev:.2f} m + {m:g} m margin is above GF_MAX_VER_DIST")
            status = "fail"
    if problems:
        value += "; " + "; ".join(problems)
    limit = f"action set, distances > 0, trajectory {lim.geofence_margin_m:g} m inside"
    return Check("geofence", status, value, limit, action, data)


# --- this machine and the files ----------------------------------------------------------------------


def scenario(loc: LocalData, lim: PreflightLimits) -> Check:
    if loc.scenario is None:
        return Check("scenario", "skip", "no --scenario", "valid, builds here", "-", {})
    action = "fix the scenario (or install the extra / pick the device it names)"
    if loc.scenario_error:
        return Check("scenario", "fail", loc.scenario_error, "valid, builds here", action, {"file": loc.scenario})
    return Check("scenario", "pass", f"{loc.scenario} valid, builds on {loc.device}", "valid, builds here", action,
                 {"file": loc.scenario})  # fmt: skip


def thrust_margin(loc: LocalData, lim: PreflightLimits) -> Check:
    limit = f"peak needed <= {lim.thrust_max_fraction:g} of the motors' total"
    action = ("the trajectory needs more thrust than the motors can give with margin: slow it down (period_s), "
              "or check the vehicle file's mass_kg, motor_thrust_max_n and thrust_map")  # fmt: skip
    if loc.thrust_needed_n is None or loc.thrust_available_n is None:
        return Check("thrust_margin", "skip", "no --scenario", limit, action, {})
    frac = loc.thrust_needed_n / loc.thrust_available_n
    data = {"needed_n": loc.thrust_needed_n, "available_n": loc.thrust_available_n, "fraction": frac,
            "mass_kg": loc.vehicle.get("mass_kg")}  # fmt: skip
    value = (f"{loc.thrust_needed_n:.2f} N of {loc.thrust_available_n:.2f} N ({100 * frac:.0f} %), "
             f"{loc.vehicle.get('mass_kg')} kg")  # fmt: skip
    return Check("thrust_margin", "pass" if frac <= lim.thrust_max_fraction else "fail", value, limit, action, data)


def step_window(times_ms: list[float] | Any) -> dict[str, float]:
    """The statistics of one timed window of controller steps (ms)."""
    ms = np.asarray(times_ms, dtype=float)
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max()),
            "steps": float(len(ms))}  # fmt: skip


def deadline_budget_ms(lim: PreflightLimits, control_period_ms: float) -> float:
    return lim.deadline_fraction * control_period_ms


def time_again(window: dict[str, float], budget_ms: float) -> bool:
    """Whether a second window is timed: when the p99 is over the budget but the median is well
    inside it. Three slow steps of 300 fail a p99, and one burst of the machine's load (another
    program, the OS) gives them to any controller; the controller's own cost shows in both windows."""
    return window["p99"] > budget_ms and window["median"] <= budget_ms


def controller_deadline(loc: LocalData, lim: PreflightLimits) -> Check:
    """The controller's step, judged on its p99 over `deadline_steps`; a p99 over the budget with
    the median inside it is judged on a second window (the controller fails only when both are
    over: a burst of the machine's load is not the controller's cost), a median over it fails."""
    if loc.step_ms is None or loc.control_period_ms is None:
        why = "no --scenario" if loc.scenario is None else "the controller could not be built"
        return Check("controller_deadline", "skip", why, "-", "-", {})
    budget = deadline_budget_ms(lim, loc.control_period_ms)
    first, again = loc.step_ms, loc.step_ms_again
    action = ("the controller is too slow on this machine: use the GPU (--device cuda:0), a smaller K / L, "
              "realtime guidance (its own process), or a quieter machine (close other programs)")  # fmt: skip
    limit = (f"p99 <= {budget:g} ms ({lim.deadline_fraction:g} of {loc.control_period_ms:g} ms); a p99 over it "
             "with the median inside is timed again, and fails only if again over")  # fmt: skip
    data: dict[str, Any] = {"controller": loc.controller, "device": loc.device, **first, "budget_ms": budget}

    def stats(w: dict[str, float]) -> str:
        return f"p99 {w['p99']:.2f} ms, median {w['median']:.2f} ms, max {w['max']:.2f} ms"

    head = f"{loc.controller} on {loc.device}: "
    if first["median"] > budget:
        status: Status = "fail"
        value = head + f"{stats(first)}: the median is over the budget (the controller's own cost)"
    elif first["p99"] <= budget:
        status, value = "pass", head + stats(first)
    elif again is None:
        status, value = "fail", head + f"{stats(first)} (not timed again)"
    else:
        data["again"] = again
        n = int(first.get("steps", 0))
        if again["p99"] <= budget:
            status = "pass"
            value = head + (f"{stats(again)} on a second {int(again.get('steps', 0))} steps; the first {n} had p99 "
                            f"{first['p99']:.2f} ms with a median {first['median']:.2f} ms: a burst of the machine's "
                            "load, not the controller's cost")  # fmt: skip
        else:
            status = "fail"
            value = head + (f"p99 over the budget in two windows: {stats(first)}, then {stats(again)} (slow steps "
                            "every time: the controller, or a machine that is never quiet)")  # fmt: skip
    return Check("controller_deadline", status, value, limit, action, data)


def guidance(loc: LocalData, lim: PreflightLimits) -> Check:
    g = loc.guidance
    if g is None:
        return Check("guidance", "skip", "no guidance" if loc.scenario else "no --scenario", "-", "-", {})
    action = ("the guidance NMPC does not keep its rate: check the `nmpc` extra (CasADi), lower nmpc_guidance.rate_hz, "
              "or free the CPU; in realtime mode its process must start within startup_grace_s")  # fmt: skip
    if g.get("error"):
        return Check("guidance", "fail", g["error"], "starts, solves at its rate", action, g)
    rate = float(g["rate_hz"])
    if g["mode"] == "realtime":
        need = lim.guidance_min_fraction * rate
        value = (f"realtime process: first plan after {g['start_s']:.2f} s, {g['solves_per_s']:.1f} solves/s, "
                 f"solve p99 {_f(g['solve_ms'].get('p99'), 'ms')}")  # fmt: skip
        ok = g["solves_per_s"] >= need and g["failures"] == 0
        return Check("guidance", "pass" if ok else "fail", value, f">= {need:g} solves/s, no failures", action, g)
    period_ms = 1e3 / rate
    p99 = g["solve_ms"].get("p99")
    where = "a worker process in lockstep" if str(g.get("functions", "")).startswith("in the worker") else "in the step"
    value = f"simtime ({where}): solve p99 {_f(p99, 'ms')}, {g['failures']} failures"
    ok = p99 is not None and p99 <= period_ms and g["failures"] == 0
    return Check("guidance", "pass" if ok else "fail", value, f"solve p99 <= {period_ms:g} ms, no failures", action, g)


def twin_flight(loc: LocalData, lim: PreflightLimits) -> Check:
    """The scenario flown in simulation behind this vehicle's measured loop (its state rate, grid
    and latency, the link's latency, the controller's step): a controller that does not survive
    this vehicle's loop fails here, before it flies it."""
    limit = "the scenario's gates, flown behind the measured delays"
    action = ("a controller that does not survive this loop: a faster link (a higher state rate, less latency), delay "
              "compensation (rig.compensation), the GPU for the step, or another controller")  # fmt: skip
    t = loc.twin
    if t is None:
        return Check("twin_flight", "skip", "no --scenario", limit, action, {})
    rig = t.get("rig", {})
    st, cm = rig.get("state", {}), rig.get("command", {})
    flew = (f"state {st.get('latency_s', 0) * 1e3:.1f} ms late at {st.get('rate_hz', 0):g} Hz (grid "
            f"{st.get('grid_s', 0) * 1e3:g} ms), command {(cm.get('compute_s', 0) + cm.get('latency_s', 0)) * 1e3:.1f}"
            " ms late")  # fmt: skip
    if "error" in t:
        return Check("twin_flight", "fail", f"not flown: {t['error']}", limit, action, t)
    value = f"{t['verdict']}: MAE {t['mae_m']:.4f} m over {t['duration_s']:g} s, {flew}"
    if t["failed"]:
        value += "; failed: " + ", ".join(t["failed"])
    return Check("twin_flight", "pass" if t["passed"] else "fail", value, limit, action, t)


def disk(loc: LocalData, lim: PreflightLimits) -> Check:
    action = f"free space on the disk of {loc.disk_path} (old reports/runs), or write the logs elsewhere (--out)"
    limit = f">= {lim.disk_warn_mib:g} MiB (fail < {lim.disk_min_mib:g} MiB)"
    if loc.disk_free_mib is None:
        return Check("disk", "fail", f"cannot stat {loc.disk_path}", limit, action, {})
    status = _grade(loc.disk_free_mib, lim.disk_warn_mib, lim.disk_min_mib, higher_is_worse=False)
    return Check("disk", status, f"{loc.disk_free_mib:.0f} MiB free at {loc.disk_path}", limit, action,
                 {"free_mib": loc.disk_free_mib, "path": loc.disk_path})  # fmt: skip


def judge(d: LinkData, loc: LocalData, lim: PreflightLimits) -> list[Check]:
    """Every check, in the report's order."""
    return [
        heartbeat(d, lim), latency(d, lim), packet_loss(d, lim),
        autopilot(d, lim), disarmed(d, lim), landed(d, lim), mode(d, lim),
        health(d, lim), battery(d, lim),
        state_rate(d, lim), state_fresh(d, lim), mocap(d, lim, loc.mocap), estimate(d, lim),
        com_of_loss_t(d, lim), com_obl_rc_act(d, lim), com_rcl_except(d, lim), ekf2_ev_ctrl(d, lim, loc.mocap),
        hover_thrust(d, loc, lim), geofence(d, loc, lim),
        scenario(loc, lim), thrust_margin(loc, lim), controller_deadline(loc, lim), guidance(loc, lim),
        twin_flight(loc, lim), disk(loc, lim),
    ]  # fmt: skip


CHECK_NAMES = (
    "heartbeat", "latency", "packet_loss", "autopilot", "disarmed", "landed", "mode", "health", "battery",
    "state_rate", "state_fresh", "mocap", "estimate", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RCL_EXCEPT",
    "EKF2_EV_CTRL", "hover_thrust", "geofence", "scenario", "thrust_margin", "controller_deadline", "guidance",
    "twin_flight", "disk",
)  # fmt: skip
