"""A LogSeries as the harness's FlightLog, so that a real flight is judged by the same metrics,
gates and records as a simulated one.

The grid: uniform, at the command rate (the median rate of the rate setpoint, else the thrust
setpoint, else the position; rounded to the nearest of GRID_RATES_HZ; `rate_hz` overrides it).
Each state topic is read at its own rate and interpolated onto the grid: position, velocity and
body rates linearly, the attitude by normalized linear interpolation of sign-continuous
quaternions; setpoints, motors and modes are held (the last sample at or before each grid time).

The span judged: a segment of the log (the longest OFFBOARD one by default, else the armed span,
else the whole log), then only its rows that have a reference:

- the log's own setpoints (trajectory_setpoint, or vehicle_local_position_setpoint in older
  logs): a setpoint older than STALE_SETPOINT_S, or one leaving the position free (NaN), is no
  reference;
- a scenario's trajectory, its t = 0 at the OFFBOARD start (`align="offboard"`) or at a log time,
  plus `ref_offset_s`, advanced at `ref_speed` times the log's clock, over the scenario's duration.

The crash bounds are the scenario's limits (the default Limits without one); the floor is judged
only on a ground truth or with a scenario (a log's local frame knows no ground), and only once the
vehicle has risen LIFTOFF_M above it (one standing on the ground has not hit it). The first row
out of bounds ends the judged flight, as it would end `sampi run`'s. A scenario reference that
the segment does not cover to its end is a flight that did not happen as asked (aborted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.core import NX, POS, QUAT, RATE, VEL, Array, Constraints, ExitStatus, VehicleParams
from harness.flightlog import FlightLog
from harness.logs import LogError
from harness.logs.series import ARMING_ARMED, NAV_OFFBOARD, NAV_STATES, LogSeries, Signal
from harness.mavlink import frames
from harness.runner import check_crash
from harness.scenario import DEFAULT_GATES, Gates, GateSet, Limits
from harness.scenario_io import LoadedScenario
from harness.trajectories import make_trajectory

STALE_SETPOINT_S = 1.0
TIME_EPS_S = 1e-9  # log times within this are one time (a grid time computed in floats)
LIFTOFF_M = 0.05  # the floor is judged once the vehicle has risen this far above it
GRID_RATES_HZ = (10, 20, 25, 50, 100, 125, 200, 250, 500, 1000)
INTERPOLATION = ("position, velocity and body rates linear; attitude normalized linear (sign-continuous "
                 "quaternions); setpoints, motors, battery and modes held (zero-order)")  # fmt: skip


@dataclass(frozen=True)
class JudgeOptions:
    scenario: LoadedScenario | None = None
    segment: str = "auto"  # auto | offboard | offboard:N | armed | all | T0:T1 (log seconds)
    align: str = "offboard"  # with a scenario: offboard | a log time in seconds
    ref_offset_s: float = 0.0
    ref_speed: float = 1.0
    rate_hz: float | None = None
    vehicle: VehicleParams | None = None  # the thrust map: normalized commands -> newtons


@dataclass(frozen=True)
class Segment:
    kind: str  # offboard, armed, all, window
    t0_s: float
    t1_s: float
    index: int = 0  # the Nth OFFBOARD segment, 1-based

    @property
    def label(self) -> str:
        name = {"offboard": f"OFFBOARD segment {self.index}", "armed": "the armed span", "all": "the whole log",
                "window": "the window"}[self.kind]  # fmt: skip
        return f"{name}, log time {self.t0_s:.2f}-{self.t1_s:.2f} s"


@dataclass
class Judged:
    log: FlightLog
    gates: GateSet
    extra: dict[str, Any] = field(default_factory=dict)  # summary.json's log block and notes
    segment: Segment | None = None
    grid_t_s: Array | None = None  # (T,) the judged rows' log times


def mode_timeline(series: LogSeries) -> list[dict[str, Any]]:
    """Each change of (nav_state, armed): log time, the state's number and name, armed."""
    if series.nav_state is None:
        return []
    nav = series.nav_state.v[:, 0]
    arm = series.arming_state.v[:, 0] if series.arming_state is not None else np.full(len(nav), np.nan)
    out: list[dict[str, Any]] = []
    prev: tuple[float, float] | None = None
    for t, n, a in zip(series.nav_state.t_s, nav, arm, strict=True):
        if prev is None or (n, a) != prev:
            out.append({"t_s": round(float(t), 3), "nav_state": int(n), "mode": NAV_STATES.get(int(n), f"nav {int(n)}"),
                        "armed": bool(a == ARMING_ARMED)})  # fmt: skip
            prev = (n, a)
    return out


