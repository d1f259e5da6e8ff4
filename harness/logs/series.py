"""A flight's signals in the harness's frames (world ENU, body FLU), each at its own timestamps:
from a ULog (through harness.mavlink.frames, the one place that knows NED/FRD) or from a sampi run
folder (trajectory.csv). Judging (a uniform grid), replays and fits all start here.

Which PX4 topic gives each signal, newest name first (older logs have the later ones):

| signal | topics |
|---|---|
| position, velocity | vehicle_local_position_groundtruth (SITL's truth) or vehicle_local_position |
| attitude | vehicle_attitude_groundtruth or vehicle_attitude |
| body rates | vehicle_angular_velocity_groundtruth, vehicle_angular_velocity, vehicle_attitude.rollspeed.. |
| rate setpoint | vehicle_rates_setpoint roll, pitch, yaw |
| thrust setpoint | vehicle_thrust_setpoint xyz[2], vehicle_rates_setpoint thrust_body[2] (or thrust), |
| | actuator_controls_0 control[3] |
| motors | actuator_motors control[0..3] (normalized), actuator_outputs output[0..3] (PWM: PWM_MIN..PWM_MAX) |
| position setpoint | trajectory_setpoint, vehicle_local_position_setpoint |
| modes | vehicle_status nav_state, arming_state |
| battery | battery_status voltage_v, remaining |
| hover thrust | hover_thrust_estimate (valid samples), MPC_THR_HOVER |
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.core import Array, quat_mul_rows
from harness.logs import LogError
from harness.logs.ulog_reader import ULogData, read_ulog
from harness.mavlink import frames

NAV_OFFBOARD = 14
ARMING_ARMED = 2
# PX4's vehicle_status.nav_state values (NAVIGATION_STATE_*), as Flight Review names them
NAV_STATES = {
    0: "manual", 1: "altitude", 2: "position", 3: "mission", 4: "hold", 5: "return", 6: "rc recovery",
    7: "rtgs", 8: "land (engine fail)", 9: "land (gps fail)", 10: "acro", 12: "descend", 13: "termination",
    14: "offboard", 15: "stabilized", 16: "rattitude", 17: "takeoff", 18: "land", 19: "follow target",
    20: "precision land", 21: "orbit", 22: "vtol takeoff",
}  # fmt: skip

TOPICS = [
    "vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude",
    "vehicle_attitude_groundtruth", "vehicle_angular_velocity", "vehicle_angular_velocity_groundtruth",
    "vehicle_rates_setpoint", "vehicle_thrust_setpoint", "actuator_controls_0", "actuator_motors",
    "actuator_outputs", "trajectory_setpoint", "vehicle_local_position_setpoint", "vehicle_status",
    "battery_status", "hover_thrust_estimate",
]  # fmt: skip


@dataclass
class Signal:
    """Samples of one quantity: t_s (n,) seconds of log time, v (n, k); `source` names the topic
    and fields it came from."""

    t_s: Array
    v: Array
    source: str

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float)
        v = np.asarray(self.v, dtype=float)
        self.v = v.reshape(len(self.t_s), -1) if v.size else v.reshape(0, v.shape[1] if v.ndim == 2 else 1)
        order = np.argsort(self.t_s, kind="stable")
        if not np.all(order == np.arange(len(order))):
            self.t_s, self.v = self.t_s[order], self.v[order]

    def __len__(self) -> int:
        return len(self.t_s)

    def interp(self, t_s: Array) -> Array:
        """Linear interpolation at t_s (m,) -> (m, k); NaN outside the samples' span."""
        t = np.asarray(t_s, dtype=float)
        if not len(self):
            return np.full((len(t), self.v.shape[1]), np.nan)
        out = np.column_stack([np.interp(t, self.t_s, self.v[:, j]) for j in range(self.v.shape[1])])
        out[(t < self.t_s[0] - 1e-9) | (t > self.t_s[-1] + 1e-9)] = np.nan  # a grid time computed in floats
        return out

    def hold(self, t_s: Array, max_age_s: float = math.inf) -> Array:
        """Zero-order hold: the last sample at or before each t_s (m,) -> (m, k); NaN before the
        first sample and where the last one is older than max_age_s."""
        t = np.asarray(t_s, dtype=float)
        out = np.full((len(t), self.v.shape[1]), np.nan)
        i = np.searchsorted(self.t_s, t + 1e-9, side="right") - 1  # a sample at t (within float error) holds at t
        ok = i >= 0
        ok[ok] = t[ok] - self.t_s[i[ok]] <= max_age_s
        out[ok] = self.v[i[ok]]
        return out

    def quat_interp(self, t_s: Array) -> Array:
        """Quaternion rows interpolated at t_s (m,) -> (m, 4): signs made continuous, linear
        interpolation, normalized (nlerp); NaN outside the span."""
        cont = self.__dict__.get("_continuous")
        if cont is None:  # q and -q are one attitude: flip each row to the side of the one before
            flips = np.sign(np.sum(self.v[1:] * self.v[:-1], axis=1))
            flips[flips == 0] = 1.0
            cont = self.__dict__["_continuous"] = Signal(
                self.t_s, self.v * np.concatenate([[1.0], np.cumprod(flips)])[:, None], self.source)
        out = cont.interp(t_s)
        return out / np.linalg.norm(out, axis=1, keepdims=True)

    def median_rate_hz(self) -> float:
        d = np.diff(self.t_s)
        d = d[d > 0]
        return float(1.0 / np.median(d)) if d.size else float("nan")