def _spans(t: Array, on: Array, t_end: float) -> list[tuple[float, float]]:
    """Spans [t_i, t_j) where `on` holds, from status samples t (n,) (each holds until the next)."""
    out = []
    start = None
    for ti, o in zip(t, on, strict=True):
        if o and start is None:
            start = float(ti)
        elif not o and start is not None:
            out.append((start, float(ti)))
            start = None
    if start is not None:
        out.append((start, t_end))
    return out


def offboard_segments(series: LogSeries) -> list[tuple[float, float]]:
    if series.nav_state is None:
        return []
    return _spans(series.nav_state.t_s, series.nav_state.v[:, 0] == NAV_OFFBOARD, series.t_end_s)


def armed_span(series: LogSeries) -> tuple[float, float] | None:
    if series.arming_state is None:
        return None
    spans = _spans(series.arming_state.t_s, series.arming_state.v[:, 0] == ARMING_ARMED, series.t_end_s)
    return (spans[0][0], spans[-1][1]) if spans else None


def choose_segment(series: LogSeries, spec: str) -> Segment:
    """The segment `spec` names (see JudgeOptions.segment). Raises LogError."""
    t_first = float(series.pos_w_m.t_s[0])
    whole = Segment("all", max(0.0, t_first), series.t_end_s)
    offs = offboard_segments(series)
    if spec in ("auto", "offboard") or spec.startswith("offboard:"):
        if offs:
            if spec.startswith("offboard:"):
                try:
                    n = int(spec.split(":", 1)[1])
                except ValueError:
                    raise LogError(f"--segment {spec}: offboard:N takes a number") from None
                if not 1 <= n <= len(offs):
                    raise LogError(f"--segment {spec}: the log has {len(offs)} OFFBOARD segment(s)")
                return Segment("offboard", *offs[n - 1], index=n)
            n = max(range(len(offs)), key=lambda i: offs[i][1] - offs[i][0]) + 1
            return Segment("offboard", *offs[n - 1], index=n)
        if spec != "auto":
            raise LogError(f"--segment {spec}: the log has no OFFBOARD segment (modes: {_modes_text(series)})")
        armed = armed_span(series)
        return Segment("armed", *armed) if armed else whole
    if spec == "armed":
        armed = armed_span(series)
        if armed is None:
            raise LogError(f"--segment armed: the log is never armed (modes: {_modes_text(series)})")
        return Segment("armed", *armed)
    if spec == "all":
        return whole
    a, sep, b = spec.partition(":")
    try:
        t0, t1 = float(a), float(b)
    except ValueError:
        raise LogError(f"--segment {spec}: must be auto, offboard, offboard:N, armed, all or T0:T1 (seconds)") from None
    if not sep or not t1 > t0:
        raise LogError(f"--segment {spec}: T0:T1 needs T1 > T0")
    return Segment("window", t0, t1)


def _modes_text(series: LogSeries) -> str:
    tl = mode_timeline(series)
    if not tl:
        return "the log has no vehicle_status"
    return ", ".join(f"{e['t_s']:.1f} s {e['mode']}{' armed' if e['armed'] else ''}" for e in tl[:12])


def grid_rate_hz(series: LogSeries, rate_hz: float | None) -> tuple[float, str]:
    """The grid's rate and where it came from."""
    if rate_hz is not None:
        return float(rate_hz), "--rate"
    sig = series.command_signal() or series.pos_w_m
    measured = sig.median_rate_hz()
    if not math.isfinite(measured):
        measured = series.pos_w_m.median_rate_hz()
    nice = min(GRID_RATES_HZ, key=lambda r: abs(math.log(r / measured)))
    return float(nice), f"{sig.source.split()[0]} at {measured:.1f} Hz (median)"