@dataclass
class LogSeries:
    """A flight's signals in ENU/FLU. Commands: the normalized collective (ULog) or newtons (a run
    folder); motors: normalized commands (ULog) or newtons (a run folder)."""

    source: str  # the file or folder
    kind: str  # "ulog" or "run"
    t_end_s: float
    pos_w_m: Signal  # (n, 3)
    vel_w_mps: Signal  # (n, 3)
    q_wb: Signal  # (n, 4)
    rate_b_radps: Signal | None  # (n, 3)
    state_source: str  # "ground truth (...)", "estimate (...)", "run (the plant's state)"
    rate_sp_b_radps: Signal | None = None  # (n, 3)
    thrust_sp_norm: Signal | None = None  # (n, 1) normalized collective, 0..1
    thrust_sp_n: Signal | None = None  # (n, 1) N
    motors_norm: Signal | None = None  # (n, 4) normalized commands 0..1
    motors_n: Signal | None = None  # (n, 4) N
    pos_sp_w_m: Signal | None = None  # (n, 3), NaN where a setpoint leaves position free
    vel_sp_w_mps: Signal | None = None  # (n, 3)
    estimate_pos_w_m: Signal | None = None  # the estimate beside a truth, (n, 3)
    battery: Signal | None = None  # (n, 2): voltage V, remaining 0..1
    nav_state: Signal | None = None  # (n, 1)
    arming_state: Signal | None = None  # (n, 1)
    hover_thrust: Signal | None = None  # (n, 1) hover_thrust_estimate (valid samples)
    ulog: ULogData | None = None
    missing: dict[str, str] = field(default_factory=dict)  # role -> the topics looked for
    notes: list[str] = field(default_factory=list)
    run_summary: dict[str, object] = field(default_factory=dict)  # a run folder's summary.json

    def param_at(self, name: str, t_s: float) -> float | None:
        return None if self.ulog is None else self.ulog.param_at(name, t_s)

    def info(self, key: str) -> object:
        return None if self.ulog is None else self.ulog.info.get(key)

    @property
    def ground_z_m(self) -> float:
        """Where the ground is, world z: a run's floor (0 m, the scenarios' default); in a log the
        lowest point of the position (a log starts with the vehicle on the ground)."""
        return 0.0 if self.kind == "run" else float(np.nanmin(self.pos_w_m.v[:, 2]))

    def command_signal(self) -> Signal | None:
        """What the grid's rate is taken from: the rate setpoint, the thrust setpoint, the state."""
        for s in (self.rate_sp_b_radps, self.thrust_sp_norm, self.thrust_sp_n):
            if s is not None and len(s) > 1:
                return s
        return None


def _vec(u: ULogData, topic: str, names: list[str]) -> Array:
    d = u.topics[topic]
    return np.column_stack([d[n].astype(float) for n in names])


def _xyz(prefix: str) -> list[str]:
    return [f"{prefix}[{i}]" for i in range(3)]


def series_from_ulog(path: Path | str, state: str = "auto") -> LogSeries:
    """Read a ULog into a LogSeries. state: "auto" (the ground truth where the log has it, else
    the estimate), "truth" or "estimate". Raises LogError naming what the log lacks."""
    u = read_ulog(path, TOPICS)
    missing: dict[str, str] = {}
    notes: list[str] = []
    truth = u.has("vehicle_local_position_groundtruth", "x") and u.has("vehicle_attitude_groundtruth", "q[0]")
    if state == "truth" and not truth:
        raise LogError(f"{path}: --state truth: the log has no ground truth "
                       "(vehicle_local_position_groundtruth and vehicle_attitude_groundtruth)")  # fmt: skip
    use_truth = truth and state != "estimate"
    lp, att = ("vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth") if use_truth else (
        "vehicle_local_position", "vehicle_attitude")  # fmt: skip
    for topic, fld in ((lp, "x"), (att, "q[0]")):
        if not u.has(topic, fld):
            raise LogError(f"{path}: the log has no {topic} (position and attitude are needed)")
    t_lp = u.t_s(lp, "timestamp_sample")
    pos = Signal(t_lp, frames.ned_to_enu(_vec(u, lp, ["x", "y", "z"])), f"{lp} x, y, z")
    if u.has(lp, "vx"):
        vel = Signal(t_lp, frames.ned_to_enu(_vec(u, lp, ["vx", "vy", "vz"])), f"{lp} vx, vy, vz")
    else:  # pragma: no cover - every PX4 version logs the velocity
        raise LogError(f"{path}: {lp} has no velocity (vx, vy, vz)")
    q_ned_frd = _vec(u, att, [f"q[{i}]" for i in range(4)])
    q = Signal(u.t_s(att, "timestamp_sample"), frames.quats_ned_frd_to_enu_flu(q_ned_frd), f"{att} q")
    rates = None
    for topic in (["vehicle_angular_velocity_groundtruth"] if use_truth else []) + ["vehicle_angular_velocity"]:
        if u.has(topic, "xyz[0]"):
            rates = Signal(u.t_s(topic, "timestamp_sample"), frames.frd_to_flu(_vec(u, topic, _xyz("xyz"))),
                           f"{topic} xyz")  # fmt: skip
            break
    if rates is None and u.has("vehicle_attitude", "rollspeed"):
        rates = Signal(u.t_s("vehicle_attitude"),
                       frames.frd_to_flu(_vec(u, "vehicle_attitude", ["rollspeed", "pitchspeed", "yawspeed"])),
                       "vehicle_attitude rollspeed, pitchspeed, yawspeed")  # fmt: skip
    if rates is None:
        missing["body rates"] = "vehicle_angular_velocity, vehicle_attitude.rollspeed"
    rate_sp = None
    if u.has("vehicle_rates_setpoint", "roll"):
        rate_sp = Signal(u.t_s("vehicle_rates_setpoint"),
                         frames.frd_to_flu(_vec(u, "vehicle_rates_setpoint", ["roll", "pitch", "yaw"])),
                         "vehicle_rates_setpoint roll, pitch, yaw")  # fmt: skip
    else:
        missing["rate setpoint"] = "vehicle_rates_setpoint"
    thrust = _thrust_setpoint(u)
    if thrust is None:
        missing["thrust setpoint"] = "vehicle_thrust_setpoint, vehicle_rates_setpoint.thrust_body, actuator_controls_0"
    motors = _motors(u, notes)
    if motors is None:
        missing["motors"] = "actuator_motors, actuator_outputs"
    pos_sp = vel_sp = None
    if u.has("trajectory_setpoint", "position[0]"):
        t = u.t_s("trajectory_setpoint")
        pos_sp = Signal(t, frames.ned_to_enu(_vec(u, "trajectory_setpoint", _xyz("position"))),
                        "trajectory_setpoint position")  # fmt: skip
        if u.has("trajectory_setpoint", "velocity[0]"):
            vel_sp = Signal(t, frames.ned_to_enu(_vec(u, "trajectory_setpoint", _xyz("velocity"))),
                            "trajectory_setpoint velocity")  # fmt: skip
    elif u.has("vehicle_local_position_setpoint", "x"):
        t = u.t_s("vehicle_local_position_setpoint")
        pos_sp = Signal(t, frames.ned_to_enu(_vec(u, "vehicle_local_position_setpoint", ["x", "y", "z"])),
                        "vehicle_local_position_setpoint x, y, z")  # fmt: skip
        vel_sp = Signal(t, frames.ned_to_enu(_vec(u, "vehicle_local_position_setpoint", ["vx", "vy", "vz"])),
                        "vehicle_local_position_setpoint vx, vy, vz")  # fmt: skip
    else:
        missing["position setpoint"] = "trajectory_setpoint, vehicle_local_position_setpoint"
    est = None
    if use_truth and u.has("vehicle_local_position", "x"):
        est = Signal(u.t_s("vehicle_local_position", "timestamp_sample"),
                     frames.ned_to_enu(_vec(u, "vehicle_local_position", ["x", "y", "z"])),
                     "vehicle_local_position x, y, z")  # fmt: skip
    nav = arm = None
    if u.has("vehicle_status", "nav_state"):
        t = u.t_s("vehicle_status")
        nav = Signal(t, u.topics["vehicle_status"]["nav_state"], "vehicle_status nav_state")
        if "arming_state" in u.topics["vehicle_status"]:
            arm = Signal(t, u.topics["vehicle_status"]["arming_state"], "vehicle_status arming_state")
    else:
        missing["modes"] = "vehicle_status"
    battery = None
    if u.has("battery_status", "voltage_v"):
        b = u.topics["battery_status"]
        battery = Signal(u.t_s("battery_status"),
                         np.column_stack([b["voltage_v"], b.get("remaining", np.full(len(b["voltage_v"]), np.nan))]),
                         "battery_status voltage_v, remaining")  # fmt: skip
    else:
        missing["battery"] = "battery_status"
    hover = None
    if u.has("hover_thrust_estimate", "hover_thrust"):
        h = u.topics["hover_thrust_estimate"]
        ok = h["valid"].astype(bool) if "valid" in h else np.ones(len(h["hover_thrust"]), bool)
        hover = Signal(u.t_s("hover_thrust_estimate", "timestamp_sample")[ok], h["hover_thrust"][ok],
                       "hover_thrust_estimate hover_thrust (valid)")  # fmt: skip
    if u.dropouts:
        lost = sum(d for _, d in u.dropouts)
        notes.append(f"the logger dropped data {len(u.dropouts)} times ({lost:.3f} s in all)")
    source = ("ground truth" if use_truth else "estimate") + f" ({lp}, {att})"
    if truth and not use_truth:
        source += "; the log also has SITL's ground truth (--state truth)"
    return LogSeries(
        source=str(path), kind="ulog", t_end_s=u.duration_s, pos_w_m=pos, vel_w_mps=vel, q_wb=q,
        rate_b_radps=rates, state_source=source, rate_sp_b_radps=rate_sp, thrust_sp_norm=thrust,
        motors_norm=motors, pos_sp_w_m=pos_sp, vel_sp_w_mps=vel_sp, estimate_pos_w_m=est, battery=battery,
        nav_state=nav, arming_state=arm, hover_thrust=hover, ulog=u, missing=missing, notes=notes,
    )  # fmt: skip