def state_on_grid(series: LogSeries, t: Array) -> Array:
    """The 13-state (m, nx) at log times t (m,)."""
    x = np.full((len(t), NX), np.nan)
    x[:, POS] = series.pos_w_m.interp(t)
    x[:, VEL] = series.vel_w_mps.interp(t)
    x[:, QUAT] = series.q_wb.quat_interp(t)
    x[:, RATE] = series.rate_b_radps.interp(t) if series.rate_b_radps is not None else 0.0
    return x


def thrust_n(series: LogSeries, t: Array, vehicle: VehicleParams | None) -> Array:
    """The commanded collective thrust (m,), N: a run's as recorded; a ULog's normalized command
    through the vehicle's thrust map (NaN without one)."""
    if series.thrust_sp_n is not None:
        return series.thrust_sp_n.hold(t)[:, 0]
    if series.thrust_sp_norm is None or vehicle is None:
        return np.full(len(t), np.nan)
    return frames.normalized_to_thrust_n(series.thrust_sp_norm.hold(t)[:, 0], vehicle)


def motors_n(series: LogSeries, t: Array, vehicle: VehicleParams | None) -> Array:
    """The four motor thrusts (m, 4), N (a ULog's normalized commands through the thrust map)."""
    if series.motors_n is not None:
        return series.motors_n.hold(t)
    if series.motors_norm is None or vehicle is None:
        return np.full((len(t), 4), np.nan)
    u = series.motors_norm.hold(t)
    return np.where(np.isfinite(u), vehicle.thrust_from_command(np.nan_to_num(u)), np.nan)