def _thrust_setpoint(u: ULogData) -> Signal | None:
    """The normalized collective thrust command (positive up)."""
    if u.has("vehicle_thrust_setpoint", "xyz[2]"):
        z = u.topics["vehicle_thrust_setpoint"]["xyz[2]"]
        return Signal(u.t_s("vehicle_thrust_setpoint", "timestamp_sample"), frames.collective_from_thrust_body_frd(z),
                      "vehicle_thrust_setpoint xyz[2]")  # fmt: skip
    if u.has("vehicle_rates_setpoint", "thrust_body[2]"):
        z = u.topics["vehicle_rates_setpoint"]["thrust_body[2]"]
        return Signal(u.t_s("vehicle_rates_setpoint"), frames.collective_from_thrust_body_frd(z),
                      "vehicle_rates_setpoint thrust_body[2]")  # fmt: skip
    if u.has("actuator_controls_0", "control[3]"):
        return Signal(u.t_s("actuator_controls_0", "timestamp_sample"), u.topics["actuator_controls_0"]["control[3]"],
                      "actuator_controls_0 control[3]")  # fmt: skip
    if u.has("vehicle_rates_setpoint", "thrust"):
        return Signal(u.t_s("vehicle_rates_setpoint"), u.topics["vehicle_rates_setpoint"]["thrust"],
                      "vehicle_rates_setpoint thrust")  # fmt: skip
    return None