def judge_series(series: LogSeries, opt: JudgeOptions) -> Judged:
    """The FlightLog of the judged rows, the gates, and summary.json's extra fields. Raises
    LogError when nothing can be judged."""
    seg = choose_segment(series, opt.segment)
    rate, rate_from = grid_rate_hz(series, opt.rate_hz)
    if not rate > 0:
        raise LogError(f"--rate {opt.rate_hz}: must be > 0")
    dt = 1.0 / rate
    n = math.floor((seg.t1_s - seg.t0_s) / dt - 1e-9) + 1
    t_grid = seg.t0_s + dt * np.arange(max(n, 0))
    t_grid = t_grid[(t_grid >= series.pos_w_m.t_s[0] - TIME_EPS_S) & (t_grid <= series.pos_w_m.t_s[-1] + TIME_EPS_S)]
    scn = opt.scenario
    notes: list[str] = []
    block: dict[str, Any] = {}
    planned: float
    if scn is not None:
        s = scn.scenario
        if opt.ref_speed <= 0:
            raise LogError(f"--ref-speed {opt.ref_speed}: must be > 0")
        t_align = _align_time(series, seg, opt.align) + opt.ref_offset_s
        tau = (t_grid - t_align) * opt.ref_speed
        keep = (tau >= -1e-9) & (tau < s.duration_s - 1e-9)
        traj = make_trajectory(s.trajectory)
        ref_pos = np.full((len(t_grid), 3), np.nan)
        ref_vel = np.full((len(t_grid), 3), np.nan)
        for row in np.flatnonzero(keep).tolist():
            p, v, _ = traj.pos_vel_acc(float(tau[row]))
            ref_pos[row], ref_vel[row] = p, v * opt.ref_speed
        reference = (f"scenario {s.name} ({scn.path}), t = 0 at log time {t_align:.3f} s "
                     f"({opt.align if opt.align == 'offboard' else 'given'}"
                     f"{f' + {opt.ref_offset_s:g} s' if opt.ref_offset_s else ''}), advanced at {opt.ref_speed:g}x "
                     "the log's clock")  # fmt: skip
        t0_log = t_align
        planned = s.duration_s / opt.ref_speed
        limits = s.limits
        constraints = s.constraints  # judged as a flight's (harness.metrics.violations)
        gates = s.gates_for()
        name = s.name
        block["scenario_time_s"] = [float(tau[keep][0]), float(tau[keep][-1])] if keep.any() else None
    else:
        if series.pos_sp_w_m is None:
            raise LogError(f"{series.source}: the log has no position setpoint (trajectory_setpoint or "
                           "vehicle_local_position_setpoint) to judge against: pass --scenario F")  # fmt: skip
        ref_pos = _within(series.pos_sp_w_m, seg).hold(t_grid, STALE_SETPOINT_S)
        ref_vel = _within(series.vel_sp_w_mps, seg).hold(t_grid, STALE_SETPOINT_S) if series.vel_sp_w_mps is not None \
            else np.full_like(ref_pos, np.nan)  # fmt: skip
        keep = np.all(np.isfinite(ref_pos), axis=1)
        reference = (f"the log's own setpoints ({series.pos_sp_w_m.source}; held, none older than "
                     f"{STALE_SETPOINT_S:g} s, none from before the segment, none leaving the position "
                     "free)")  # fmt: skip
        t0_log = seg.t0_s
        planned = float(len(t_grid) * dt)
        limits = Limits()
        constraints = Constraints()
        gates = GateSet(DEFAULT_GATES, Gates())
        name = _stem(series.source)
    if keep.sum() < 2:
        if scn is None:
            why = (f"no position setpoint ({series.pos_sp_w_m.source.split()[0] if series.pos_sp_w_m else '-'}) was "
                   "logged in it (a vehicle flown "
                   "by body rates in OFFBOARD has none): pass --scenario F, or --segment armed / all")  # fmt: skip
        else:
            why = "the scenario's time does not fall in it (see --align, --ref-offset)"
        raise LogError(f"{series.source}: nothing to judge in {seg.label}: {why}")
    judged_on_truth = series.state_source.startswith("ground truth")
    if not (judged_on_truth or scn is not None):
        limits = limits.model_copy(update={"floor_m": -math.inf})
        notes.append("the floor is not judged: a log's local frame knows no ground (judge on a ground truth or "
                     "pass --scenario)")  # fmt: skip
    idx = np.flatnonzero(keep)
    t = t_grid[idx]
    x = state_on_grid(series, t)
    finite = np.isfinite(x).all(axis=1)  # a row past one topic's last sample is missing, not diverged
    if not finite.all():
        notes.append(f"{int((~finite).sum())} rows left out: a state topic has no samples around them")
        idx, t, x = idx[finite], t[finite], x[finite]
    ref_pos, ref_vel = ref_pos[idx], ref_vel[idx]
    status = ExitStatus.COMPLETED
    end: int = len(t)
    t_crash = math.nan
    floor = _floor_judged(series, t, x, limits.floor_m)
    if math.isfinite(limits.floor_m) and not floor.all():
        notes.append(f"the floor is judged on {int(floor.sum())} of {len(t)} rows: once the vehicle has risen "
                     f"{LIFTOFF_M:g} m above it, while armed and in no landing mode (standing on the ground or "
                     "landing is no crash)")  # fmt: skip
    no_floor = limits.model_copy(update={"floor_m": -math.inf})
    for i in range(len(t)):
        crash = check_crash(x[i], ref_pos[i], limits if floor[i] else no_floor)
        if crash is not None:
            status, end, t_crash = crash, i, float(t[i])
            notes.append(f"{crash.value} at log time {t[i]:.2f} s (judged on the {series.state_source.split(' (')[0]}):"
                         f" `sampi run` would have ended the flight there; the judged rows end there, the log "
                         f"goes on to {seg.t1_s:.2f} s")  # fmt: skip
            break
    if status is ExitStatus.COMPLETED and scn is not None and block.get("scenario_time_s"):
        covered = block["scenario_time_s"][1] + dt * opt.ref_speed
        if covered < scn.scenario.duration_s - 1e-6:
            status = ExitStatus.ABORTED
            end = len(t)
            notes.append(f"{seg.label} ends at scenario time {covered:.2f} s of {scn.scenario.duration_s:g} s: the "
                         "flight did not happen as asked")  # fmt: skip
    sel = slice(0, end)
    t, x, ref_pos, ref_vel = t[sel], x[sel], ref_pos[sel], ref_vel[sel]
    vehicle = opt.vehicle
    telemetry: dict[str, Array] = {}
    if series.thrust_sp_norm is not None:
        telemetry["thrust_cmd_norm"] = series.thrust_sp_norm.hold(t)[:, 0]
    if series.motors_norm is not None:
        m = series.motors_norm.hold(t)
        for j in range(4):
            telemetry[f"m{j + 1}_norm"] = m[:, j]
    if series.battery is not None:
        b = series.battery.hold(t)
        telemetry["battery_v"], telemetry["battery_remaining"] = b[:, 0], b[:, 1]
    if series.nav_state is not None:
        telemetry["nav_state"] = series.nav_state.hold(t)[:, 0]
    if series.estimate_pos_w_m is not None:
        telemetry["estimate_error_m"] = np.linalg.norm(series.estimate_pos_w_m.interp(t) - x[:, POS], axis=1)
    body = series.rate_sp_b_radps.hold(t) if series.rate_sp_b_radps is not None else np.full((len(t), 3), np.nan)
    log = FlightLog(
        scenario=name,
        controller=_modes_flown(series, t),
        plant=_plant_name(series),
        seed=0,  # a flight's noise is its own: no seed
        control_dt_s=dt,
        t_s=t - t0_log,
        state=x,
        ref_pos_w_m=ref_pos,
        ref_vel_w_mps=ref_vel,
        thrust_cmd_n=thrust_n(series, t, vehicle),
        body_cmd=body,
        command_kind="ctbr",
        motor_thrusts_n=motors_n(series, t, vehicle),
        step_ms=np.full(len(t), np.nan),
        telemetry=telemetry,
        controller_info={"segment": seg.label},
        plant_info={"type": series.kind, "vehicle": vehicle.name if vehicle else "-", "model_vehicle": "-",
                    "source": series.source},
        exit_status=status,
        exit_t_s=float(t_crash - t0_log) if status.crashed else (float(t[-1] - t0_log + dt) if len(t) else 0.0),
        planned_s=planned,
        constraints=constraints,
    )
    if vehicle is None and series.kind == "ulog":
        notes.append("thrust and motors in newtons need a thrust map: pass --vehicle V (the normalized commands are "
                     "in the telemetry)")  # fmt: skip
    block.update({
        "file": series.source,
        "state": series.state_source,
        "reference": reference,
        "segment": {"kind": seg.kind, "index": seg.index, "t0_s": seg.t0_s, "t1_s": seg.t1_s, "label": seg.label},
        "grid_hz": rate,
        "grid_rate_from": rate_from,
        "interpolation": INTERPOLATION,
        "rows_judged": len(t),
        "rows_in_segment": len(t_grid),
        "first_row_log_t_s": float(t[0]) if len(t) else None,
        "t0_log_s": float(t0_log),
        "modes": mode_timeline(series),
        "offboard_segments": [list(s) for s in offboard_segments(series)],
        "missing": series.missing,
        "hover_thrust": hover_thrust_info(series, float(t[0]), float(t[-1])) if len(t) else {},
    })  # fmt: skip
    if "estimate_error_m" in telemetry and len(t):
        e = telemetry["estimate_error_m"]
        block["estimate_error_m"] = {"median": float(np.nanmedian(e)), "max": float(np.nanmax(e))}
    if series.ulog is not None:
        u = series.ulog
        block["vehicle"] = {k: u.info.get(k) for k in ("sys_name", "ver_hw", "ver_sw", "sys_os_name")
                            if u.info.get(k) is not None}  # fmt: skip
        block["vehicle"].update({k: u.initial_params.get(k) for k in ("MAV_TYPE", "SYS_AUTOSTART")
                                 if k in u.initial_params})  # fmt: skip
    notes = [f"judged on the {series.state_source}", f"reference: {reference}", *series.notes, *notes]
    notes.append(f"grid {rate:g} Hz ({rate_from}); {INTERPOLATION}")
    extra = {
        "source": {"kind": series.kind, "file": series.source},
        "log": block,
        "notes": notes,
        "step_ms": {"median": None, "p99": None, "max": None},
        "deadlines": {"note": "a log has no controller step times"},
    }
    if scn is not None:
        extra["scenario_file"] = str(scn.path)
    return Judged(log=log, gates=gates, extra=extra, segment=seg, grid_t_s=t)


LANDING_MODES = (8, 9, 12, 18, 20)  # land (engine fail, gps fail), descend, land, precision land


def _floor_judged(series: LogSeries, t: Array, x: Array, floor_m: float) -> Any:
    """Rows (m,) where touching the floor is a crash: after the vehicle first rose LIFTOFF_M above
    it, while armed, in no landing mode."""
    up = np.flatnonzero(x[:, 2] >= floor_m + LIFTOFF_M)
    out = np.arange(len(t)) >= (up[0] if up.size else len(t))
    if series.arming_state is not None:
        out &= series.arming_state.hold(t)[:, 0] == ARMING_ARMED
    if series.nav_state is not None:
        out &= ~np.isin(series.nav_state.hold(t)[:, 0], LANDING_MODES)
    return out


def _within(sig: Signal, seg: Segment) -> Signal:
    """The samples of sig from the segment's start on (a setpoint from before it is no reference)."""
    m = sig.t_s >= seg.t0_s - 1e-9
    return Signal(sig.t_s[m], sig.v[m], sig.source)


def _align_time(series: LogSeries, seg: Segment, align: str) -> float:
    if align == "offboard":
        if seg.kind == "offboard":
            return seg.t0_s
        offs = [s for s in offboard_segments(series) if s[0] >= seg.t0_s - 1e-9]
        if not offs:
            raise LogError(f"--align offboard: no OFFBOARD start in {seg.label} (modes: {_modes_text(series)}); "
                           "--align takes a log time in seconds too")  # fmt: skip
        return offs[0][0]
    try:
        return float(align)
    except ValueError:
        raise LogError(f"--align {align}: must be offboard or a log time in seconds") from None