def _motors(u: ULogData, notes: list[str]) -> Signal | None:
    """The four motor commands, normalized 0..1 (actuator_motors; else actuator_outputs' PWM)."""
    if u.has("actuator_motors", "control[3]"):
        m = np.nan_to_num(_vec(u, "actuator_motors", [f"control[{i}]" for i in range(4)]), nan=0.0)
        return Signal(u.t_s("actuator_motors", "timestamp_sample"), m, "actuator_motors control[0..3]")
    if u.has("actuator_outputs", "output[3]"):
        pwm = _vec(u, "actuator_outputs", [f"output[{i}]" for i in range(4)])
        lo = u.initial_params.get("PWM_MIN", u.initial_params.get("PWM_MAIN_MIN1", 1000.0))
        hi = u.initial_params.get("PWM_MAX", u.initial_params.get("PWM_MAIN_MAX1", 2000.0))
        if lo <= 0 or hi <= lo:
            lo, hi = 1000.0, 2000.0
        notes.append(f"motors from actuator_outputs' PWM, normalized with {lo:g}-{hi:g} us (PWM_MIN/PWM_MAX)")
        return Signal(u.t_s("actuator_outputs"), np.clip((pwm - lo) / (hi - lo), 0.0, 1.0),
                      f"actuator_outputs output[0..3] ({lo:g}-{hi:g} us)")  # fmt: skip
    return None


# --- a sampi run folder ---------------------------------------------------------------------------


def _axes(names: list[str]) -> list[str] | None:
    """Three column names in x, y, z order (p, q, r or roll, pitch, yaw), or None."""
    if len(names) != 3:
        return None
    for keys in (("x", "y", "z"), ("p", "q", "r"), ("roll", "pitch", "yaw")):
        order = []
        for k in keys:
            hit = [n for n in names if k in n.replace("_radps", "").split("_")]
            if len(hit) != 1:
                break
            order.append(hit[0])
        else:
            return order
    return names


def series_from_run(run_dir: Path | str) -> LogSeries:
    """A run folder's trajectory.csv (and summary.json) as a LogSeries. Its body rates and the
    commanded rates are read from columns ending in _radps where the file has them (commanded:
    names with cmd or sp); else the rates are derived from the attitude and the commanded rates
    are missing."""
    run_dir = Path(run_dir)
    path = run_dir / "trajectory.csv"
    if not path.is_file():
        raise LogError(f"{run_dir}: not a run folder (no trajectory.csv)")
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise LogError(f"{path}: cannot read it: {e}") from None
    if len(rows) < 3:
        raise LogError(f"{path}: fewer than two rows of data")
    header = rows[0]
    need = ["t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "qw", "qx", "qy", "qz", "thrust_n"]
    lacking = [c for c in need if c not in header]
    if lacking:
        raise LogError(f"{path}: no column {', '.join(lacking)}")
    try:
        # an empty cell is a column this run has no value for (the other command kind's): NaN
        data = np.array([[float(v) if v != "" else np.nan for v in r] for r in rows[1:] if r], dtype=float)
    except ValueError as e:
        raise LogError(f"{path}: a value that is not a number ({e})") from None
    col = {n: i for i, n in enumerate(header)}

    def cols(names: list[str]) -> Array:
        return data[:, [col[n] for n in names]]

    t = data[:, col["t_s"]]
    src = "trajectory.csv"
    pos = Signal(t, cols(["x_m", "y_m", "z_m"]), f"{src} x_m, y_m, z_m")
    vel = Signal(t, cols(["vx_mps", "vy_mps", "vz_mps"]), f"{src} vx_mps, vy_mps, vz_mps")
    q = Signal(t, cols(["qw", "qx", "qy", "qz"]), f"{src} qw, qx, qy, qz")
    radps = [n for n in header if n.endswith("_radps")]
    cmd_names = _axes([n for n in radps if {"cmd", "sp"} & set(n.split("_"))])
    meas_names = _axes([n for n in radps if not {"cmd", "sp", "ref"} & set(n.split("_"))])
    missing: dict[str, str] = {}
    if meas_names:
        rates = Signal(t, cols(meas_names), f"{src} {', '.join(meas_names)}")
    else:
        rates = Signal(t, rates_from_quats(t, q.v), f"derived from {src}'s attitude (it has no body-rate columns)")
    rate_sp = Signal(t, cols(cmd_names), f"{src} {', '.join(cmd_names)}") if cmd_names else None
    if rate_sp is None:
        missing["rate setpoint"] = "commanded body-rate columns (*_cmd_radps) in trajectory.csv"
    motors = None
    if all(f"m{i}_n" in col for i in range(1, 5)):
        motors = Signal(t, cols([f"m{i}_n" for i in range(1, 5)]), f"{src} m1_n..m4_n")
    else:
        missing["motors"] = "m1_n..m4_n"
    pos_sp = Signal(t, cols(["x_ref_m", "y_ref_m", "z_ref_m"]), f"{src} x_ref_m..z_ref_m") if "x_ref_m" in col else None
    summary: dict[str, object] = {}
    if (run_dir / "summary.json").is_file():
        try:
            summary = json.loads((run_dir / "summary.json").read_text())
        except (OSError, json.JSONDecodeError):
            summary = {}
    dt = float(np.median(np.diff(t)))
    return LogSeries(
        source=str(run_dir), kind="run", t_end_s=float(t[-1] + dt), pos_w_m=pos, vel_w_mps=vel, q_wb=q,
        rate_b_radps=rates, state_source="the run's state (trajectory.csv: the plant's truth)", rate_sp_b_radps=rate_sp,
        thrust_sp_n=Signal(t, data[:, col["thrust_n"]], f"{src} thrust_n"), motors_n=motors, pos_sp_w_m=pos_sp,
        missing=missing, run_summary=summary,
    )  # fmt: skip


def rates_from_quats(t_s: Array, q_wb: Array) -> Array:
    """Body rates (n, 3), rad/s, from attitude samples (n, 4): omega = 2 Im(conj(q_a) q_b) / dt
    over the neighbouring samples (central; one-sided at the ends)."""
    q = np.asarray(q_wb, dtype=float).copy()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    a = np.vstack([q[:1], q[:-2], q[-2:-1]])
    b = np.vstack([q[1:2], q[2:], q[-1:]])
    ta = np.concatenate([t_s[:1], t_s[:-2], t_s[-2:-1]])
    tb = np.concatenate([t_s[1:2], t_s[2:], t_s[-1:]])
    conj = a * np.array([1.0, -1.0, -1.0, -1.0])
    rel = quat_mul_rows(conj, b)
    return 2.0 * rel[:, 1:] * np.sign(rel[:, :1]) / (tb - ta)[:, None]