def hover_thrust_info(series: LogSeries, t0_s: float, t1_s: float) -> dict[str, Any]:
    """What the log says of the hover thrust over [t0, t1]: hover_thrust_estimate's median (valid
    samples) and MPC_THR_HOVER at t0 (it may change mid-log)."""
    out: dict[str, Any] = {}
    h = series.hover_thrust
    if h is not None and len(h):
        m = (h.t_s >= t0_s) & (h.t_s <= t1_s)
        if m.any():
            out["hover_thrust_estimate"] = float(np.median(h.v[m, 0]))
    p = series.param_at("MPC_THR_HOVER", t0_s)
    if p is not None:
        out["MPC_THR_HOVER"] = p
    return out


def _modes_flown(series: LogSeries, t: Array) -> str:
    """What flew the judged rows: "logged: " and the modes in their order (a run: its controller)."""
    if series.kind == "run":
        return str(series.run_summary.get("controller") or "run")
    if series.nav_state is None or not len(t):
        return "logged"
    names: list[str] = []
    for n in series.nav_state.hold(t)[:, 0]:
        name = NAV_STATES.get(int(n), f"nav {int(n)}") if np.isfinite(n) else "?"
        if not names or names[-1] != name:
            names.append(name)
    return "logged: " + ", ".join(dict.fromkeys(names))


def _plant_name(series: LogSeries) -> str:
    if series.kind == "run":
        return str(series.run_summary.get("plant") or "run")
    hw = series.info("ver_hw") or "PX4"
    if series.param_at("SIH_MASS", 0.0) is not None and "SITL" in str(hw):
        return f"{hw} (SIH)"
    return str(hw)


def _stem(path: str) -> str:
    name = path.rstrip("/").split("/")[-1]
    for suffix in (".xz", ".ulg"):
        name = name.removesuffix(suffix)
    return "".join(c if c.isalnum() or c in "_.-" else "_" for c in name) or "log"
